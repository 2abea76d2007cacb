"""The WaypointReference adapter: the reference trajectory of a waypoint mission
(:class:`controller.mission.WaypointTrajectory`), for either FMI version.

The mission comes in as parameters: the table as the String parameter ``waypoints`` (CSV text,
header ``x,y,z[,speed]``, rows separated by newlines or ``;``; its default is the table the FMU
was built with), the settings ``speed``, ``turn_radius``, ``transition_length`` and
``acceleration``, and what the mission is checked against: ``tau_max.X``, ``tau_max.M``,
``tau_max.N``, ``u_min``, ``theta_max`` (the controller's defaults) and the vehicle's
parameters (the canonical vehicle's). A table that is not valid CSV is refused when it is set;
a mission the vehicle cannot fly is refused at the end of initialization, the log listing every
problem (the waypoint or leg and the limit). No inputs: the outputs at t are p_d(t),
p_d_dot(t), p_d_ddot(t) and what p_d is on (``mission.segment``: a leg, a turn, past the end).
"""

from __future__ import annotations

from typing import Any

from auv_model import VehicleParameters
from auv_model import parameter_table as vehicle_table
from auv_model.errors import ParameterError
from auv_model.tables import names
from controller.mission import (WAYPOINTS_PARAMETER, MissionError, MissionSettings, WaypointTrajectory,
                                mission_parameter_table, parse_waypoints, trajectory_from_parameters)
from controller.parameters import ControllerParameters

from .adapters import INITIALIZING, OUTPUT, VEHICLE_NAMES, AdapterCore
from .interface import WAYPOINT_REFERENCE_OUTPUTS

SETTING_NAMES = names(MissionSettings)
TABLE = WAYPOINTS_PARAMETER[0]
PARAMETER_NAMES = tuple(row[0] for row in mission_parameter_table()) + VEHICLE_NAMES

#: mission.segment's value for each kind of segment
SEGMENT_CODES = {"leg": 0.0, "turn": 1.0, "after": 2.0}


def check_parameter(name: str, value: Any) -> Any:
    """``value`` for the WaypointReference parameter ``name``, checked on its own (the table's
    CSV syntax; its feasibility needs every parameter and is checked at initialization)."""
    if name in SETTING_NAMES:
        return MissionSettings.check_value(name, value)
    if name == TABLE:
        try:
            parse_waypoints(value, f"parameter {TABLE}")
        except MissionError as exc:
            raise ParameterError(str(exc)) from None
        return value
    return ControllerParameters.check_value(name, value)


class WaypointReferenceAdapter(AdapterCore):
    """Reference trajectory of a waypoint mission; no inputs (see the module docstring)."""

    description = (
        "Reference trajectory of a waypoint mission (NED): straight legs, turns with smoothly ramped "
        "curvature, a smooth start from rest; p_d, p_d_dot, p_d_ddot continuous"
    )

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._out = self.register_ports(WAYPOINT_REFERENCE_OUTPUTS, OUTPUT)
        self.register_table(mission_parameter_table(), check_parameter)
        self.register_table(vehicle_table(), VehicleParameters.check_value)

    def _clear(self) -> None:
        super()._clear()
        self.trajectory: WaypointTrajectory | None = None
        self._built_from: tuple | None = None

    def _initialize(self, keep_state: bool = False) -> None:
        values = self.parameter_values(PARAMETER_NAMES)
        key = tuple(values[n] for n in PARAMETER_NAMES)
        if key == self._built_from and self.trajectory is not None:
            return
        self.trajectory = trajectory_from_parameters(values)
        self._built_from = key
        self._segment_outputs = tuple((SEGMENT_CODES[s.kind],) for s in self.trajectory.segments)

    def _refresh(self) -> None:
        if self.trajectory is None or self._phase == INITIALIZING:
            self._initialize()  # initialization mode: from the parameters as set so far
        state = self.trajectory.state(self.time)
        self._values[self._out] = state[:9] + self._segment_outputs[state[9]]

    def _step(self, t: float, h: float) -> None:
        pass

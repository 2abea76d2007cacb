"""The continuous-time run (``auv-cosim reference``): the spiral scenario as one closed loop, no FMUs.

Plant, controller, reference and ocean current are the pure objects the FMUs adapt, built from
the same parameter names (``plant.m``, ``controller.K.x``, ``reference.radius``,
``current.speed``, ...), integrated
together by scipy ``solve_ivp`` (RK45, rtol 1e-8, atol 1e-9, max_step 0.05 s): the yardstick
of the co-simulation. The result has the same columns as a co-simulation of the spiral system.

A mission (``mission=True``) is the same loop with the reference a
:class:`controller.mission.WaypointTrajectory` built from the ``reference.*`` values as the
WaypointReference FMU builds it (:data:`MISSION_PARAMETER_TABLES`); its result also has the
FMU's ``reference.mission.segment`` column.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

import numpy as np

from auv_model import AUVModel, CurrentParameters, OceanCurrent, PlantSettings, VehicleParameters, parameter_table, settings_table
from auv_model.tables import from_values
from controller import (
    DIAGNOSTICS, BacksteppingController, ClosedLoop, ControllerParameters, LoopRecord, Spiral, check_feasible,
    simulate_continuous,
)
from controller.mission import WaypointTrajectory, trajectory_from_parameters
from fmu_src import interface

from cosim.engine.params import ParameterValue, parameter_kinds_of_tables
from cosim.engine.results import from_arrays
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME, FMU_NAMES, NOMINAL_BINDINGS


#: The parameters of each component, as its FMU exposes them (name, default, unit, description).
PARAMETER_TABLES = {component: interface.PARAMETER_TABLES[model] for component, model in FMU_NAMES.items()}
PARAMETER_KINDS = parameter_kinds_of_tables(PARAMETER_TABLES)

#: The parameters of a mission's components: the reference is a WaypointReference.
MISSION_PARAMETER_TABLES = {**PARAMETER_TABLES, "reference": interface.PARAMETER_TABLES["WaypointReference"]}
MISSION_PARAMETER_KINDS = parameter_kinds_of_tables(MISSION_PARAMETER_TABLES)


def build_loop(bindings: Mapping[str, ParameterValue], mission: bool = False,
               ) -> tuple[ClosedLoop, list[float], list[float]]:
    """The closed loop and initial state for ``{"component.variable": value}`` bindings
    (on top of the defaults; names as in :data:`PARAMETER_TABLES`, or with ``mission`` as in
    :data:`MISSION_PARAMETER_TABLES`: an infeasible mission raises
    :class:`~controller.mission.MissionError`)."""
    per: dict[str, dict[str, ParameterValue]] = {c: {} for c in MISSION_PARAMETER_TABLES}
    for key, value in bindings.items():
        comp, _, var = key.partition(".")
        per[comp][var] = value
    vehicle_names = {row[0] for row in parameter_table()}
    setting_names = {row[0] for row in settings_table()}
    plant = per["plant"]
    vehicle = VehicleParameters(**{k: v for k, v in plant.items() if k in vehicle_names})
    settings = PlantSettings(**{k: v for k, v in plant.items() if k in setting_names})
    eta0 = [float(plant.get(n, 0.0)) for n in interface.ETA0]
    nu0 = [float(plant.get(n, 0.0)) for n in interface.NU0]
    ctrl = per["controller"]
    gains = from_values(ControllerParameters, {k: v for k, v in ctrl.items() if k not in vehicle_names})
    model = VehicleParameters(**{k: v for k, v in ctrl.items() if k in vehicle_names})
    reference = trajectory_from_parameters(per["reference"]) if mission else from_values(Spiral, per["reference"])
    current = OceanCurrent(from_values(CurrentParameters, per["current"]))
    loop = ClosedLoop(AUVModel(vehicle, five_dof=settings.five_dof), BacksteppingController(gains, model), reference,
                      current)
    return loop, eta0, nu0


def record_to_result(record: LoopRecord, trajectory: object = None) -> np.ndarray:
    """A :class:`LoopRecord` as a result array with the spiral system's column names; for a
    mission's ``trajectory`` (a :class:`~controller.mission.WaypointTrajectory`) also
    ``reference.mission.segment``, as the WaypointReference FMU outputs it."""
    columns: dict[str, np.ndarray] = {}
    for i, n in enumerate(interface.ETA):
        columns[f"plant.{n}"] = record.eta[:, i]
    for i, n in enumerate(interface.NU):
        columns[f"plant.{n}"] = record.nu[:, i]
    for i, n in enumerate(interface.NU_R):
        columns[f"plant.{n}"] = record.nu_r[:, i]
    for i, n in enumerate(interface.TAU):
        columns[f"controller.{n}"] = record.tau[:, i]
    for i, n in enumerate(DIAGNOSTICS):
        columns[f"controller.{n}"] = record.diagnostics[:, i]
    for group, data in ((interface.P_D, record.p_d), (interface.P_D_DOT, record.p_d_dot), (interface.P_D_DDOT, record.p_d_ddot)):
        for i, n in enumerate(group):
            columns[f"reference.{n}"] = data[:, i]
    for group, data in ((interface.V_C, record.v_c), (interface.V_C_DOT, record.v_c_dot)):
        for i, n in enumerate(group):
            columns[f"current.{n}"] = data[:, i]
    if isinstance(trajectory, WaypointTrajectory):
        codes = [interface.SEGMENT_CODES[s.kind] for s in trajectory.segments]
        columns[f"reference.{interface.MISSION_DIAGNOSTICS[0]}"] = np.array(
            [codes[trajectory.state(float(t))[9]] for t in record.time])
    return from_arrays(record.time, columns)


class _Reporting:
    """A closed loop whose right-hand side also reports the time the solver reached."""

    def __init__(self, loop, progress: Callable[[float], None]) -> None:
        self._loop, self._progress = loop, progress

    def __getattr__(self, name: str):
        return getattr(self._loop, name)

    def rhs(self, t, x):
        self._progress(t)
        return self._loop.rhs(t, x)


def run_continuous(bindings: Mapping[str, ParameterValue] | None = None, *,
                   stop_time: float = DEFAULT_STOP_TIME, output_step: float = DEFAULT_STEP,
                   mission: bool = False, progress: Callable[[float], None] | None = None,
                   ) -> tuple[np.ndarray, LoopRecord, float]:
    """(result, record, wall time of the integration) of the continuous-time spiral scenario, or
    with ``mission`` of the mission the ``reference.*`` bindings give (its plant start among the
    bindings: :func:`cosim.spiral.mission.start_bindings`). ``progress(t)`` is called at every
    evaluation of the right-hand side (it must be cheap)."""
    if mission:  # the mission's own checks (a start from rest, turns, slopes) replace check_feasible
        loop, eta0, nu0 = build_loop(bindings or {}, mission=True)
    else:
        loop, eta0, nu0 = build_loop({**NOMINAL_BINDINGS, **(bindings or {})})
        c = loop.controller.params
        check_feasible(loop.trajectory, 0.0, stop_time, u_min=c.u_min, theta_max=c.theta_max)
    started = time.perf_counter()
    solved = loop if progress is None else _Reporting(loop, progress)
    record = simulate_continuous(solved, eta0, nu0, stop_time=stop_time, output_step=output_step)
    wall = time.perf_counter() - started
    return record_to_result(record, loop.trajectory), record, wall

"""The mission scenario: the spiral system with its reference a WaypointReference that flies a
table of waypoints (docs/missions.md, "The command line").

:func:`mission_system` turns a system (the spiral's, or a user's) into a mission's: its
``reference`` component becomes the WaypointReference FMU (kept if it is one already) with the
table bound as its String parameter ``waypoints``. :func:`plan` builds, from the reference's
parameter values, the trajectory the FMU will fly, with the FMU's own checks, so that an
infeasible mission is refused before anything runs; the trajectory gives the run's default
stop time (:func:`default_stop_time`) and, for a table given on the command line, the plant's
start (:func:`start_bindings`): at rest :data:`START_OFFSET_M` to port of the first waypoint,
heading along the first leg.

The mission is checked against the vehicle that is simulated: :func:`limit_bindings` gives the
reference the controller's actuator limits, surge floor and pitch clip and the plant's vehicle
parameters wherever they differ from the reference's own and the reference's are not set
explicitly. (They change what is refused, never the trajectory of a feasible mission.)

The pure mission code (:mod:`controller.mission`, standard library only) is what the FMU runs;
it is used here to plan, never to compute the run.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from auv_model import parameter_names as vehicle_names
from controller.mission import (LIMIT_PARAMETERS, WAYPOINTS_PARAMETER, MissionError, Waypoint, WaypointTrajectory,
                                format_waypoints, mission_parameter_table, parse_waypoints,
                                trajectory_from_parameters)
from fmu_src import interface

from cosim.engine.interfaces import value_kind
from cosim.engine.params import parse_value
from cosim.engine.system import Component, ParameterValue, System
from cosim.errors import CosimError

__all__ = ["MISSION_MODEL", "START_OFFSET_M", "Mission", "WaypointTable", "bind_mission", "default_stop_time",
           "effective_values", "is_mission", "limit_bindings", "mission_system", "plan", "prepare_mission",
           "reference_values", "start_bindings"]

#: The FMU (model name) of a mission's reference.
MISSION_MODEL = "WaypointReference"

#: The component that flies the mission, and its table parameter.
REFERENCE = "reference"
TABLE = WAYPOINTS_PARAMETER[0]

#: A mission given on the command line starts the vehicle at rest this far to port of the first
#: waypoint (to the left of the first leg's heading), heading along the first leg (m).
START_OFFSET_M = 3.0

#: The largest waypoint table read (bytes): some 300 000 waypoints, far more than a mission
#: flies; a larger file (or a device that never ends) is refused, not read into memory.
MAX_TABLE_BYTES = 16 << 20

#: What the reference knows: the names :func:`controller.mission.trajectory_from_parameters` takes.
REFERENCE_PARAMETERS = tuple(row[0] for row in mission_parameter_table()) + tuple(vehicle_names())

#: The reference parameters that follow the simulated vehicle: reference name -> where it comes from.
FOLLOWED = {**{f"{REFERENCE}.{n}": f"controller.{n}" for n in LIMIT_PARAMETERS},
            **{f"{REFERENCE}.{n}": f"plant.{n}" for n in vehicle_names()}}


@dataclass(frozen=True)
class WaypointTable:
    """A waypoint table: its rows, the text bound to the FMU (:func:`format_waypoints` of the
    rows, so that every number is read back exactly) and, when it came from a file, the file
    and the SHA-256 of its bytes."""

    rows: tuple[Waypoint, ...]
    path: Path | None = None
    sha256: str | None = None

    @property
    def text(self) -> str:
        return format_waypoints(self.rows)

    @classmethod
    def read(cls, path: str | Path) -> WaypointTable:
        """The table of a CSV file; a file that cannot be read or parsed is a
        :class:`~controller.mission.MissionError` naming the file and every bad line."""
        path = Path(path)
        try:
            with open(path, "rb") as file:
                data = file.read(MAX_TABLE_BYTES + 1)
        except OSError as exc:
            raise MissionError([f"cannot read the waypoint table: {exc.strerror or exc}"], str(path)) from None
        if len(data) > MAX_TABLE_BYTES:
            raise MissionError([f"the waypoint table is larger than {MAX_TABLE_BYTES >> 20} MB: not a table "
                                f"of waypoints"], str(path))
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise MissionError([f"not UTF-8 text (byte {exc.start})"], str(path)) from None
        return cls(parse_waypoints(text, str(path)), path, hashlib.sha256(data).hexdigest())

    def provenance(self, trajectory: WaypointTrajectory | None = None) -> dict[str, Any]:
        """The record of the table in a run's provenance: the file and its SHA-256 (None for a
        table bound in a system file, which the system file's digest covers), the table as the
        FMU got it, and the duration it was planned to last."""
        return {
            "waypoints_file": None if self.path is None else {"path": str(self.path.resolve()), "sha256": self.sha256},
            "table": self.text,
            "duration_s": None if trajectory is None else trajectory.end_time,
        }


def is_mission(system: System) -> bool:
    """Whether ``system``'s ``reference`` flies a waypoint table: its FMU has the String
    parameter ``waypoints`` and the output ``mission.segment`` (interfaces loaded if needed)."""
    if REFERENCE not in system.component_names:
        return False
    system = system.with_interfaces()
    found = system.interfaces.get(REFERENCE)
    if found is None:
        return False
    table = found.variables.get(TABLE)
    segment = found.variables.get(interface.MISSION_DIAGNOSTICS[0])
    return (table is not None and value_kind(table) == "String" and table.causality == "parameter"
            and segment is not None and segment.causality == "output")


def mission_system(system: System, table: WaypointTable, fmu: Path | None) -> System:
    """``system`` flying ``table``: its ``reference`` becomes ``fmu`` (a WaypointReference) unless
    it flies a table already, or ``fmu`` is None (then it must), and gets the table bound.
    The reference's bindings its new FMU does not have (a spiral's ``radius``) are dropped."""
    if REFERENCE not in system.component_names:
        raise CosimError(f"--waypoints: the system {system.name!r} has no component {REFERENCE!r} to fly the mission "
                         f"(components: {', '.join(system.component_names)})")
    system = system.with_interfaces()
    if not is_mission(system):
        if fmu is None:
            raise CosimError(f"--waypoints: the FMU of component {REFERENCE!r} ({system.component(REFERENCE).fmu_name}) "
                             f"has no String parameter {TABLE!r} and no output {interface.MISSION_DIAGNOSTICS[0]!r}: "
                             f"it cannot fly a waypoint table (the {MISSION_MODEL} FMU can)")
        system = system.replace_component(REFERENCE, fmu).with_interfaces()
    known = system.interfaces[REFERENCE].variables
    old = system.component(REFERENCE)
    kept = {k: v for k, v in old.parameters.items() if k in known and k != TABLE}
    new = Component(old.name, old.source, {**kept, TABLE: table.text})
    return replace(system, components=tuple(new if c is old else c for c in system.components))


def effective_values(system: System) -> dict[str, ParameterValue]:
    """Every parameter of every component as it will be in the run: the system's binding, else
    the FMU's start value (typed), as ``{"component.variable": value}``."""
    system = system.with_interfaces()
    values: dict[str, ParameterValue] = {}
    for name, found in system.interfaces.items():
        for variable in found.variables.values():
            if variable.causality == "parameter" and variable.start is not None:
                values[f"{name}.{variable.name}"] = parse_value(variable.name, str(variable.start), value_kind(variable))
    values.update(system.parameters())
    return values


def reference_values(values: Mapping[str, Any]) -> dict[str, Any]:
    """The reference's parameters among ``{"component.variable": value}``, by their FMU names."""
    prefix = f"{REFERENCE}."
    return {k[len(prefix):]: v for k, v in values.items() if k.startswith(prefix) and k[len(prefix):] in REFERENCE_PARAMETERS}


def limit_bindings(values: Mapping[str, Any], explicit: Collection[str] = ()) -> dict[str, Any]:
    """The reference bindings that make it check the mission against the simulated vehicle: for
    each of :data:`FOLLOWED`, the controller's or plant's value where it differs from the
    reference's and the reference's name is not in ``explicit`` (set by the user)."""
    return {name: values[source] for name, source in FOLLOWED.items()
            if name not in explicit and source in values and name in values and values[name] != values[source]}


def plan(values: Mapping[str, Any]) -> WaypointTrajectory:
    """The trajectory the reference flies for these ``{"component.variable": value}`` values (its
    own), with the FMU's checks: an infeasible mission raises
    :class:`~controller.mission.MissionError` with every problem, one line each."""
    return trajectory_from_parameters(reference_values(values))


def start_bindings(trajectory: WaypointTrajectory, given: Collection[str] = ()) -> dict[str, float]:
    """The plant's start for a mission: at rest :data:`START_OFFSET_M` to port of the first
    waypoint, heading along the first leg (level); the names in ``given`` are left alone."""
    w0, psi = trajectory.waypoints[0], trajectory.start_heading
    start = {"plant.eta0.x": w0.x + START_OFFSET_M * math.sin(psi),
             "plant.eta0.y": w0.y - START_OFFSET_M * math.cos(psi),
             "plant.eta0.z": w0.z, "plant.eta0.psi": psi}
    return {k: v for k, v in start.items() if k not in given}


def default_stop_time(trajectory: WaypointTrajectory, step: float, start_time: float = 0.0) -> float:
    """The first time on the grid start_time + k step after the reference passes the last
    waypoint (so that the run records it past the end)."""
    steps = math.floor((trajectory.end_time - start_time) / step + 1e-9) + 1
    return float(f"{start_time + steps * step:.12g}")  # 580.05, not 580.0500000000001


def bind_mission(values: Mapping[str, Any], table: WaypointTable | None = None,
                 explicit: Collection[str] = ()) -> tuple[dict[str, Any], WaypointTrajectory]:
    """The bindings that make a run with these ``{"component.variable": value}`` values fly its
    mission, and the trajectory planned: ``table`` bound (if given), the reference checking
    against the simulated vehicle (:func:`limit_bindings`) and, for a given table, the plant's
    start (:func:`start_bindings`); the names in ``explicit`` (set by the user) are left alone.
    An infeasible mission raises :class:`~controller.mission.MissionError`."""
    bound: dict[str, Any] = {} if table is None else {f"{REFERENCE}.{TABLE}": table.text}
    bound.update(limit_bindings({**values, **bound}, explicit))
    trajectory = plan({**values, **bound})
    if table is not None:
        bound.update(start_bindings(trajectory, explicit))
    return bound, trajectory


@dataclass(frozen=True)
class Mission:
    """A system ready to fly its mission: ``system`` with every binding of :func:`bind_mission`,
    its ``table`` (from the file given, or as the system binds it), the ``trajectory`` planned,
    and whether the table was ``given`` (on the command line) or came with the system."""

    system: System
    table: WaypointTable
    trajectory: WaypointTrajectory
    given: bool

    def run_defaults(self, step: float | None = None, stop_time: float | None = None,
                     default_step: float = 0.05) -> tuple[float, float]:
        """The step and stop time of the run: those asked for, else the system's step (else
        ``default_step``) and, for a table given on the command line or a system without a stop
        time, the first grid time past the mission's end (:func:`default_stop_time`), else the
        system's stop time."""
        system = self.system
        step = step if step is not None else system.step if system.step is not None else default_step
        if stop_time is None:
            own = system.stop_time is not None and not self.given
            stop_time = system.stop_time if own else default_stop_time(self.trajectory, step, system.start_time)
        return step, stop_time


def prepare_mission(system: System, table: WaypointTable | None, explicit: Collection[str] = (),
                    fmu: Path | None = None) -> Mission | None:
    """``system`` made to fly ``table`` (:func:`mission_system` with ``fmu``, then
    :func:`bind_mission`), or, without a table, to fly the table it binds; None for a system
    that flies no mission. ``explicit``: the names the user set, which keep their values."""
    if table is not None:
        system = mission_system(system, table, fmu)
    elif not is_mission(system):
        return None
    bound, trajectory = bind_mission(effective_values(system), table, explicit)
    system = system.with_parameters(bound) if bound else system
    return Mission(system, table or WaypointTable(trajectory.waypoints), trajectory, table is not None)

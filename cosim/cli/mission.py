"""Missions on the command line: ``auv-cosim mission survey|transect|profile`` write waypoint
tables; ``run``, ``reference``, ``sweep`` and ``study montecarlo`` fly one with ``--waypoints``
(the helpers here, called by :mod:`cosim.cli.commands` and :mod:`cosim.cli.sweep`).

:data:`COMMANDS` maps the command to its function; its options are in :mod:`cosim.cli.parser`.
"""

from __future__ import annotations

import math
import re
import tempfile
from collections.abc import Callable, Collection, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from auv_model.errors import ParameterError
from controller.mission import MissionError, MissionSettings, Waypoint, WaypointTrajectory, format_waypoints
from controller.survey import LawnmowerSurvey, depth_profile, transect

from cosim.engine.system import System
from cosim.errors import CosimError
from cosim.files import atomic_write
from cosim.spiral.mission import WaypointTable, bind_mission, mission_system
from cosim.ssp.archive import write_ssp

__all__ = ["COMMANDS", "cmd_mission", "continuous_mission", "fly", "mission_system_file", "read_table",
           "summary_lines"]


def read_table(path: Path | None) -> WaypointTable | None:
    """The table of ``--waypoints FILE`` (None without it); a file that cannot be read or parsed
    is a :class:`~controller.mission.MissionError` naming it and every bad line."""
    return None if path is None else WaypointTable.read(path)


def fly(system: System, table: WaypointTable | None, fmu: Callable[[], Path], replaced: Collection[str] = ()) -> System:
    """``system`` with its reference flying ``table`` (``--waypoints``; unchanged without one):
    the reference becomes the WaypointReference FMU ``fmu()`` (this version's build), unless it
    flies tables already or was given with ``--replace`` (``replaced``: those components), when
    it must."""
    if table is None:
        return system
    return mission_system(system, table, None if "reference" in replaced else fmu())


def continuous_mission(table: WaypointTable, bindings: Mapping[str, Any], defaults: Mapping[str, Any],
                       ) -> tuple[dict[str, Any], WaypointTrajectory]:
    """The bindings of ``auv-cosim reference --waypoints``: the user's ``bindings`` with the
    table, the limits of the simulated vehicle and the plant's start (``defaults``: every
    parameter's default, ``{"component.variable": value}``), and the trajectory planned."""
    bound, trajectory = bind_mission({**defaults, **bindings}, table, explicit=bindings)
    return {**bindings, **bound}, trajectory


@contextmanager
def mission_system_file(system: System) -> Iterator[Path]:
    """``system`` written as a temporary ``.ssp`` (the FMUs inside, the bindings with them), for
    the studies that take a system file; removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="auv_cosim_mission_") as folder:
        yield write_ssp(system, Path(folder) / "mission.ssp")


def _value(value: float | None, unit: str) -> str:
    return "n/a" if value is None else f"{value:.6g} {unit}"


def summary_lines(summary: Mapping[str, Any], width: int) -> tuple[list[str], list[str]]:
    """The summary lines of a mission's metrics: (after the max error, at the end)."""
    mission = summary.get("mission")
    if not mission:
        return [], []
    parts = []
    for part, label in (("legs", "on the legs"), ("turns", "in the turns")):
        m = mission[part]
        parts.append(f"  {'  ' + label + ' (max, RMS)':<{width}} "
                     f"{_value(m['max_error_after_100s_m'], 'm')}, {_value(m['rms_error_after_100s_m'], 'm')}")
    reached = mission["last_waypoint_time_s"]
    if reached is None:
        end = f"  {'last waypoint':<{width}} not reached by the stop time"
    else:
        end = (f"  {'last waypoint passed at':<{width}} {reached:.6g} s, "
               f"|e| = {mission['last_waypoint_error_m']:.6g} m")
    return parts, [end]


# --------------------------------------------------------------------- auv-cosim mission


def _pair(text: str, option: str) -> tuple[float, float]:
    """``X,Y`` as two finite numbers."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise CosimError(f"{option} {text!r}: expected two numbers X,Y (m)") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise CosimError(f"{option} {text!r}: expected two finite numbers X,Y (m)")
    return x, y


def _settings(args) -> MissionSettings:
    """The mission settings the table is made for (the reference's parameters of the same names)."""
    values = {"turn_radius": args.turn_radius, "transition_length": args.transition_length,
              "acceleration": args.acceleration}
    return MissionSettings(**{k: v for k, v in values.items() if v is not None})


def _survey(args, settings: MissionSettings) -> tuple[Waypoint, ...]:
    survey = LawnmowerSurvey(lines=args.lines, line_length=args.length, spacing=args.spacing, depth=args.depth,
                             origin=_pair(args.origin, "--origin"), heading=math.radians(args.heading),
                             side=args.side, speed=args.speed, turn_speed=args.turn_speed, run_in=args.run_in)
    return survey.waypoints(settings)


def _transect(args, settings: MissionSettings) -> tuple[Waypoint, ...]:
    return transect(length=args.length, depth=args.depth, surface_depth=args.surface_depth,
                    flight_path_angle=math.radians(args.angle), start=_pair(args.start, "--start"),
                    heading=math.radians(args.heading), end_depth=args.end_depth, speed=args.speed)


def _profile(args, settings: MissionSettings) -> tuple[Waypoint, ...]:
    return depth_profile(WaypointTable.read(args.waypoints).rows, math.radians(args.angle))


MAKERS = {"survey": _survey, "transect": _transect, "profile": _profile}

#: The option of each parameter of the generators and settings, for their messages.
OPTIONS = {"lines": "--lines", "line_length": "--length", "length": "--length", "spacing": "--spacing",
           "depth": "--depth", "heading": "--heading", "speed": "--speed", "turn_speed": "--turn-speed",
           "run_in": "--run-in", "surface_depth": "--surface-depth", "end_depth": "--end-depth",
           "flight_path_angle": "--angle", "turn_radius": "--turn-radius",
           "transition_length": "--transition-length", "acceleration": "--acceleration"}


def _reference_options(settings: MissionSettings) -> list[str]:
    """The ``--param reference.NAME=VALUE`` options that fly a table with ``settings`` (those
    that differ from the reference's defaults)."""
    default = MissionSettings()
    return [f"--param reference.{name}={getattr(settings, name)}"
            for name in ("turn_radius", "transition_length", "acceleration")
            if getattr(settings, name) != getattr(default, name)]


def cmd_mission(args) -> int:
    """``auv-cosim mission KIND``: write the waypoint table of a survey, a transect or a depth
    profile, after checking that the default vehicle can fly it with the settings given."""
    try:
        settings = _settings(args)
        rows = MAKERS[args.kind](args, settings)
        trajectory = WaypointTrajectory(rows, settings)
    except MissionError as exc:
        raise MissionError(exc.problems, f"the {args.kind} cannot be flown") from None
    except ParameterError as exc:  # a value out of its range: name the option too
        found = re.search(r"parameter (\w+)", str(exc))
        option = OPTIONS.get(found.group(1)) if found else None
        raise CosimError(f"{option}: {exc}" if option else str(exc)) from None
    out = Path(args.out)
    atomic_write(out, format_waypoints(rows))
    print(f"wrote {out}: {len(rows)} waypoints, {trajectory.length:.6g} m of path, "
          f"{trajectory.end_time:.6g} s from rest to the last waypoint")
    print(f"  fly it with: auv-cosim run --waypoints {out}" + "".join(f" {o}" for o in _reference_options(settings)))
    return 0


COMMANDS = {"mission": cmd_mission}

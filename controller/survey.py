"""Waypoint tables of common missions (docs/missions.md): lawnmower surveys, transects with a
descent and an ascent, and depth profiles at a given flight-path angle.

Pure functions of their arguments; each returns a table of :class:`controller.mission.Waypoint`
that :class:`controller.mission.WaypointTrajectory` flies with the same settings. Angles are
in rad, headings from north toward east, positions NED in m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from auv_model.errors import ParameterError

from .mission import (MissionError, MissionSettings, Waypoint, plan_path, speed_change_distance)
from .reference import _finite_value as _finite

#: Sides a survey's lines can advance to, relative to the first line's heading.
SIDES = ("right", "left")


def _positive(owner: str, name: str, value: float, *, allow_zero: bool = False) -> float:
    value = _finite(owner, name, value)
    if value < 0.0 or (value == 0.0 and not allow_zero):
        raise ParameterError(f"{owner} parameter {name} must be {'>= 0' if allow_zero else '> 0'}, got {value}")
    return value


@dataclass(frozen=True)
class LawnmowerSurvey:
    """A lawnmower (boustrophedon) survey: ``lines`` parallel lines of ``line_length`` m,
    ``spacing`` m apart, at depth ``depth``, the first starting at ``origin`` (x, y) and
    running along ``heading``; the next lines lie to the ``side`` ("right" or "left") of it,
    flown in alternate directions.

    :meth:`waypoints` places the U-turns' corners beyond the lines' ends so that every line is
    flown straight over its whole length, at the line speed: a U-turn and, with ``turn_speed``,
    the slow-down to it and the speed-up after it, happen outside the lines. ``run_in`` (m)
    starts the mission that far before the first line, so that the start from rest happens
    before it. ``speed`` (m/s): the lines' speed (None: the mission's cruise speed);
    ``turn_speed`` (m/s): the U-turns' speed (None: the lines' speed).
    """

    lines: int
    line_length: float
    spacing: float
    depth: float
    origin: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0
    side: str = "right"
    speed: float | None = None
    turn_speed: float | None = None
    run_in: float = 0.0

    def __post_init__(self) -> None:
        owner = "survey"
        if isinstance(self.lines, bool) or not isinstance(self.lines, int) or self.lines < 1:
            raise ParameterError(f"survey parameter lines must be a whole number >= 1, got {self.lines!r}")
        for name in ("line_length", "spacing"):
            object.__setattr__(self, name, _positive(owner, name, getattr(self, name)))
        object.__setattr__(self, "run_in", _positive(owner, "run_in", self.run_in, allow_zero=True))
        object.__setattr__(self, "depth", _finite(owner, "depth", self.depth))
        object.__setattr__(self, "heading", _finite(owner, "heading", self.heading))
        if len(self.origin) != 2:
            raise ParameterError(f"survey parameter origin must be (x, y), got {self.origin!r}")
        object.__setattr__(self, "origin", tuple(_finite(owner, f"origin {c}", v) for c, v in zip("xy", self.origin)))
        if self.side not in SIDES:
            raise ParameterError(f"survey parameter side must be one of {', '.join(SIDES)}, got {self.side!r}")
        for name in ("speed", "turn_speed"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _positive(owner, name, getattr(self, name)))

    def line_ends(self) -> tuple[tuple[tuple[float, float], tuple[float, float]], ...]:
        """((x, y) start, (x, y) end) of each line, in the order flown."""
        ux, uy = math.cos(self.heading), math.sin(self.heading)
        sign = 1.0 if self.side == "right" else -1.0
        px, py = -sign * uy, sign * ux  # towards the next line
        x0, y0 = self.origin
        out = []
        for k in range(self.lines):
            ax, ay = x0 + k * self.spacing * px, y0 + k * self.spacing * py
            bx, by = ax + self.line_length * ux, ay + self.line_length * uy
            out.append(((ax, ay), (bx, by)) if k % 2 == 0 else ((bx, by), (ax, ay)))
        return tuple(out)

    def waypoints(self, settings: MissionSettings = MissionSettings()) -> tuple[Waypoint, ...]:
        """The table, for a mission flown with ``settings`` (turn_radius, transition_length,
        acceleration and, without ``speed``, the cruise speed). Raises :class:`MissionError`
        when the U-turns do not fit the spacing (the problems of the table, as the trajectory
        would report them)."""
        if self.lines > 1 and self.spacing < 2.0 * settings.turn_radius:
            raise MissionError([f"spacing {self.spacing:g} m is less than 2 turn_radius = {2 * settings.turn_radius:g} m: "
                                "the U-turns between the lines do not fit: widen the spacing or lower turn_radius"], "survey")
        line_speed = settings.speed if self.speed is None else self.speed
        turn_speed = line_speed if self.turn_speed is None else self.turn_speed
        slow_down = speed_change_distance(line_speed, min(line_speed, turn_speed), settings.acceleration)
        # where a U-turn starts, before its corners, does not depend on how far out they are:
        # measure it on a table with the corners one turn_radius out
        trial = self._table(settings.turn_radius + settings.transition_length, line_speed, turn_speed)
        plan, problems = plan_path(trial, settings)
        if plan is None:
            raise MissionError(problems, "survey")
        reach = settings.turn_radius + settings.transition_length
        if plan.turns:
            turn = plan.turns[0]
            corner = trial[turn.first]
            ux, uy = math.cos(self.heading), math.sin(self.heading)
            reach = (corner.x - turn.start[0]) * ux + (corner.y - turn.start[1]) * uy
        table = self._table(reach + slow_down, line_speed, turn_speed)
        plan, problems = plan_path(table, settings)
        if plan is None:
            raise MissionError(problems, "survey")
        return table

    def _table(self, out: float, line_speed: float, turn_speed: float) -> tuple[Waypoint, ...]:
        """Waypoints with the U-turns' corners ``out`` m beyond the lines' ends."""
        ends = self.line_ends()
        ux, uy = math.cos(self.heading), math.sin(self.heading)
        z = self.depth
        given = self.speed is not None or self.turn_speed is not None
        line_v = line_speed if given else None
        turn_v = turn_speed if given else None
        (sx, sy), _ = ends[0]
        rows = [Waypoint(sx - self.run_in * ux, sy - self.run_in * uy, z, line_v)]
        for k in range(len(ends) - 1):
            forward = 1.0 if k % 2 == 0 else -1.0
            _, (ex, ey) = ends[k]
            (nx, ny), _ = ends[k + 1]
            rows.append(Waypoint(ex + forward * out * ux, ey + forward * out * uy, z, turn_v))
            rows.append(Waypoint(nx + forward * out * ux, ny + forward * out * uy, z, line_v))
        _, (ex, ey) = ends[-1]
        rows.append(Waypoint(ex, ey, z, None))
        return tuple(rows)


def transect(
    *, length: float, depth: float, surface_depth: float, flight_path_angle: float,
    start: tuple[float, float] = (0.0, 0.0), heading: float = 0.0, end_depth: float | None = None,
    speed: float | None = None,
) -> tuple[Waypoint, ...]:
    """A transect: from ``start`` at ``surface_depth``, a descent to ``depth`` at
    ``flight_path_angle`` (rad), ``length`` m at that depth along ``heading``, and an ascent to
    ``end_depth`` (default: ``surface_depth``) at the same angle; four waypoints."""
    owner = "transect"
    length = _positive(owner, "length", length)
    gamma = _positive(owner, "flight_path_angle", flight_path_angle)
    if not gamma < 0.5 * math.pi:
        raise ParameterError(f"transect parameter flight_path_angle must be < pi/2 rad (90 deg), got {gamma}")
    z1 = _finite(owner, "depth", depth)
    z0 = _finite(owner, "surface_depth", surface_depth)
    z2 = z0 if end_depth is None else _finite(owner, "end_depth", end_depth)
    heading = _finite(owner, "heading", heading)
    if speed is not None:
        speed = _positive(owner, "speed", speed)
    ux, uy = math.cos(heading), math.sin(heading)
    x0, y0 = (_finite(owner, f"start {c}", v) for c, v in zip("xy", start))
    down = abs(z1 - z0) / math.tan(gamma)
    up = abs(z2 - z1) / math.tan(gamma)
    along = (0.0, down, down + length, down + length + up)
    depths = (z0, z1, z1, z2)
    return tuple(Waypoint(x0 + a * ux, y0 + a * uy, z, None if i == 3 else speed)
                 for i, (a, z) in enumerate(zip(along, depths)))


def depth_profile(track: Sequence[Sequence[float]], flight_path_angle: float) -> tuple[Waypoint, ...]:
    """The track with each change of depth flown at ``flight_path_angle`` (rad) from the
    waypoint where it starts, then level: a waypoint is inserted where the new depth is reached
    (none where the leg's own slope is that angle). A leg too short for its depth change at
    that angle is a :class:`MissionError` naming it."""
    gamma = _positive("depth profile", "flight_path_angle", flight_path_angle)
    if not gamma < 0.5 * math.pi:
        raise ParameterError(f"depth profile parameter flight_path_angle must be < pi/2 rad (90 deg), got {gamma}")
    rows = [Waypoint(*w) for w in track]
    if len(rows) < 2:
        raise MissionError([f"a depth profile needs at least two waypoints, got {len(rows)}"], "depth profile")
    slope = math.tan(gamma)
    out = [rows[0]]
    problems = []
    for k, (a, b) in enumerate(zip(rows, rows[1:])):
        horizontal = math.hypot(b.x - a.x, b.y - a.y)
        dz = b.z - a.z
        need = abs(dz) / slope
        if need > horizontal * (1.0 + 1e-9):
            problems.append(f"leg {k} (waypoints {k} to {k + 1}): a depth change of {dz:.6g} m at "
                            f"{math.degrees(gamma):.4g} deg needs {need:.6g} m, the leg is {horizontal:.6g} m long")
        elif need < horizontal * (1.0 - 1e-9) and dz != 0.0:
            f = need / horizontal
            out.append(Waypoint(a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), b.z, a.speed))
        out.append(b)
    if problems:
        raise MissionError(problems, "depth profile")
    return tuple(out)

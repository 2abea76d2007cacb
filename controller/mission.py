"""Missions: a table of waypoints becomes a reference trajectory the vehicle can fly (docs/missions.md).

A mission is a table of waypoints (x, y, z NED in m, optionally a speed in m/s for the leg
that starts there) and :class:`MissionSettings` (cruise speed, turn radius, transition length,
acceleration). :class:`WaypointTrajectory` turns them into p_d(t) with ``evaluate(t) ->
(p_d, p_d_dot, p_d_ddot)``, like :class:`controller.reference.Spiral`:

* straight legs between the waypoints; at each interior waypoint a turn in the plane of its
  two legs, where the curvature rises smoothly from zero to a peak and falls back to zero
  (a symmetric bump, each half a quintic "smootherstep" ramp, so the curvature and its rate are
  continuous). The turn replaces the circular arc of radius ``turn_radius`` tangent to both
  legs, and starts ``transition_length cos(delta / 2)`` before that arc would (delta: the
  angle turned through). Two turns whose extended footprints meet on the leg between them, in
  the same plane and the same sense (a survey's U-turn), are flown as one;
* a speed profile along the path: from rest at the first waypoint to the first leg's speed,
  constant through every turn (the lower of the speeds of the legs it joins), and smooth
  changes on the straight parts of the legs, each with a peak acceleration of
  ``acceleration`` (quintic in time, so the acceleration is continuous);
* p_d, p_d_dot and p_d_ddot continuous everywhere (the path's curvature is continuous, the
  speed's derivative is continuous). Before t = 0 p_d rests at the first waypoint; the mission
  ends at :attr:`WaypointTrajectory.end_time`, when p_d passes the last waypoint; after that
  p_d runs on along the last leg's direction at the last leg's speed.

Everything is computed at construction; :meth:`WaypointTrajectory.evaluate` is a bisection over
the pieces, a polynomial, one cosine and one sine, and (in turns) a quintic Hermite
interpolation of a precomputed table of the turn's position (exact values, slopes and
curvatures at the knots). Feasibility is checked before anything runs: every problem found
(table, geometry, the vehicle's speed, turn-rate and pitch limits) is one line of one
:class:`MissionError`.

Plain floats and the standard library only: this runs inside the WaypointReference FMU.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from bisect import bisect_right
from typing import Any, NamedTuple

from auv_model import AUVModel, CANONICAL, VehicleParameters
from auv_model import tables
from auv_model.errors import InfeasibleReferenceError, ParameterError

from .parameters import NOMINAL, ControllerParameters
from .reference import _finite_value

Vector3 = tuple[float, float, float]


class MissionError(InfeasibleReferenceError):
    """A waypoint table or mission setting that cannot become a trajectory.

    ``problems`` holds every problem found, one line each, naming the waypoint, leg or turn and
    the limit; the message is those lines.
    """

    def __init__(self, problems: Sequence[str], subject: str = "mission") -> None:
        self.problems = tuple(problems)
        self.subject = subject
        head = f"{subject}: {len(self.problems)} problem{'s' if len(self.problems) != 1 else ''}"
        super().__init__(head + "".join(f"\n  {p}" for p in self.problems))


# ======================================================================= waypoint table


class Waypoint(NamedTuple):
    """One row of a waypoint table: NED position (m) and the speed (m/s) of the leg that starts
    here (None: the mission's cruise speed; not used on the last row)."""

    x: float
    y: float
    z: float
    speed: float | None = None


#: The columns of a waypoint table, in file order; ``speed`` is optional.
COLUMNS = ("x", "y", "z", "speed")


def parse_waypoints(text: str, source: str = "waypoint table") -> tuple[Waypoint, ...]:
    """The waypoints of a CSV table: a header naming the columns ``x, y, z`` and optionally
    ``speed`` (any order, case-insensitive), then one row per waypoint. Rows are separated by
    newlines or by ``;`` (so that a table fits on one line, as an FMU String parameter or a
    ``--param`` value); blank rows and rows starting with ``#`` are skipped. A ``speed`` cell
    may be empty or, as the last column, left out (the cruise speed).

    Raises :class:`MissionError` listing every malformed row by its line number (row number
    in a one-line table).
    """
    rows = _rows(text)
    if not rows:
        raise MissionError(["the table is empty: expected a header 'x,y,z[,speed]' and at least two waypoints"], source)
    (head_no, header), body = rows[0], rows[1:]
    names = [c.strip().lower() for c in header]
    problems = []
    missing = [c for c in COLUMNS[:3] if c not in names]
    unknown = [c for c in names if c not in COLUMNS]
    duplicate = sorted({c for c in names if names.count(c) > 1})
    if missing or unknown or duplicate:
        detail = "; ".join(filter(None, (
            f"missing {', '.join(missing)}" if missing else "",
            f"unknown {', '.join(repr(c) for c in unknown)}" if unknown else "",
            f"repeated {', '.join(duplicate)}" if duplicate else "",
        )))
        raise MissionError([f"line {head_no}: the header must name the columns x, y, z and optionally speed "
                            f"({detail}; got {','.join(header)!r})"], source)
    index = {c: names.index(c) for c in COLUMNS if c in names}
    waypoints = []
    for number, cells in body:
        if len(cells) < len(names) and all(c == "speed" for c in names[len(cells):]):
            cells = cells + [""] * (len(names) - len(cells))  # an optional last column left out
        if len(cells) != len(names):
            problems.append(f"line {number}: expected {len(names)} values ({','.join(names)}), got {len(cells)}")
            continue
        values: dict[str, float | None] = {}
        for column, i in index.items():
            cell = cells[i].strip()
            if column == "speed" and cell == "":
                values[column] = None
                continue
            try:
                values[column] = float(cell)
            except ValueError:
                problems.append(f"line {number}: column {column}: {cell!r} is not a number")
                continue
        if len(values) == len(index):
            waypoints.append(Waypoint(values["x"], values["y"], values["z"], values.get("speed")))
    if problems:
        raise MissionError(problems, source)
    return tuple(waypoints)


def _rows(text: str) -> list[tuple[int, list[str]]]:
    """(line number, cells) of the non-blank, non-comment rows of ``text`` (newline or ';' separated)."""
    lines = text.splitlines()
    if len(lines) <= 1 and ";" in text:
        lines = text.split(";")
    out = []
    for number, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        out.append((number, next(csv.reader([line]))))
    return out


def read_waypoints(path: str | os.PathLike[str]) -> tuple[Waypoint, ...]:
    """The waypoints of a CSV file (see :func:`parse_waypoints`); errors name the file and line."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            text = f.read()
    except OSError as exc:
        raise MissionError([f"cannot read the waypoint table: {exc.strerror or exc}"], os.fspath(path)) from exc
    return parse_waypoints(text, os.fspath(path))


def format_waypoints(waypoints: Iterable[Waypoint], *, separator: str = "\n") -> str:
    """The CSV text of a table: a header, then one row per waypoint (``repr`` floats, so that a
    table read back is the same); the ``speed`` column only when some row has a speed.
    ``separator=";"`` writes the one-line form."""
    rows = [Waypoint(*w) for w in waypoints]
    with_speed = any(w.speed is not None for w in rows)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS if with_speed else COLUMNS[:3])
    for w in rows:
        cells = [repr(float(w.x)), repr(float(w.y)), repr(float(w.z))]
        if with_speed:
            cells.append("" if w.speed is None else repr(float(w.speed)))
        writer.writerow(cells)
    return separator.join(out.getvalue().splitlines()) + ("\n" if separator == "\n" else "")


def write_waypoints(path: str | os.PathLike[str], waypoints: Iterable[Waypoint]) -> None:
    """Write a table as CSV (see :func:`format_waypoints`)."""
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(format_waypoints(waypoints))


# =========================================================================== settings


def _s(default: float, unit: str, description: str) -> Any:
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class MissionSettings:
    """How a waypoint table is flown (the WaypointReference FMU's parameters of the same names)."""

    speed: float = _s(1.0, "m/s", "cruise speed along the path (legs without a speed of their own)")
    turn_radius: float = _s(10.0, "m", "radius of the circular arc each turn replaces (its footprint on the legs)")
    transition_length: float = _s(
        15.0, "m", "how far before that arc a turn starts (times cos(delta/2), delta the angle turned)")
    acceleration: float = _s(0.05, "m/s2", "peak acceleration of the start from rest and of every speed change")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, self.check_value(f.name, getattr(self, f.name)))

    @staticmethod
    def check_value(name: str, value: Any) -> float:
        """``value`` for the setting ``name`` checked against its valid range; returns it as a
        float. Raises :class:`ParameterError` naming the setting and its range."""
        value = _finite_value("mission", name, value)
        if name == "transition_length":
            if value < 0.0:
                raise ParameterError(f"mission parameter transition_length must be >= 0 m, got {value}")
        elif value <= 0.0:
            raise ParameterError(f"mission parameter {name} must be > 0, got {value}")
        return value

    def replace(self, **changes: float) -> "MissionSettings":
        return dataclasses.replace(self, **changes)


def settings_table() -> tuple[tuple[str, Any, str, str], ...]:
    """(name, default, unit, description) of every mission setting."""
    return tables.table(MissionSettings)


#: The controller parameters (FMU names) a mission is checked against: the actuator limits and
#: the guidance's surge floor and pitch clip.
LIMIT_PARAMETERS = ("tau_max.X", "tau_max.M", "tau_max.N", "u_min", "theta_max")

#: The WaypointReference FMU's default table: the lawnmower survey of docs/missions.md (4 lines
#: of 100 m, 20 m apart, at 10 m depth, as :class:`controller.survey.LawnmowerSurvey` makes it
#: for the default settings).
DEFAULT_WAYPOINTS = ("x,y,z\n0.0,0.0,10.0\n110.0,0.0,10.0\n110.0,20.0,10.0\n-10.0,20.0,10.0\n"
                     "-10.0,40.0,10.0\n110.0,40.0,10.0\n110.0,60.0,10.0\n0.0,60.0,10.0\n")

WAYPOINTS_PARAMETER = (
    "waypoints", DEFAULT_WAYPOINTS, "",
    "the waypoint table: CSV text with a header x,y,z[,speed], rows separated by newlines or ';' (NED, m, m/s)",
)


def mission_parameter_table() -> tuple[tuple[str, Any, str, str], ...]:
    """(FMU name, default, unit, description) of the WaypointReference FMU's own parameters: the
    mission settings, the limits it is checked against (defaults: the controller's) and the table.
    The FMU also takes the vehicle's parameters (:func:`auv_model.parameter_table`)."""
    from .parameters import parameter_table as controller_table

    limits = {row[0]: row for row in controller_table()}
    return settings_table() + tuple(limits[name] for name in LIMIT_PARAMETERS) + (WAYPOINTS_PARAMETER,)


def trajectory_from_parameters(values: Mapping[str, Any]) -> "WaypointTrajectory":
    """The trajectory the WaypointReference FMU flies for these parameter values (FMU names, as
    in :func:`mission_parameter_table` and the vehicle's table; a name not given takes its
    default): the table from ``waypoints`` (CSV text), the settings, and the limits and vehicle
    it is checked against. Raises :class:`MissionError` with every problem, as the FMU's
    initialization does, or :class:`ParameterError` for an unknown name or a value out of range."""
    from auv_model import parameter_names as vehicle_names

    known = {row[0] for row in mission_parameter_table()} | set(vehicle_names())
    unknown = sorted(set(values) - known)
    if unknown:
        raise ParameterError(f"unknown WaypointReference parameter(s) {unknown}; valid names: {sorted(known)}")
    settings = tables.from_values(MissionSettings, {n: values[n] for n in tables.names(MissionSettings) if n in values})
    limits = {n: values[n] for n in LIMIT_PARAMETERS if n in values}
    for name, value in limits.items():
        ControllerParameters.check_value(name, value)
    controller = tables.from_values(ControllerParameters, limits)
    vehicle = VehicleParameters(**{n: values[n] for n in vehicle_names() if n in values})
    rows = parse_waypoints(values.get(WAYPOINTS_PARAMETER[0], DEFAULT_WAYPOINTS), f"parameter {WAYPOINTS_PARAMETER[0]}")
    try:
        return WaypointTrajectory(rows, settings, vehicle=vehicle, controller=controller)
    except MissionError as exc:
        raise MissionError(exc.problems, "the mission cannot be flown") from None


# ===================================================================== vehicle limits


@dataclass(frozen=True)
class VehicleLimits:
    """What the vehicle can hold, from its model and the actuator limits tau_max.X, M, N (the
    vehicle's, whether or not the controller clips to them), and the guidance's floor u_min and
    pitch clip theta_max.

    All balances are steady (nu_dot = 0, no roll: p = 0) from the model's equations
    M nu_dot = tau + f(nu), with tau = [X, 0, 0, 0, M, N]: the sway and heave rows (no force
    there) give the side-slip v and the heave w the vehicle settles at for a surge speed u and
    pitch and yaw rates q, r; the surge, pitch and yaw rows then give the X, M and N that hold
    that motion (docs/missions.md).
    """

    model: AUVModel
    tau_max: tuple[float, float, float]
    u_min: float
    theta_max: float

    @classmethod
    def of(cls, vehicle: VehicleParameters = CANONICAL, controller: ControllerParameters = NOMINAL) -> "VehicleLimits":
        return cls(AUVModel(vehicle), controller.tau_max, controller.u_min, controller.theta_max)

    def _balance(self, row: int, u: float, rate_index: int, rate: float) -> float:
        """The sway (row 1, rate r) or heave (row 2, rate q) velocity at which the force of that
        row vanishes: f_row is strictly decreasing in it (damping), found by regula falsi with
        the Illinois step on a bracket that doubles until it holds the root."""
        f = self.model.hydrodynamic_forces
        nu = [u, 0.0, 0.0, 0.0, 0.0, 0.0]
        nu[rate_index] = rate

        def force(x: float) -> float:
            nu[row] = x
            return f(nu)[row]

        f0 = force(0.0)
        if f0 == 0.0:
            return 0.0
        a, fa = 0.0, f0
        b = 1.0 if f0 > 0.0 else -1.0  # the root lies on the side the force points to
        fb = force(b)
        while (fb > 0.0) == (f0 > 0.0):
            a, fa = b, fb
            b *= 2.0
            if abs(b) > 1e6:  # no damping in this direction: no steady motion
                return math.inf
            fb = force(b)
        side = 0
        for _ in range(100):
            x = b - fb * (b - a) / (fb - fa)
            fx = force(x)
            if fx == 0.0 or abs(x - b) <= 1e-15 * max(1.0, abs(x)):
                return x
            if (fx > 0.0) == (fb > 0.0):
                b, fb = x, fx
                if side == -1:
                    fa *= 0.5
                side = -1
            else:
                a, fa = x, fx
                if side == 1:
                    fb *= 0.5
                side = 1
        return x

    def steady_forces(self, u: float, q: float = 0.0, r: float = 0.0, a: float = 0.0) -> tuple[float, float, float]:
        """(X, M, N) that hold surge u (m/s), pitch rate q and yaw rate r (rad/s) with the sway
        and heave in balance, plus the surge force of an acceleration ``a`` (m/s^2) along the
        path (m11 a); an infinite value where no steady motion exists."""
        v = self._balance(1, u, 5, r)
        w = self._balance(2, u, 4, q)
        if not (math.isfinite(v) and math.isfinite(w)):
            return (math.inf, math.inf, math.inf)
        f = self.model.hydrodynamic_forces([u, v, w, 0.0, q, r])
        return (self.model.M_entries[0, 0] * a - f[0], -f[4], -f[5])

    def max_speed(self) -> float:
        """The largest surge speed the propeller holds on a straight line (|X| <= tau_max.X)."""
        X_max = self.tau_max[0]
        lo, hi = 0.0, 1.0
        while self.steady_forces(hi)[0] < X_max:
            hi *= 2.0
            if hi > 1e4:
                return math.inf
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if self.steady_forces(mid)[0] <= X_max:
                lo = mid
            else:
                hi = mid
        return lo

    def max_rate(self, u: float, axis: str) -> float:
        """The largest yaw (``axis="r"``) or pitch (``"q"``) rate, rad/s, for which every steady
        turn at surge ``u`` up to that rate (either sense) needs no more than tau_max.N (or M)."""
        index, limit = (2, self.tau_max[2]) if axis == "r" else (1, self.tau_max[1])

        def ok(rate: float) -> bool:
            for sign in (1.0, -1.0):
                q, r = (0.0, sign * rate) if axis == "r" else (sign * rate, 0.0)
                if not abs(self.steady_forces(u, q, r)[index]) <= limit:
                    return False
            return True

        step, rate = 0.01, 0.0
        while ok(rate + step):
            rate += step
            if rate > 100.0:
                return math.inf
        lo, hi = rate, rate + step
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if ok(mid):
                lo = mid
            else:
                hi = mid
        return lo


# ======================================================================= turn geometry
#
# A turn through the angle delta is a symmetric bump of curvature. With u = s / L in [0, 2]
# (L the half-length), the curvature is kappa(s) = (delta / L) g(u) for u <= 1 and
# (delta / L) g(2 - u) after, with g the smootherstep 6u^5 - 15u^4 + 10u^3 (g(0) = 0,
# g(1) = 1, g' and g'' zero at both ends), so that the heading theta(u) = delta G(u),
# G = u^6 - 3u^5 + 2.5u^4 (G(1) = 1/2), turns through delta/2 in each half. The shape for a
# given delta is the same at every scale: the position is L times that of the unit bump
# (L = 1), whose first half is tabulated at _KNOTS + 1 knots (value, slope, curvature) and
# interpolated by quintic Hermite polynomials; the second half is the first mirrored.

_KNOTS = 64

# 8-point Gauss-Legendre nodes and weights on [-1, 1]
_GL_X = (-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
         0.1834346424956498, 0.5255324099163290, 0.7966664774136267, 0.9602898564975363)
_GL_W = (0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
         0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763)


def smootherstep(u: float) -> float:
    """g(u) = 6u^5 - 15u^4 + 10u^3: 0 at 0, 1 at 1, first and second derivatives 0 at both ends."""
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def smootherstep_integral(u: float) -> float:
    """G(u) = integral of g from 0 to u = u^6 - 3u^5 + 2.5u^4 (G(1) = 1/2)."""
    u2 = u * u
    return u2 * u2 * (2.5 + u * (-3.0 + u))


def smootherstep_slope(u: float) -> float:
    """g'(u) = 30 u^2 (1 - u)^2 (peak 1.875 at u = 1/2)."""
    w = u * (1.0 - u)
    return 30.0 * w * w


class UnitBump:
    """The first half (u in [0, 1]) of the unit bump turning through ``angle``: knots of
    (X, Y, X', Y', X'', Y'') and the end point and chord of the whole bump."""

    def __init__(self, angle: float) -> None:
        self.angle = angle
        n = _KNOTS
        h = 1.0 / n
        X = Y = 0.0
        knots = [self._knot(0.0, X, Y)]
        for j in range(n):
            a = j * h
            for xg, wg in zip(_GL_X, _GL_W):
                th = angle * smootherstep_integral(a + 0.5 * h * (xg + 1.0))
                X += 0.5 * h * wg * math.cos(th)
                Y += 0.5 * h * wg * math.sin(th)
            knots.append(self._knot((j + 1) * h, X, Y))
        self.knots = tuple(knots)
        self.h = h
        # the whole bump's end point P(2) = P(1) + e^{i delta} conj(P(1)) (complex notation)
        c, s = math.cos(angle), math.sin(angle)
        self.apex = (X, Y)
        self.end = (X + c * X + s * Y, Y + s * X - c * Y)
        self.chord = math.hypot(*self.end)
        self.length = 2.0

    def _knot(self, u: float, X: float, Y: float) -> tuple[float, ...]:
        th = self.angle * smootherstep_integral(u)
        k = self.angle * smootherstep(u)
        c, s = math.cos(th), math.sin(th)
        return (X, Y, c, s, -k * s, k * c)

    def position(self, u: float) -> tuple[float, float]:
        """(X, Y) of the first half at u in [0, 1]: quintic Hermite between the knots."""
        j = min(int(u / self.h), _KNOTS - 1)
        k0, k1 = self.knots[j], self.knots[j + 1]
        h = self.h
        t = (u - j * h) / h
        t2 = t * t
        t3 = t2 * t
        # quintic Hermite basis (value, first and second derivative at both ends)
        h00 = 1.0 + t3 * (-10.0 + t * (15.0 - 6.0 * t))
        h10 = t * (1.0 + t2 * (-6.0 + t * (8.0 - 3.0 * t)))
        h20 = 0.5 * t2 * (1.0 + t * (-3.0 + t * (3.0 - t)))
        h01 = 1.0 - h00
        h11 = t3 * (-4.0 + t * (7.0 - 3.0 * t))
        h21 = 0.5 * t3 * (1.0 + t * (-2.0 + t))
        hh = h * h
        return (
            h00 * k0[0] + h01 * k1[0] + h * (h10 * k0[2] + h11 * k1[2]) + hh * (h20 * k0[4] + h21 * k1[4]),
            h00 * k0[1] + h01 * k1[1] + h * (h10 * k0[3] + h11 * k1[3]) + hh * (h20 * k0[5] + h21 * k1[5]),
        )


# =========================================================================== the plan


class Segment(NamedTuple):
    """A part of the mission: ``kind`` "leg" (the straight part of the leg from waypoint
    ``first`` to ``first + 1``; ``first == last``), "turn" (the turn at waypoints ``first`` to
    ``last``, one waypoint unless turns were joined) or "after" (the run-on past the last
    waypoint, ``first == last`` = its index); times in s, arc lengths in m."""

    kind: str
    first: int
    last: int
    start_time: float
    end_time: float
    start_distance: float
    end_distance: float


@dataclass(frozen=True)
class Turn:
    """One turn of the plan (a single waypoint, or several joined).

    ``first``..``last``: its waypoints; ``angle``: the angle turned through (rad); ``half_length``:
    L, the length of each half (m); ``peak_curvature``: delta / L (1/m); ``speed``: the constant
    speed through it (m/s); ``start``/``end``: where it leaves and joins the legs; ``lead``: how
    far before the arc of radius turn_radius it starts (m); ``miss_distance``: the least
    distance from the path to each of its waypoints (m).
    """

    first: int
    last: int
    angle: float
    half_length: float
    peak_curvature: float
    speed: float
    start: Vector3
    end: Vector3
    lead: float
    miss_distance: tuple[float, ...]
    bump: UnitBump = field(repr=False, compare=False)
    e1: Vector3 = field(repr=False)
    e2: Vector3 = field(repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "state", _turn_state(*self._tabulate()))

    def _frame(self, u: float) -> tuple[float, float, float]:
        """(heading theta, curvature kappa_u = L kappa) of the bump at u in [0, 2]."""
        delta = self.bump.angle
        if u <= 1.0:
            return delta * smootherstep_integral(u), delta * smootherstep(u)
        w = 2.0 - u
        return delta - delta * smootherstep_integral(w), delta * smootherstep(w)

    def _tabulate(self) -> tuple:
        """What :meth:`state` reads, in one tuple: per interval of u (2 _KNOTS of them over
        [0, 2]) the coefficients c_0..c_5 of the quintic in tau = (u - u_j) / h that takes each
        coordinate's value, h dP/du and h^2 d2P/du2 at both ends (the quintic Hermite
        interpolant, h = 1 / _KNOTS), in world coordinates; then _KNOTS / L, the angle, 1 / L and
        the plane's axes e1, e2. The second half's knots are the first half's mirrored:
        P(2 - w) = P(2) - e^{i delta} conj(P(w)) in the turn's plane."""
        bump, L, n = self.bump, self.half_length, _KNOTS
        h = 1.0 / n
        c, sn = math.cos(bump.angle), math.sin(bump.angle)
        ex, ey = bump.end
        e1, e2, p0 = self.e1, self.e2, self.start
        knots = []
        for j in range(2 * n + 1):
            if j <= n:
                X, Y = bump.knots[j][:2]
            else:
                Xm, Ym = bump.knots[2 * n - j][:2]
                X, Y = ex - (c * Xm + sn * Ym), ey - (sn * Xm - c * Ym)
            th, k = self._frame(j * h)
            ct, st = math.cos(th), math.sin(th)
            knots.append(tuple(tuple(L * (a * e1[i] + b * e2[i]) + (p0[i] if m == 0 else 0.0) for i in range(3))
                               for m, (a, b) in enumerate(((X, Y), (h * ct, h * st), (-h * h * k * st, h * h * k * ct)))))
        rows = []
        for j in range(2 * n):
            (p_0, m_0, a_0), (p_1, m_1, a_1) = knots[j], knots[j + 1]
            row = []
            for i in range(3):
                d = p_1[i] - p_0[i]
                row += [p_0[i], m_0[i], 0.5 * a_0[i],
                        10.0 * d - 6.0 * m_0[i] - 4.0 * m_1[i] - 1.5 * a_0[i] + 0.5 * a_1[i],
                        -15.0 * d + 8.0 * m_0[i] + 7.0 * m_1[i] + 1.5 * a_0[i] - a_1[i],
                        6.0 * d - 3.0 * (m_0[i] + m_1[i]) - 0.5 * a_0[i] + 0.5 * a_1[i]]
            rows.append(tuple(row))
        return (tuple(rows), n / L, bump.angle, 1.0 / L, *e1, *e2)

    def local(self, s: float) -> tuple[Vector3, Vector3, Vector3]:
        """(position, unit tangent, curvature vector kappa n) at arc length s from the start."""
        f = self.state(s, 1.0, 0.0)
        return f[0:3], f[3:6], f[6:9]

    def state(self, s: float, v: float, a: float, tag: Any = None) -> tuple:
        """(p, v t, a t + v^2 kappa n) as nine floats, then ``tag``, at arc length s from the
        start, for a speed v and an acceleration a along the path (t the unit tangent, kappa n
        the curvature vector). Each turn replaces this by its own closure (:func:`_turn_state`)."""
        raise NotImplementedError

    @property
    def length(self) -> float:
        return 2.0 * self.half_length


def _turn_state(rows, scale, delta, inv_L, e1x, e1y, e1z, e2x, e2y, e2z):
    """A turn's :meth:`Turn.state`, its tables and constants bound as local names (the hot path
    of the WaypointReference FMU): the knot interval's quintics by Horner for the position, the
    heading and curvature from their polynomials. A turn in a horizontal plane (a survey's) gets
    a variant without the vertical terms, which are all zero."""
    last = 2 * _KNOTS - 1
    cos, sin = math.cos, math.sin
    dk = delta * inv_L

    def frame(s):
        """(interval, tau, heading, curvature) at arc length s."""
        x = s * scale
        j = int(x)
        if j > last:
            j = last
        elif j < 0:
            j = 0
        u = s * inv_L
        if u <= 1.0:
            u3 = u * u * u
            return j, x - j, delta * u3 * u * (2.5 + u * (-3.0 + u)), dk * u3 * (10.0 + u * (-15.0 + 6.0 * u))
        w = 2.0 - u
        w3 = w * w * w
        return j, x - j, delta - delta * w3 * w * (2.5 + w * (-3.0 + w)), dk * w3 * (10.0 + w * (-15.0 + 6.0 * w))

    if e1z == 0.0 and e2z == 0.0:
        z = rows[0][12]

        def state(s, v, a, tag=None):
            j, t, th, k = frame(s)
            (x0, x1, x2, x3, x4, x5, y0, y1, y2, y3, y4, y5) = rows[j][:12]
            c, sn = cos(th), sin(th)
            tx, ty = c * e1x + sn * e2x, c * e1y + sn * e2y
            vk = v * v * k
            nx, ny = -sn * vk, c * vk
            return (
                x0 + t * (x1 + t * (x2 + t * (x3 + t * (x4 + t * x5)))),
                y0 + t * (y1 + t * (y2 + t * (y3 + t * (y4 + t * y5)))),
                z, v * tx, v * ty, 0.0, a * tx + nx * e1x + ny * e2x, a * ty + nx * e1y + ny * e2y, 0.0, tag,
            )

        return state

    def state(s, v, a, tag=None):
        j, t, th, k = frame(s)
        (x0, x1, x2, x3, x4, x5, y0, y1, y2, y3, y4, y5, z0, z1, z2, z3, z4, z5) = rows[j]
        c, sn = cos(th), sin(th)
        tx, ty, tz = c * e1x + sn * e2x, c * e1y + sn * e2y, c * e1z + sn * e2z
        vk = v * v * k
        nx, ny = -sn * vk, c * vk
        return (
            x0 + t * (x1 + t * (x2 + t * (x3 + t * (x4 + t * x5)))),
            y0 + t * (y1 + t * (y2 + t * (y3 + t * (y4 + t * y5)))),
            z0 + t * (z1 + t * (z2 + t * (z3 + t * (z4 + t * z5)))),
            v * tx, v * ty, v * tz,
            a * tx + nx * e1x + ny * e2x, a * ty + nx * e1y + ny * e2y, a * tz + nx * e1z + ny * e2z,
            tag,
        )

    return state

def _sub(a: Sequence[float], b: Sequence[float]) -> Vector3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Sequence[float], b: Sequence[float]) -> Vector3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a: Sequence[float]) -> float:
    return math.sqrt(_dot(a, a))


def _unit(a: Sequence[float]) -> Vector3:
    n = _norm(a)
    return (a[0] / n, a[1] / n, a[2] / n)


def _axpy(p: Sequence[float], t: float, d: Sequence[float]) -> Vector3:
    return (p[0] + t * d[0], p[1] + t * d[1], p[2] + t * d[2])


#: Turn angles below this (rad) are no turn: the legs continue straight.
_STRAIGHT = 1e-9
#: Relative tolerance on lengths (fits, touching turns) and on the plane of joined turns.
_TOL = 1e-9
#: Legs shorter than this (m) repeat a waypoint.
_REPEATED = 1e-6


class _Corner(NamedTuple):
    index: int  # waypoint
    angle: float
    normal: Vector3 | None  # unit normal of the plane of the two legs, sense of the turn
    tangent: float  # R tan(angle / 2)


def _check_table(waypoints: Sequence[Waypoint]) -> list[str]:
    problems = []
    if len(waypoints) < 2:
        problems.append(f"a mission needs at least two waypoints, got {len(waypoints)}")
    for i, w in enumerate(waypoints):
        for name, value in zip(COLUMNS, w):
            if name == "speed" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                problems.append(f"waypoint {i}: {name} = {value!r} is not a finite number")
    if not problems:
        for i in range(len(waypoints) - 1):
            if _norm(_sub(waypoints[i + 1][:3], waypoints[i][:3])) <= _REPEATED:
                problems.append(f"waypoints {i} and {i + 1} are the same point ({_xyz(waypoints[i])}): "
                                f"consecutive waypoints must be more than {_REPEATED:g} m apart")
    return problems


def _xyz(w: Sequence[float]) -> str:
    return f"x = {w[0]:.6g}, y = {w[1]:.6g}, z = {w[2]:.6g} m"


def _deg(angle: float) -> str:
    return f"{math.degrees(angle):.4g} deg"


@dataclass(frozen=True)
class _Plan:
    """The geometry: straight pieces and turns in path order, with their arc lengths."""

    pieces: tuple  # ("leg", k, start, direction, length, s0) or ("turn", Turn, s0)
    length: float
    turns: tuple[Turn, ...]
    end: Vector3  # the last waypoint
    end_direction: Vector3  # the last leg's direction
    last: int  # the last waypoint's index


def plan_path(waypoints: Sequence[Waypoint], settings: MissionSettings) -> tuple[_Plan | None, list[str]]:
    """The path's geometry (turns placed, legs cut) and the geometric problems; the plan is None
    when there are problems. Speeds enter only as the turns' constant speeds."""
    problems = _check_table(waypoints)
    if problems:
        return None, problems
    P = [tuple(float(c) for c in w[:3]) for w in waypoints]
    n = len(P)
    speeds = [settings.speed if w.speed is None else float(w.speed) for w in waypoints]
    d = [_unit(_sub(P[k + 1], P[k])) for k in range(n - 1)]
    ell = [_norm(_sub(P[k + 1], P[k])) for k in range(n - 1)]
    R, e = settings.turn_radius, settings.transition_length

    corners: dict[int, _Corner] = {}
    for i in range(1, n - 1):
        cos_a = max(-1.0, min(1.0, _dot(d[i - 1], d[i])))
        axis = _cross(d[i - 1], d[i])
        angle = math.atan2(_norm(axis), cos_a)
        if angle <= _STRAIGHT:
            continue
        if angle >= math.pi - 1e-12 or _norm(axis) == 0.0:
            problems.append(f"waypoint {i}: the path reverses there (the legs before and after it point in "
                            f"opposite directions); a turn needs legs that meet at less than 180 deg")
            continue
        corners[i] = _Corner(i, angle, _unit(axis), R * math.tan(0.5 * angle))
    # the arcs of radius R must fit on their legs
    for k in range(n - 1):
        need = (corners[k].tangent if k in corners else 0.0) + (corners[k + 1].tangent if k + 1 in corners else 0.0)
        if need > ell[k] * (1.0 + _TOL):
            at = [f"waypoint {i} ({_deg(corners[i].angle)})" for i in (k, k + 1) if i in corners]
            turns = f"turns at {' and '.join(at)} need" if len(at) > 1 else f"turn at {at[0]} needs"
            problems.append(
                f"leg {k} (waypoints {k} to {k + 1}) is {ell[k]:.6g} m long, but the {turns} "
                f"{need:.6g} m of it with turn_radius = {R:g} m (turn_radius tan(delta/2) on each side): "
                "move the waypoints apart or lower turn_radius")
    if problems:
        return None, problems

    # runs: turns whose extended footprints meet, in one plane and one sense, become one
    order = sorted(corners)
    runs: list[list[int]] = []
    for i in order:
        if runs and runs[-1][-1] == i - 1:
            prev = corners[i - 1]
            cur = corners[i]
            total = sum(corners[j].angle for j in runs[-1]) + cur.angle
            reach = prev.tangent + cur.tangent + e * (math.cos(0.5 * prev.angle) + math.cos(0.5 * cur.angle))
            if (reach >= ell[i - 1] * (1.0 - _TOL) and _dot(prev.normal, cur.normal) >= 1.0 - _TOL
                    and total <= math.pi * (1.0 + _TOL)):
                runs[-1].append(i)
                continue
        runs.append([i])

    # the lead of each run (e cos(delta/2)), shared with the neighbours where the legs are short,
    # after the speed changes the legs' straights must hold (see _time)
    angle_of = [min(math.pi, sum(corners[j].angle for j in run)) for run in runs]
    want = [e * math.cos(0.5 * a) for a in angle_of]
    lead = list(want)
    ending = {run[-1]: min(speeds[k] for k in range(run[0] - 1, run[-1] + 1)) for run in runs}
    starting = {run[0]: min(speeds[k] for k in range(run[0] - 1, run[-1] + 1)) for run in runs}
    reserve = []
    for k in range(n - 1):
        v_in = ending.get(k, 0.0 if k == 0 else min(speeds[k - 1], speeds[k]))
        v_out = starting.get(k + 1, speeds[k] if k == n - 2 else min(speeds[k], speeds[k + 1]))
        changes = 0.0
        if speeds[k] > 0.0 and settings.acceleration > 0.0:
            changes = (speed_change_distance(v_in, speeds[k], settings.acceleration)
                       + speed_change_distance(speeds[k], v_out, settings.acceleration))
        reserve.append(changes)
    for r in range(len(runs)):
        first, last = runs[r][0], runs[r][-1]
        # room on the leg before (leg first - 1) and after (leg last)
        for k, other in ((first - 1, want[r - 1] if r > 0 and runs[r - 1][-1] == first - 1 else 0.0),
                         (last, want[r + 1] if r + 1 < len(runs) and runs[r + 1][0] == last + 1 else 0.0)):
            gap = (ell[k] - (corners[k].tangent if k in corners else 0.0)
                   - (corners[k + 1].tangent if k + 1 in corners else 0.0) - reserve[k])
            gap = max(gap, 0.0)
            if want[r] + other > gap:
                lead[r] = min(lead[r], gap * want[r] / (want[r] + other) if want[r] + other > 0.0 else 0.0)

    turns = []
    for r, run in enumerate(runs):
        turn, problem = _place_turn(run, corners, P, d, ell, lead[r], speeds, R)
        if problem:
            problems.append(problem)
        else:
            turns.append(turn)
    if problems:
        return None, problems

    # pieces in path order, a straight piece per leg (or the part of it outside the turns)
    turn_at = {turn.first: turn for turn in turns}
    pieces: list[tuple] = []
    position, k, s = P[0], 0, 0.0
    while k < n - 1:
        turn = turn_at.get(k + 1)
        stop = P[k + 1] if turn is None else turn.start
        length = _dot(_sub(stop, position), d[k])
        if length < -1e-9 * max(1.0, ell[k]):
            what = "the turns at its ends overlap" if turn is not None else f"the turn before it ends past waypoint {k + 1}"
            problems.append(f"leg {k} (waypoints {k} to {k + 1}): {what} by {-length:.6g} m; "
                            "move the waypoints apart or lower turn_radius or transition_length")
        if length > 0.0:
            pieces.append(("leg", k, position, d[k], length, s))
            s += length
        if turn is None:
            position, k = P[k + 1], k + 1
        else:
            pieces.append(("turn", turn, s))
            s += turn.length
            position, k = turn.end, turn.last
    if problems:
        return None, problems
    return _Plan(tuple(pieces), s, tuple(turns), P[n - 1], d[n - 2], n - 1), []


def _place_turn(run, corners, P, d, ell, lead, speeds, R) -> tuple[Turn | None, str | None]:
    """The symmetric bump for a run of corners: from line A (the leg into the first corner) to
    line C (the leg out of the last), starting ``lead`` before the first arc and ending ``lead``
    after the last (the earlier of the two, mirrored, where they differ)."""
    first, last = run[0], run[-1]
    a, c = d[first - 1], d[last]
    normal = corners[first].normal
    e1 = a
    e2 = _cross(normal, e1)
    angle = min(sum(corners[j].angle for j in run), math.pi)
    P0 = _axpy(P[first], -(corners[first].tangent + lead), a)
    Q0 = _axpy(P[last], corners[last].tangent + lead, c)
    # in the turn's plane, origin P0, axes e1 (along A) and e2
    q = _sub(Q0, P0)
    qx, qy = _dot(q, e1), _dot(q, e2)
    nx, ny = math.cos(0.5 * angle), math.sin(0.5 * angle)  # the chord's direction
    mirrored_x = qx - qy * nx / ny  # the mirror image of Q0 on line A
    start_x = min(0.0, mirrored_x)
    start = _axpy(P0, start_x, e1)
    # chord length: Q = mirror of the start; |PQ| = 2 ((P - O) . n) with O . n = Q0 . n - qy / (2 ny)
    chord = -2.0 * (start_x * nx - (qx * nx + qy * ny) + qy / (2.0 * ny))
    label = f"waypoint {first}" if first == last else f"waypoints {first} to {last}"
    if not chord > 0.0:
        return None, f"turn at {label}: the legs leave no room for a turn of {_deg(angle)} in this sense"
    bump = UnitBump(angle)
    L = chord / bump.chord
    end = _axpy(_axpy(start, L * bump.end[0], e1), L * bump.end[1], e2)
    # the room: the start must lie on leg first - 1, the end on leg last
    problems = []
    back = _dot(_sub(P[first], start), a)
    if back > ell[first - 1] * (1.0 + _TOL):
        problems.append(f"it starts {back:.6g} m before waypoint {first}, beyond the start of leg {first - 1} "
                        f"({ell[first - 1]:.6g} m long)")
    ahead = _dot(_sub(end, P[last]), c)
    if ahead > ell[last] * (1.0 + _TOL):
        problems.append(f"it ends {ahead:.6g} m after waypoint {last}, beyond the end of leg {last} ({ell[last]:.6g} m long)")
    if problems:
        return None, f"turn at {label} does not fit: " + "; ".join(problems)
    speed = min(speeds[k] for k in range(first - 1, last + 1))
    turn = Turn(first, last, angle, L, angle / L, speed, start, end, lead - start_x, (), bump, e1, e2)
    object.__setattr__(turn, "miss_distance", tuple(_miss(turn, P[i]) for i in run))  # needs the turn's table
    return turn, None


def _miss(turn: Turn, point: Vector3, samples: int = 200) -> float:
    """The least distance from the turn to ``point`` (sampled, then refined by golden section)."""
    best = min(range(samples + 1), key=lambda j: _norm(_sub(turn.local(turn.length * j / samples)[0], point)))
    lo = turn.length * max(best - 1, 0) / samples
    hi = turn.length * min(best + 1, samples) / samples
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    f = lambda s: _norm(_sub(turn.local(s)[0], point))  # noqa: E731
    for _ in range(60):
        m1, m2 = hi - g * (hi - lo), lo + g * (hi - lo)
        if f(m1) < f(m2):
            hi = m2
        else:
            lo = m1
    return f(0.5 * (lo + hi))


# ===================================================================== speed profile


def speed_change_duration(v0: float, v1: float, acceleration: float) -> float:
    """Duration (s) of a smootherstep speed change from v0 to v1 whose peak acceleration is
    ``acceleration``: T = 1.875 |v1 - v0| / acceleration."""
    return 1.875 * abs(v1 - v0) / acceleration


def speed_change_distance(v0: float, v1: float, acceleration: float) -> float:
    """Arc length (m) covered by that speed change: T (v0 + v1) / 2."""
    return speed_change_duration(v0, v1, acceleration) * 0.5 * (v0 + v1)


class _Piece:
    """A stretch of the mission with one geometry (a straight or a turn) and one speed law:
    constant speed v0 (``T = 0``) or a smootherstep change by ``dv`` over ``T`` seconds."""

    __slots__ = ("t0", "s0", "v0", "dv", "T", "origin", "direction", "turn", "segment")

    def __init__(self, t0, s0, v0, dv, T, origin=None, direction=None, turn=None, segment=0) -> None:
        self.t0, self.s0, self.v0, self.dv, self.T = t0, s0, v0, dv, T
        self.origin, self.direction, self.turn, self.segment = origin, direction, turn, segment

    @property
    def duration(self) -> float:
        return self.T

    def distance(self, tau: float) -> float:
        if self.T == 0.0:
            return self.v0 * tau
        return self.v0 * tau + self.dv * self.T * smootherstep_integral(tau / self.T)


def _piece_state(piece: _Piece):
    """The piece's state(t) -> (p, p_dot, p_ddot as nine floats, segment index), its constants
    bound as local names."""
    t0, s0, v0, dv, T, segment = piece.t0, piece.s0, piece.v0, piece.dv, piece.T, piece.segment
    if piece.turn is not None:  # a turn, at constant speed
        turn_state = piece.turn.state

        def state(t):
            return turn_state(s0 + v0 * (t - t0), v0, 0.0, segment)

        return state
    (ox, oy, oz), (dx, dy, dz) = piece.origin, piece.direction
    vx, vy, vz = v0 * dx, v0 * dy, v0 * dz
    if T == 0.0:
        def state(t):
            s = s0 + v0 * (t - t0)
            return (ox + s * dx, oy + s * dy, oz + s * dz, vx, vy, vz, 0.0, 0.0, 0.0, segment)

        return state

    def state(t):
        w = (t - t0) / T
        w2 = w * w
        s = s0 + v0 * (t - t0) + dv * T * w2 * w2 * (2.5 + w * (-3.0 + w))
        v = v0 + dv * w2 * w * (10.0 + w * (-15.0 + 6.0 * w))
        a = dv / T * 30.0 * w2 * (1.0 - w) * (1.0 - w)
        return (ox + s * dx, oy + s * dy, oz + s * dz, v * dx, v * dy, v * dz, a * dx, a * dy, a * dz, segment)

    return state


# ======================================================================== trajectory


class WaypointTrajectory:
    """The reference trajectory of a mission (a :class:`controller.reference.Trajectory`).

    ``waypoints``: rows of (x, y, z) or (x, y, z, speed) (:class:`Waypoint`, tuples, or a table
    read by :func:`read_waypoints`); ``settings``: :class:`MissionSettings`; ``vehicle`` and
    ``controller``: the parameters whose limits the mission is checked against (the vehicle
    model, tau_max.X/M/N, u_min, theta_max). An infeasible mission raises
    :class:`MissionError` listing every problem (see :func:`check_mission`).
    """

    def __init__(
        self,
        waypoints: Iterable[Sequence[float]],
        settings: MissionSettings = MissionSettings(),
        *,
        vehicle: VehicleParameters = CANONICAL,
        controller: ControllerParameters = NOMINAL,
    ) -> None:
        self.waypoints = _as_waypoints(waypoints)
        self.settings = settings
        built = _build(self.waypoints, settings, VehicleLimits.of(vehicle, controller))
        if isinstance(built, list):
            raise MissionError(built)
        plan, pieces, segments, end_time = built
        self.turns: tuple[Turn, ...] = plan.turns
        self.length: float = plan.length
        #: the time (s) at which p_d passes the last waypoint: the mission's duration
        self.end_time: float = end_time
        self.segments: tuple[Segment, ...] = segments
        #: per piece: (t0, s0, v0, dv, T, turn, origin x, y, z, direction x, y, z, segment index)
        self._pieces = tuple((p.t0, p.s0, p.v0, p.dv, p.T, p.turn, *(p.origin or (0.0,) * 3),
                              *(p.direction or (0.0,) * 3), p.segment) for p in pieces)
        self._starts = [-math.inf] + [p.t0 for p in pieces[1:]]
        self._states = tuple(_piece_state(p) for p in pieces)
        self._segment_starts = [seg.start_time for seg in segments]

    def evaluate(self, t: float) -> tuple[Vector3, Vector3, Vector3]:
        """(p_d, p_d_dot, p_d_ddot) at time t (NED; m, m/s, m/s^2)."""
        f = self.state(t)
        return f[0:3], f[3:6], f[6:9]

    def state(self, t: float) -> tuple:
        """p_d, p_d_dot, p_d_ddot at time t as nine floats, then the index in :attr:`segments`
        of the segment p_d is on: the form the FMU outputs it in, with one look-up."""
        return self._states[bisect_right(self._starts, t) - 1](t)

    def segment_at(self, t: float) -> Segment:
        """The leg, turn or run-on the reference is on at time t (the first leg before t = 0)."""
        return self.segments[max(bisect_right(self._segment_starts, t) - 1, 0)]

    @property
    def start_heading(self) -> float:
        """Heading (rad, from north toward east) of the first leg: the vehicle's natural initial yaw."""
        w0, w1 = self.waypoints[0], self.waypoints[1]
        return math.atan2(w1.y - w0.y, w1.x - w0.x)


def _as_waypoints(rows: Iterable[Sequence[float]]) -> tuple[Waypoint, ...]:
    out = []
    for i, row in enumerate(rows):
        row = tuple(row)
        if len(row) not in (3, 4):
            raise MissionError([f"waypoint {i}: expected (x, y, z) or (x, y, z, speed), got {len(row)} values"])
        out.append(Waypoint(*row))
    return tuple(out)


def check_mission(
    waypoints: Iterable[Sequence[float]],
    settings: MissionSettings = MissionSettings(),
    *,
    vehicle: VehicleParameters = CANONICAL,
    controller: ControllerParameters = NOMINAL,
) -> list[str]:
    """Every problem that keeps the mission from being flown, one line each ([] if feasible):
    the table (fewer than two waypoints, values that are not finite, repeated consecutive
    points), the geometry (turns that do not fit their legs, legs that reverse), the vehicle
    (a speed at or below u_min or above what the propeller holds, a leg or turn steeper than
    theta_max, a turn tighter than the vehicle can turn at its speed, a speed change the
    propeller cannot drive) and the room the speed changes need."""
    try:
        rows = _as_waypoints(waypoints)
    except MissionError as exc:
        return list(exc.problems)
    built = _build(rows, settings, VehicleLimits.of(vehicle, controller))
    return built if isinstance(built, list) else []


def _build(waypoints, settings: MissionSettings, limits: VehicleLimits):
    """(plan, pieces, segments, end time), or the list of problems."""
    plan, problems = plan_path(waypoints, settings)
    if _check_table(waypoints):
        return problems
    speeds = [settings.speed if w.speed is None else float(w.speed) for w in waypoints]
    leg_problems = _check_legs(waypoints, speeds, limits)
    problems += leg_problems
    if plan is None:
        return problems
    for turn in plan.turns:
        problems += _check_turn(turn, limits)
    if leg_problems:  # the speed profile of speeds or slopes that cannot be flown says nothing new
        return problems
    timed = _time(plan, speeds, settings.acceleration, limits)
    if isinstance(timed, list):
        return problems + timed
    if problems:
        return problems
    return (plan, *timed)


def _check_legs(waypoints, speeds, limits: VehicleLimits) -> list[str]:
    problems = []
    v_max = limits.max_speed()
    for k in range(len(waypoints) - 1):
        label = f"leg {k} (waypoints {k} to {k + 1})"
        v = speeds[k]
        given = "its speed" if waypoints[k].speed is not None else "the cruise speed"
        if not v > limits.u_min:
            problems.append(f"{label}: {given} {v:.6g} m/s is not above the guidance's floor u_min = "
                            f"{limits.u_min:.6g} m/s (the vehicle only moves forward)")
        elif v > v_max:
            problems.append(f"{label}: {given} {v:.6g} m/s is above the {v_max:.6g} m/s the propeller holds "
                            f"(steady surge balance with |X| <= tau_max.X = {limits.tau_max[0]:.6g} N)")
        a, b = waypoints[k], waypoints[k + 1]
        dz = b.z - a.z
        gamma = math.atan2(abs(dz), math.hypot(b.x - a.x, b.y - a.y))
        if not gamma < limits.theta_max:
            problems.append(f"{label} {'dives' if dz > 0 else 'climbs'} at {_deg(gamma)}, not less than the pitch "
                            f"limit theta_max = {_deg(limits.theta_max)}")
    return problems


#: Points per turn (over u in [0, 2]) at which the vehicle's limits are checked.
_TURN_SAMPLES = 17


def _check_turn(turn: Turn, limits: VehicleLimits) -> list[str]:
    """The turn's steepest slope against theta_max (where it is steeper than the legs it joins,
    which are checked on their own) and its pitch and yaw rates against the steady-turn
    balances, at its speed, on :data:`_TURN_SAMPLES` points."""
    label = f"turn at waypoint {turn.first}" if turn.first == turn.last else f"turn at waypoints {turn.first} to {turn.last}"
    V = turn.speed
    worst = None  # (excess ratio, axis, rate, force, limit)
    X_max, M_max, N_max = limits.tau_max
    for j in range(_TURN_SAMPLES):
        s = turn.length * j / (_TURN_SAMPLES - 1)
        _, t, kn = turn.local(s)
        horizontal = t[0] * t[0] + t[1] * t[1]
        gamma = math.asin(max(-1.0, min(1.0, -t[2])))
        if horizontal <= 0.0:
            continue
        psi_rate = V * (t[0] * kn[1] - t[1] * kn[0]) / horizontal
        gamma_rate = -V * kn[2] / math.sqrt(horizontal)
        q, r = gamma_rate, psi_rate * math.cos(gamma)
        X, M, N = limits.steady_forces(V, q, r)
        for axis, rate, force, limit in (("X", None, X, X_max), ("M", q, M, M_max), ("N", r, N, N_max)):
            ratio = abs(force) / limit
            if ratio > 1.0 and (worst is None or ratio > worst[0]):
                worst = (ratio, axis, rate, force, limit)
    problems = []
    # exactly: the tangent's vertical part along the turn is t_z = e1_z cos(theta) + e2_z sin(theta)
    e1z, e2z = turn.e1[2], turn.e2[2]
    ends = [abs(e1z), abs(e1z * math.cos(turn.angle) + e2z * math.sin(turn.angle))]
    peak = math.atan2(e2z, e1z)
    inside = any(0.0 <= peak + k * math.pi <= turn.angle for k in (-2, -1, 0, 1, 2))
    steepest = math.asin(min(1.0, math.hypot(e1z, e2z) if inside else max(ends)))
    legs = math.asin(min(1.0, max(ends)))
    if not steepest < limits.theta_max and steepest > legs + 1e-9:
        problems.append(f"{label}: the path is {_deg(steepest)} steep in the turn, not less than the pitch limit "
                        f"theta_max = {_deg(limits.theta_max)}")
    if worst is not None:
        _, axis, rate, force, limit = worst
        radius = 1.0 / turn.peak_curvature
        if axis == "X":
            problems.append(f"{label} (radius down to {radius:.4g} m at {V:.4g} m/s) needs a surge force "
                            f"|X| = {abs(force):.4g} N, above tau_max.X = {limit:.4g} N")
        else:
            name, unit = ("yaw", "N") if axis == "N" else ("pitch", "M")
            r_max = limits.max_rate(V, "r" if axis == "N" else "q")
            problems.append(
                f"{label} (radius down to {radius:.4g} m at {V:.4g} m/s) needs a {name} rate of {abs(rate):.4g} rad/s "
                f"and |{unit}| = {abs(force):.4g} N m in the steady-turn balance, above tau_max.{unit} = {limit:.4g} N m: "
                f"at {V:.4g} m/s the vehicle turns no tighter than a radius of {V / r_max:.4g} m "
                f"({name} rate {r_max:.4g} rad/s); raise turn_radius or transition_length, or lower the speed")
    return problems


def _time(plan: _Plan, speeds, acceleration: float, limits: VehicleLimits):
    """The speed profile over the plan: (pieces, segments, end time), or the list of problems."""
    problems = []
    pieces: list[_Piece] = []
    segments: list[Segment] = []
    first = plan.pieces[0]
    start = first[2] if first[0] == "leg" else first[1].start
    pieces.append(_Piece(0.0, 0.0, 0.0, 0.0, 0.0, origin=start, direction=(1.0, 0.0, 0.0)))  # at rest before t = 0
    t, v = 0.0, 0.0

    def change(v0, v1, origin, direction, s0, label):
        nonlocal t
        T = speed_change_duration(v0, v1, acceleration)
        pieces.append(_Piece(t, s0, v0, v1 - v0, T, origin=origin, direction=direction, segment=len(segments) - 1))
        # the surge force the change needs, on its way (m11 a - f_0 along a straight)
        worst = max((limits.steady_forces(v0 + (v1 - v0) * smootherstep(w / 8.0),
                                          a=(v1 - v0) / T * smootherstep_slope(w / 8.0))[0] for w in range(9)),
                    key=abs)
        if abs(worst) > limits.tau_max[0]:
            problems.append(f"{label}: the speed change from {v0:.4g} to {v1:.4g} m/s at acceleration = "
                            f"{acceleration:.4g} m/s2 needs |X| = {abs(worst):.4g} N, above tau_max.X = "
                            f"{limits.tau_max[0]:.4g} N: lower the acceleration")
        t += T

    for index, piece in enumerate(plan.pieces):
        nxt = plan.pieces[index + 1] if index + 1 < len(plan.pieces) else None
        if piece[0] == "turn":
            turn, s0 = piece[1], piece[2]
            label = f"turn at waypoint {turn.first}" if turn.first == turn.last else f"turn at waypoints {turn.first} to {turn.last}"
            if abs(v - turn.speed) > 1e-12 * turn.speed:
                problems.append(f"{label}: the path has no straight before it to reach its speed "
                                f"{turn.speed:.4g} m/s from {v:.4g} m/s (turns are flown at constant speed)")
                v = turn.speed
            segments.append(Segment("turn", turn.first, turn.last, t, t + turn.length / v, s0, s0 + turn.length))
            pieces.append(_Piece(t, 0.0, v, 0.0, 0.0, turn=turn, segment=len(segments) - 1))
            t += turn.length / v
            continue
        _, k, origin, direction, length, s0 = piece
        label = f"leg {k} (waypoints {k} to {k + 1})"
        cruise = speeds[k]
        if nxt is None:
            out = cruise
        elif nxt[0] == "turn":
            out = nxt[1].speed
        else:
            out = min(cruise, speeds[nxt[1]])
        d_in = speed_change_distance(v, cruise, acceleration)
        d_out = speed_change_distance(cruise, out, acceleration)
        if d_in + d_out > length * (1.0 + _TOL):
            what = " and ".join(filter(None, (
                f"{'the start from rest' if v == 0.0 else f'the change from {v:.4g} m/s'} to {cruise:.4g} m/s needs {d_in:.4g} m" if d_in else "",
                f"the change to {out:.4g} m/s before the next turn needs {d_out:.4g} m" if d_out else "")))
            problems.append(f"{label}: its straight part is {length:.6g} m long, but {what} at acceleration = "
                            f"{acceleration:.4g} m/s2: lengthen the leg, raise the acceleration or change the speeds")
            v = out
            continue
        segments.append(Segment("leg", k, k, t, math.nan, s0, s0 + length))
        s = 0.0
        if d_in > 0.0:
            change(v, cruise, origin, direction, s, label)
            s += d_in
        cruise_length = length - d_in - d_out
        if cruise_length > 0.0:
            pieces.append(_Piece(t, s, cruise, 0.0, 0.0, origin=origin, direction=direction, segment=len(segments) - 1))
            t += cruise_length / cruise
            s += cruise_length
        if d_out > 0.0:
            change(cruise, out, origin, direction, s, label)
        segments[-1] = segments[-1]._replace(end_time=t)
        v = out
    if problems:
        return problems
    # the run-on: from the last waypoint along the last leg, at the speed reached
    segments.append(Segment("after", plan.last, plan.last, t, math.inf, plan.length, math.inf))
    pieces.append(_Piece(t, 0.0, v, 0.0, 0.0, origin=plan.end, direction=plan.end_direction,
                         segment=len(segments) - 1))
    end_time = t
    return tuple(pieces), tuple(segments), end_time

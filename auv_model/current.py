"""The ocean current: the NED velocity of the water and its time derivative (docs/model.md).

The horizontal current flows toward ``direction`` (from north toward east) at ``speed``; the
direction turns at 2 pi / ``rotation_period``; a vertical current ``vertical`` (positive
down) is constant. A slowly varying part adds a first-order Gauss-Markov (Ornstein-Uhlenbeck)
process to the speed and one to the direction::

    S(t) = speed + speed_sigma y_S(t)
    theta(t) = direction + 2 pi t / rotation_period + direction_sigma y_theta(t)
    v_c = (S cos theta, S sin theta, vertical)
    v_c_dot = (S_dot cos theta - S theta_dot sin theta, S_dot sin theta + S theta_dot cos theta, 0)

y_S and y_theta are independent unit-variance processes with correlation time
``time_constant`` T. They are drawn exactly on a fixed grid of knots t_j = j dt (j >= -1,
dt = ``knot_interval``), y_{j+1} = phi y_j + sqrt(1 - phi^2) n_j with phi = exp(-dt / T) and
y_{-1} drawn from the stationary distribution, from a generator seeded with ``seed`` (the
standard library's Mersenne Twister; each knot draws n for the speed, then for the
direction). Between knots they are interpolated by the cubic Hermite spline whose slopes are
the central differences (Catmull-Rom), which is continuously differentiable, so v_c_dot
exists. The process is a function of time alone: the same for any communication step, any
start time and any order of evaluation.

Plain floats and the standard library only: this runs inside the OceanCurrent FMU.
"""

from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass
from typing import Any

from . import tables
from .tables import parameter
from .errors import ParameterError

Vector3 = tuple[float, float, float]

#: The knot interval when ``knot_interval`` is 0, as a fraction of the time constant. The
#: spline keeps 99.6 % of the process's variance between knots on average at this spacing.
KNOT_FRACTION = 1.0 / 30.0

#: The longest knot interval allowed, as a fraction of the time constant (the spline then
#: keeps 98.8 % of the variance on average, 97.7 % at the worst point).
MAX_KNOT_FRACTION = 0.1

#: The seeds the generator takes: an FMI Integer that is not negative.
MAX_SEED = 2**31 - 1

#: How many knots an :class:`OceanCurrent` keeps: an evaluation earlier than these redraws the
#: process from its start.
KNOT_WINDOW = 64


@dataclass(frozen=True)
class CurrentParameters:
    """The ocean current's parameters (SI units; defaults: still water)."""

    speed: float = parameter(0.0, "m/s", "horizontal current speed (mean of the Gauss-Markov part)")
    direction: float = parameter(0.0, "rad", "direction the current flows toward at t = 0, from north toward east")
    vertical: float = parameter(0.0, "m/s", "vertical current velocity (NED: positive down)")
    rotation_period: float = parameter(
        0.0, "s", "time for the direction to turn once (0: fixed; > 0 from north toward east, < 0 the other way)")
    speed_sigma: float = parameter(0.0, "m/s", "standard deviation of the Gauss-Markov part of the speed")
    direction_sigma: float = parameter(0.0, "rad", "standard deviation of the Gauss-Markov part of the direction")
    time_constant: float = parameter(300.0, "s", "correlation time T of the Gauss-Markov parts")
    knot_interval: float = parameter(
        0.0, "s", "spacing of the knots the Gauss-Markov parts are drawn on (0: time_constant / 30; "
        "at most time_constant / 10)")
    seed: int = parameter(0, "", "seed of the Gauss-Markov parts' generator (0 to 2147483647)")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, self.check_value(f.name, getattr(self, f.name)))
        if self.knot_interval > MAX_KNOT_FRACTION * self.time_constant:
            raise ParameterError(
                f"current parameter knot_interval must be at most time_constant / 10 = "
                f"{MAX_KNOT_FRACTION * self.time_constant:.6g} s (or 0: time_constant / 30), got {self.knot_interval}"
            )

    @staticmethod
    def check_value(name: str, value: Any) -> Any:
        """``value`` for the parameter ``name`` checked against the range that parameter has on
        its own (the knot interval's bound depends on the time constant and is checked by the
        whole set); returns it as a float, or an int for ``seed``. Raises
        :class:`ParameterError` naming the parameter and its valid range."""
        if name == "seed":
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEED:
                raise ParameterError(f"current parameter seed must be a whole number from 0 to {MAX_SEED}, got {value!r}")
            return int(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterError(f"current parameter {name} must be a finite number, got {value!r}")
        value = float(value)
        if name in ("speed", "speed_sigma", "direction_sigma", "knot_interval") and value < 0.0:
            raise ParameterError(f"current parameter {name} must be >= 0, got {value}")
        if name == "time_constant" and value <= 0.0:
            raise ParameterError(f"current parameter time_constant must be > 0 s, got {value}")
        return value

    @property
    def knot_spacing(self) -> float:
        """The knot interval in force, s."""
        return self.knot_interval or KNOT_FRACTION * self.time_constant

    @property
    def varying(self) -> bool:
        """True when the current has a Gauss-Markov part."""
        return self.speed_sigma > 0.0 or self.direction_sigma > 0.0

    @property
    def still(self) -> bool:
        """True when the water does not move at all."""
        return self.speed == 0.0 and self.vertical == 0.0 and not self.varying


class GaussMarkovPair:
    """Two independent unit-variance Ornstein-Uhlenbeck processes (y_S, y_theta) drawn on the
    knots t_j = j dt, j >= -1, and their Catmull-Rom interpolation.

    Knots are drawn as evaluations need them; the last :data:`KNOT_WINDOW` are kept. The
    complete state (generator and kept knots) is :meth:`state` / :meth:`restore`.
    """

    def __init__(self, time_constant: float, knot_interval: float, seed: int) -> None:
        self.dt = knot_interval
        self.seed = seed
        self.phi = math.exp(-knot_interval / time_constant)
        self.gain = math.sqrt(-math.expm1(-2.0 * knot_interval / time_constant))  # sqrt(1 - phi^2)
        self._start()

    def _start(self) -> None:
        self._rng = random.Random(self.seed)
        self._first = -1  # the knot index of self._knots[0]
        self._knots = [self._stationary(self._rng)]

    @staticmethod
    def _stationary(rng: random.Random) -> tuple[float, float]:
        """y_{-1}: a draw of the stationary distribution (the speed's first)."""
        return (rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0))

    def _next(self, rng: random.Random, knot: tuple[float, float]) -> tuple[float, float]:
        """The knot after ``knot``: y_{j+1} = phi y_j + sqrt(1 - phi^2) n_j (the speed's first)."""
        phi, gain = self.phi, self.gain
        return (phi * knot[0] + gain * rng.gauss(0.0, 1.0), phi * knot[1] + gain * rng.gauss(0.0, 1.0))

    def _draw(self) -> None:
        self._knots.append(self._next(self._rng, self._knots[-1]))
        if len(self._knots) > KNOT_WINDOW:
            del self._knots[0]
            self._first += 1

    def evaluate(self, t: float) -> tuple[float, float, float, float]:
        """(y_S, y_theta, y_S_dot, y_theta_dot) at time t >= 0."""
        if not t >= 0.0:
            raise ParameterError(
                f"the Gauss-Markov current is drawn from t = 0 s on; it cannot be evaluated at t = {t!r} s "
                "(start the simulation at t >= 0, or set speed_sigma = direction_sigma = 0)")
        x = t / self.dt
        j = int(x)  # the knot interval [t_j, t_j+1] holding t
        u = x - j
        if j - 1 < self._first:  # earlier than the kept knots: the process from its start
            self._start()
        while self._first + len(self._knots) < j + 3:  # knots j - 1 ... j + 2
            self._draw()
        i = j - 1 - self._first
        (s0, d0), (s1, d1), (s2, d2), (s3, d3) = self._knots[i:i + 4]
        # Catmull-Rom: p(u) = p1 + u (m1 + u (c2 + u c3)) with m1 = (p2 - p0) / 2
        uu = u * u
        w0 = 0.5 * (-u + 2.0 * uu - uu * u)
        w1 = 1.0 + 0.5 * (-5.0 * uu + 3.0 * uu * u)
        w2 = 0.5 * (u + 4.0 * uu - 3.0 * uu * u)
        w3 = 0.5 * (uu * u - uu)
        g0 = (-1.0 + 4.0 * u - 3.0 * uu) / (2.0 * self.dt)  # dw/dt
        g1 = (-10.0 * u + 9.0 * uu) / (2.0 * self.dt)
        g2 = (1.0 + 8.0 * u - 9.0 * uu) / (2.0 * self.dt)
        g3 = (3.0 * uu - 2.0 * u) / (2.0 * self.dt)
        return (w0 * s0 + w1 * s1 + w2 * s2 + w3 * s3, w0 * d0 + w1 * d1 + w2 * d2 + w3 * d3,
                g0 * s0 + g1 * s1 + g2 * s2 + g3 * s3, g0 * d0 + g1 * d1 + g2 * d2 + g3 * d3)

    def knots(self, count: int) -> list[tuple[float, float]]:
        """(y_S, y_theta) at the knots j = -1 ... count - 2 (for tests and studies of the process)."""
        rng = random.Random(self.seed)
        out = [self._stationary(rng)]
        while len(out) < count:
            out.append(self._next(rng, out[-1]))
        return out

    def state(self) -> dict[str, Any]:
        version, internal, gauss_next = self._rng.getstate()
        return {"random": [version, list(internal), gauss_next], "first": self._first,
                "knots": [list(k) for k in self._knots]}

    def restore(self, state: dict[str, Any]) -> None:
        version, internal, gauss_next = state["random"]
        self._rng.setstate((version, tuple(internal), gauss_next))
        self._first = int(state["first"])
        self._knots = [(float(s), float(d)) for s, d in state["knots"]]


class OceanCurrent:
    """The current of :class:`CurrentParameters` as a function of time:
    :meth:`evaluate` gives (v_c, v_c_dot) in NED at time t (s)."""

    def __init__(self, params: CurrentParameters = CurrentParameters()) -> None:
        self.params = params
        p = params
        self._turn_rate = 2.0 * math.pi / p.rotation_period if p.rotation_period else 0.0
        self._process = GaussMarkovPair(p.time_constant, p.knot_spacing, p.seed) if p.varying else None

    def evaluate(self, t: float) -> tuple[Vector3, Vector3]:
        """(v_c, v_c_dot) at time t: the water's NED velocity (m/s) and its rate (m/s^2)."""
        p = self.params
        speed, speed_dot = p.speed, 0.0
        theta, theta_dot = p.direction + self._turn_rate * t, self._turn_rate
        if self._process is not None:
            y_s, y_d, y_s_dot, y_d_dot = self._process.evaluate(t)
            speed += p.speed_sigma * y_s
            speed_dot = p.speed_sigma * y_s_dot
            theta += p.direction_sigma * y_d
            theta_dot += p.direction_sigma * y_d_dot
        c, s = math.cos(theta), math.sin(theta)
        return ((speed * c, speed * s, p.vertical),
                (speed_dot * c - speed * theta_dot * s, speed_dot * s + speed * theta_dot * c, 0.0))

    def state(self) -> dict[str, Any] | None:
        """The complete state (the Gauss-Markov generator and knots), None without that part."""
        return None if self._process is None else self._process.state()

    def restore(self, state: dict[str, Any] | None) -> None:
        if self._process is not None and state is not None:
            self._process.restore(state)


def current_table() -> tuple[tuple[str, Any, str, str], ...]:
    """(FMU name, default, unit, description) of the ocean current's parameters."""
    return tables.table(CurrentParameters)

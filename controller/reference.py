"""Reference trajectories p_d(t) with analytic first and second derivatives.

A trajectory is any object with ``evaluate(t) -> (p, p_dot, p_ddot)`` (three 3-tuples of
floats, NED, m, m/s, m/s^2). :class:`Spiral` is the nominal helix (docs/control.md);
:class:`StraightLine` shows how another shape plugs in.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Protocol

from auv_model import tables
from auv_model.errors import InfeasibleReferenceError, ParameterError

Vector3 = tuple[float, float, float]


class Trajectory(Protocol):
    def evaluate(self, t: float) -> tuple[Vector3, Vector3, Vector3]:
        """(p_d, p_d_dot, p_d_ddot) at time t."""
        ...


def _finite_value(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"{owner} parameter {name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Spiral:
    """p_d(t) = [R sin(w t), R cos(w t), z0 + c t] (a helix; c > 0 descends in NED)."""

    radius: float = field(default=20.0, metadata={"unit": "m", "description": "helix radius R"})
    omega: float = field(default=0.05, metadata={"unit": "rad/s", "description": "angular rate w along the helix"})
    climb_rate: float = field(
        default=0.1, metadata={"unit": "m/s", "description": "vertical rate c (NED: positive descends)"}
    )
    z0: float = field(default=0.0, metadata={"unit": "m", "description": "depth z at t = 0"})

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, self.check_value(f.name, getattr(self, f.name)))

    @staticmethod
    def check_value(name: str, value: Any) -> float:
        """``value`` for the parameter ``name`` checked against its valid range; returns it as a
        float. Raises :class:`ParameterError` naming the parameter and its valid range."""
        value = _finite_value("reference", name, value)
        if name == "radius" and value < 0.0:
            raise ParameterError(f"reference parameter radius must be >= 0 m, got {value}")
        return value

    def evaluate(self, t: float) -> tuple[Vector3, Vector3, Vector3]:
        R, w = self.radius, self.omega
        s, c = math.sin(w * t), math.cos(w * t)
        return (
            (R * s, R * c, self.z0 + self.climb_rate * t),
            (R * w * c, -R * w * s, self.climb_rate),
            (-R * w * w * s, -R * w * w * c, 0.0),
        )

    @property
    def speed(self) -> float:
        """The constant speed |p_d_dot| = sqrt((R w)^2 + c^2)."""
        return math.hypot(self.radius * self.omega, self.climb_rate)

    @property
    def flight_path_angle(self) -> float:
        """The constant angle of the path below the horizontal plane, rad."""
        return math.atan2(self.climb_rate, abs(self.radius * self.omega))


@dataclass(frozen=True)
class StraightLine:
    """p_d(t) = start + velocity t."""

    start: Vector3 = (0.0, 0.0, 0.0)
    velocity: Vector3 = (1.0, 0.0, 0.0)

    def evaluate(self, t: float) -> tuple[Vector3, Vector3, Vector3]:
        p = tuple(s + v * t for s, v in zip(self.start, self.velocity))
        return p, tuple(self.velocity), (0.0, 0.0, 0.0)


def check_feasible(trajectory: Trajectory, t0: float, t1: float, *, u_min: float, theta_max: float, samples: int = 2001) -> None:
    """Raise :class:`InfeasibleReferenceError` if the reference cannot be tracked by this vehicle.

    The vehicle only moves forward (u_d > 0, a single propeller) and its pitch is clipped to
    +-theta_max, so the reference speed must exceed ``u_min`` and its flight-path angle stay
    inside +-theta_max, everywhere on [t0, t1] (checked on ``samples`` points).
    """
    for i in range(samples):
        t = t0 + (t1 - t0) * i / max(samples - 1, 1)
        _, (vx, vy, vz), _ = trajectory.evaluate(t)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if not math.isfinite(speed):
            raise InfeasibleReferenceError(f"reference velocity is not finite at t = {t:.6g} s")
        if speed <= u_min:
            raise InfeasibleReferenceError(
                f"reference speed {speed:.6g} m/s at t = {t:.6g} s is not above u_min = {u_min:.6g} m/s: "
                "the underactuated vehicle cannot hover or move backwards (u_d infeasible)"
            )
        gamma = math.atan2(abs(vz), math.hypot(vx, vy))
        if gamma >= theta_max:
            raise InfeasibleReferenceError(
                f"reference flight-path angle {math.degrees(gamma):.4g} deg at t = {t:.6g} s is not inside the pitch "
                f"limit theta_max = {math.degrees(theta_max):.4g} deg (near-vertical references leave psi_d undefined)"
            )


def reference_table() -> tuple[tuple[str, Any, str, str], ...]:
    """(FMU name, default, unit, description) of the spiral reference's parameters."""
    return tables.table(Spiral)

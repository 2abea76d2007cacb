"""The time grid of every fixed-step run, t_k = t0 + k h, and the one check of its step and stop time.

Standard library only and no physics, in the lowest package: the pure simulations
(:mod:`controller.closed_loop`), the co-simulation master, the command line and the
third-party runners all take their grid from here (the one module of :mod:`auv_model` the
engine imports). Each check raises the caller's exception
class (``error``), so that a bad value surfaces as the caller's own kind of error.
"""

from __future__ import annotations

import math

__all__ = ["seconds", "step_count"]


def seconds(value: object, what: str, error: type[Exception] = ValueError) -> float:
    """``value`` as a float if it is a finite number of seconds > 0; else ``error`` saying that
    ``what`` ("step", "the stop time", ...) must be one."""
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
        raise error(f"{what} must be a finite number > 0 s, got {value!r}")
    return float(value)


def step_count(start_time: float, stop_time: float, step: float, error: type[Exception] = ValueError) -> int:
    """The number of steps n with start_time + n * step = stop_time (to 1e-9 relative).

    Raises ``error`` naming the values and, for a stop time off the grid, the two nearest stop
    times on it (only the one above when the step is longer than the run, and a step that fits).
    """
    seconds(step, "step", error)
    if not (isinstance(stop_time, (int, float)) and math.isfinite(stop_time)):
        raise error(f"stop time must be a finite number of seconds, got {stop_time!r}")
    span = stop_time - start_time
    if span <= 0:
        raise error(f"stop time {stop_time!r} s must be after the start time {start_time!r} s")
    n = round(span / step)
    if n < 1 or abs(n * step - span) > 1e-9 * max(1.0, abs(span)):
        below, above = math.floor(span / step), math.ceil(span / step)
        if below >= 1:
            choice = f"choose a stop time of {start_time + below * step:.9g} or {start_time + above * step:.9g} s"
        else:  # the step is longer than the run: one step, or a step that fits
            choice = f"choose a stop time of {start_time + above * step:.9g} s or a step of at most {span:.9g} s"
        raise error(
            f"stop time {stop_time!r} s is not a whole number of steps of {step!r} s from {start_time!r} s "
            f"({span / step:.6g} steps); {choice}"
        )
    return n

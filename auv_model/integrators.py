"""Fixed-step integration, shared by the plant FMU, the controller FMU's filters and the
reference simulations.

The steppers work on plain lists of floats (the state vectors here have 5 to 17 entries, too
few for numpy to pay off per call, and the FMUs run them without numpy); :func:`rk4_integrate`
accepts and returns numpy arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from .errors import NonFiniteError, ParameterError

if TYPE_CHECKING:
    import numpy as np

Derivative = Callable[[float, Sequence[float]], Sequence[float]]


def rk4_step(f: Derivative, t: float, x: Sequence[float], h: float) -> list[float]:
    """One classical Runge-Kutta step of size h from (t, x); returns the new state."""
    hh = 0.5 * h
    k1 = f(t, x)
    k2 = f(t + hh, [xi + hh * ki for xi, ki in zip(x, k1)])
    k3 = f(t + hh, [xi + hh * ki for xi, ki in zip(x, k2)])
    k4 = f(t + h, [xi + h * ki for xi, ki in zip(x, k3)])
    h6 = h / 6.0
    return [xi + h6 * (a + 2.0 * (b + c) + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


def substep_count(h: float, max_substep: float) -> int:
    """The number n of equal RK4 substeps so that h / n <= max_substep (to 1e-9 relative)."""
    if not (h > 0.0 and math.isfinite(h)):
        raise ParameterError(f"step size must be a finite number > 0, got {h}")
    if not (max_substep > 0.0 and math.isfinite(max_substep)):
        raise ParameterError(f"internal substep must be a finite number > 0, got {max_substep}")
    return max(1, math.ceil(h / max_substep * (1.0 - 1e-9)))


def rk4_steps(f: Derivative, t: float, x: Sequence[float], h: float, max_substep: float,
              local_time: bool = False) -> list[float]:
    """Integrate x from t to t + h with equal RK4 substeps no longer than ``max_substep``.

    ``f`` is called with the time of each stage; with ``local_time`` that time is counted
    from t (0 at the start of the step: the stages of substep i at i h/n, i h/n + h/(2n), ...).
    Raises :class:`NonFiniteError` if the result is not finite (the caller's state is untouched).
    """
    n = substep_count(h, max_substep)
    dt = h / n
    t0 = 0.0 if local_time else t
    for i in range(n):
        x = rk4_step(f, t0 + i * dt, x, dt)
    if not math.isfinite(sum(x)):
        raise NonFiniteError(f"integration from t = {t:.9g} s over {h:.9g} s gave a non-finite state")
    return x


def rk4_integrate(f: Derivative, t: float, x, h: float, max_substep: float) -> np.ndarray:
    """:func:`rk4_steps` for array states: ``x`` is any sequence, the result a numpy array."""
    import numpy as np  # deferred: the list-based hot path (the FMUs' runtime) runs without numpy

    return np.array(rk4_steps(f, t, [float(xi) for xi in x], h, max_substep))

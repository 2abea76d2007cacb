"""The current observer (docs/control.md): the ocean current from what the vehicle measures.

The position moves with the water-relative velocity and the current, p_dot = R nu_r1 + v_c,
so the current's displacement s = p - d, with the dead-reckoned water track d_dot = R nu_r1,
has s_dot = v_c exactly, whatever the vehicle does. A third-order observer per NED axis
estimates s, the current v_c and its rate a_c from s; its error obeys a linear equation of
its own, independent of the closed loop.

* Continuous time (the continuous-time loop, 9 states p_hat, v_hat, a_hat): with the
  position itself as the measured output,

      p_hat_dot = R nu_r1 + v_hat + l1 (p - p_hat),  v_hat_dot = a_hat + l2 (p - p_hat),
      a_hat_dot = l3 (p - p_hat),  (l1, l2, l3) = (3 w, 3 w^2, w^3)

  which places the error's three poles at -w = -omega_c.
* Discrete time (:class:`CurrentObserver`, the digital controller): the water track is
  integrated by the trapezoid rule between samples, d_k = d_{k-1} + dt/2 (R nu_r1|_{k-1} +
  R nu_r1|_k), and s_k = p_k - d_k is filtered by the critically damped alpha-beta-gamma
  predictor-corrector

      s^- = s + dt v + dt^2/2 a,  v^- = v + dt a,  a^- = a,  r = s_k - s^-
      s = s^- + alpha r,  v = v^- + beta r / dt,  a = a^- + gamma r / dt^2

  with alpha = 1 - L^3, beta = 1.5 (1 - L)^2 (1 + L), gamma = (1 - L)^3, L = exp(-w dt): the
  error's characteristic polynomial is (z - L)^3, the image of the continuous poles.

Plain floats only: this runs inside the controller FMU at every step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from auv_model.kinematics import body_to_ned

Vector3 = tuple[float, float, float]
ZERO3: Vector3 = (0.0, 0.0, 0.0)


def observer_gains(omega_c: float, dt: float) -> tuple[float, float, float]:
    """(alpha, beta, gamma) of the alpha-beta-gamma filter with its triple pole at exp(-omega_c dt)."""
    lam = math.exp(-omega_c * dt)
    one = -math.expm1(-omega_c * dt)  # 1 - lam without cancellation
    return (1.0 - lam * lam * lam, 1.5 * one * one * (1.0 + lam), one * one * one)


def water_track(eta, nu_r) -> Vector3:
    """R(Theta) nu_r1: the NED velocity through the water."""
    return body_to_ned(eta[3], eta[4], eta[5], nu_r[0], nu_r[1], nu_r[2])


class ObserverState(NamedTuple):
    """The discrete observer's estimate after the measurement at time ``t``."""

    t: float
    s: Vector3  # the current's displacement p - d, m
    v: Vector3  # v_c, m/s
    a: Vector3  # a_c, m/s^2
    d: Vector3  # the dead-reckoned water track d at t, m
    w: Vector3  # R nu_r1 at t, m/s

    def current(self, t: float) -> tuple[Vector3, Vector3]:
        """(v_hat, a_hat) carried to time t >= self.t with the estimated rate."""
        dt = t - self.t
        if dt == 0.0:
            return self.v, self.a
        v, a = self.v, self.a
        return (v[0] + a[0] * dt, v[1] + a[1] * dt, v[2] + a[2] * dt), a


class CurrentObserver:
    """The discrete third-order current observer (module doc); its state is an
    :class:`ObserverState`, None before the first measurement.

    :meth:`corrected` is pure: the estimate after one more measurement. :meth:`commit` keeps
    it. A measurement not later than the last one committed (to round-off in the time)
    changes nothing.
    """

    def __init__(self, omega_c: float) -> None:
        self.omega_c = omega_c
        self.state: ObserverState | None = None
        self._gains: dict[float, tuple[float, float, float]] = {}

    def corrected(self, t: float, p, w) -> ObserverState:
        """The estimate after the measurement of position ``p`` and water track ``w`` = R nu_r1
        at time ``t``: the first measurement starts the observer at s = p (d = 0) with a
        zero current; one at or before the last committed one is the last estimate."""
        x = self.state
        if x is None:
            return ObserverState(t, (p[0], p[1], p[2]), ZERO3, ZERO3, ZERO3, (w[0], w[1], w[2]))
        dt = t - x.t
        if not dt > 1e-9 * (1.0 + abs(t)):  # taken already (the time of a delayed input, to round-off)
            return x
        try:
            alpha, beta, gamma = self._gains[dt]
        except KeyError:
            alpha, beta, gamma = observer_gains(self.omega_c, dt)
            if len(self._gains) < 64:  # a few step sizes per run; bounded all the same
                self._gains[dt] = (alpha, beta, gamma)
        half, b, g, q = 0.5 * dt, beta / dt, gamma / (dt * dt), 0.5 * dt * dt
        (s0, s1, s2), (v0, v1, v2), (a0, a1, a2), (d0, d1, d2), (w0, w1, w2) = x.s, x.v, x.a, x.d, x.w
        # per axis: d += dt/2 (w_prev + w), the prior s^- = s + dt v + dt^2/2 a, the residual r = p - d - s^-
        d0 += half * (w0 + w[0])
        d1 += half * (w1 + w[1])
        d2 += half * (w2 + w[2])
        s0 += dt * v0 + q * a0
        s1 += dt * v1 + q * a1
        s2 += dt * v2 + q * a2
        r0, r1, r2 = p[0] - d0 - s0, p[1] - d1 - s1, p[2] - d2 - s2
        return ObserverState(
            t, (s0 + alpha * r0, s1 + alpha * r1, s2 + alpha * r2),
            (v0 + dt * a0 + b * r0, v1 + dt * a1 + b * r1, v2 + dt * a2 + b * r2),
            (a0 + g * r0, a1 + g * r1, a2 + g * r2), (d0, d1, d2), (w[0], w[1], w[2]))

    def commit(self, state: ObserverState) -> None:
        self.state = state

    def restore(self, state) -> None:
        """The state from :meth:`ObserverState` fields as lists (an FMU state), or None."""
        self.state = None if state is None else ObserverState(float(state[0]), *(tuple(x) for x in state[1:]))


def observer_derivative(omega_c: float, p, w, p_hat, v_hat, a_hat) -> list[float]:
    """The continuous observer's state derivative [p_hat_dot, v_hat_dot, a_hat_dot] (9 floats)
    for the measured position ``p`` and water track ``w`` = R nu_r1 (module doc)."""
    l1, l2, l3 = 3.0 * omega_c, 3.0 * omega_c * omega_c, omega_c * omega_c * omega_c
    r = [p[i] - p_hat[i] for i in range(3)]
    return ([w[i] + v_hat[i] + l1 * r[i] for i in range(3)] + [a_hat[i] + l2 * r[i] for i in range(3)]
            + [l3 * r[i] for i in range(3)])

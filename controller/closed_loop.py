"""The closed loop plant + controller + reference (+ ocean current) without FMI, in two time models.

* :func:`simulate_continuous`: the continuous-time loop (17 states: eta, nu and the five
  filter states; 9 more for the current observer with ``current_estimation``, 3 more for
  the integrals with ``integral_action``) in scipy ``solve_ivp``: the yardstick of the
  co-simulation.
* :func:`simulate_sampled`: the same objects stepped as a sampled-data system, exactly as
  the co-simulation master's Gauss-Seidel mode steps the FMUs (controller outputs at t_k
  from the inputs at t_k, then plant and filter states integrated over [t_k, t_k + h] with
  the inputs held, the current held first-order as the plant FMU holds it). It is the
  no-FMI limit of the co-simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from auv_model import AUVModel, OceanCurrent, relative_velocity
from auv_model.errors import NonFiniteError, ParameterError
from auv_model.timegrid import step_count

from .backstepping import ZERO3, BacksteppingController
from .observer import observer_derivative, water_track
from .reference import Trajectory
from .sampling import DigitalController

#: Columns of the controller record, after tau: the controller FMU's diagnostic outputs.
DIAGNOSTICS = ("u_d", "theta_d", "psi_d", "q_d", "r_d", "e.x", "e.y", "e.z", "v_c_hat.x", "v_c_hat.y", "v_c_hat.z")


@dataclass(frozen=True)
class LoopRecord:
    """Time series of a closed-loop run, one row per output time.

    ``eta``, ``nu``: plant states (n x 6); ``p_d``, ``p_d_dot``, ``p_d_ddot``: reference (n x 3);
    ``tau``: (X, M, N) (n x 3); ``diagnostics``: n x 11 in :data:`DIAGNOSTICS` order;
    ``filters``: n x 5. ``completed`` is False when the run stopped early on an error
    (``error`` holds the message); the rows up to the failure are kept. ``nu_r``: the
    water-relative velocity the controller was given (n x 3), ``v_c``: the current (n x 3),
    ``v_c_dot``: its rate (n x 3), ``integrals``: the controller's chi (n x 3, zeros without integral action).
    """

    time: np.ndarray
    eta: np.ndarray
    nu: np.ndarray
    p_d: np.ndarray
    p_d_dot: np.ndarray
    p_d_ddot: np.ndarray
    tau: np.ndarray
    diagnostics: np.ndarray
    filters: np.ndarray
    completed: bool = True
    error: str | None = None
    nu_r: np.ndarray | None = None
    v_c: np.ndarray | None = None
    integrals: np.ndarray | None = None
    v_c_dot: np.ndarray | None = None

    @property
    def position_error(self) -> np.ndarray:
        return np.linalg.norm(self.eta[:, :3] - self.p_d, axis=1)


class ClosedLoop:
    """Plant model, controller and reference trajectory wired together, in an ocean current
    (any object with ``evaluate(t) -> (v_c, v_c_dot)``, :class:`auv_model.OceanCurrent`; None:
    still water)."""

    def __init__(self, plant: AUVModel, controller: BacksteppingController, trajectory: Trajectory,
                 current: OceanCurrent | None = None) -> None:
        if plant.five_dof != controller.params.five_dof:
            raise ParameterError(
                f"plant five_dof={plant.five_dof} but controller five_dof={controller.params.five_dof}: "
                "plant and controller must agree on the 5-DOF reduction (phi = p = 0)"
            )
        self.plant = plant
        self.controller = controller
        self.trajectory = trajectory
        self.current = None if current is None or getattr(getattr(current, "params", None), "still", False) else current
        c = controller.params
        #: slices of the continuous state: [eta, nu] 0:12, filters 12:17, then the observer and the integrals
        self.observer = slice(17, 26) if c.current_estimation else None
        self.integrals = slice(self.observer.stop if self.observer else 17, None) if c.integral_action else None
        self.size = 17 + (9 if self.observer else 0) + (3 if self.integrals else 0)

    def water(self, t: float):
        """(v_c, v_c_dot) at t; (None, None) in still water."""
        return (None, None) if self.current is None else self.current.evaluate(t)

    def initial_state(self, eta0, nu0, t0: float = 0.0) -> np.ndarray:
        eta0 = [float(x) for x in eta0]
        nu0 = [float(x) for x in nu0]
        if len(eta0) != 6 or len(nu0) != 6:
            raise ParameterError(f"eta0 and nu0 need 6 values each, got {len(eta0)} and {len(nu0)}")
        if not all(math.isfinite(x) for x in eta0 + nu0):
            raise NonFiniteError(f"initial state is not finite: eta0={eta0}, nu0={nu0}")
        if self.plant.five_dof and (eta0[3] != 0.0 or nu0[3] != 0.0):
            raise ParameterError(
                f"5-DOF model needs phi(0) = p(0) = 0, got eta0.phi={eta0[3]}, nu0.p={nu0[3]}"
            )
        p_d, p_d_dot, _ = self.trajectory.evaluate(t0)
        nu_r = relative_velocity(eta0, nu0, self.water(t0)[0])
        z0 = self.controller.initial_filter_state(eta0, nu0, p_d, p_d_dot, nu_r, ZERO3 if self.observer else None)
        extra = (eta0[:3] + [0.0] * 6 if self.observer else []) + ([0.0] * 3 if self.integrals else [])
        return np.array(eta0 + nu0 + list(z0) + extra)

    def control(self, t: float, x):
        """(reference, controller output, current, nu_r) at t for the continuous state x."""
        ref = self.trajectory.evaluate(t)
        water = self.water(t)
        nu_r = relative_velocity(x[:6], x[6:12], water[0])
        current = None if self.observer is None else (tuple(x[20:23]), tuple(x[23:26]))
        integral = None if self.integrals is None else tuple(x[self.integrals])
        out = self.controller.evaluate(x[:6], x[6:12], *ref, x[12:17], nu_r=nu_r, current=current, integral=integral)
        return ref, out, water, nu_r

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        _, out, (v_c, a_c), nu_r = self.control(t, x)
        if v_c is None:
            dx = self.plant.derivative(x[:12], out.tau)
        else:
            dx = self.plant.derivative_in_current([float(a) for a in x[:12]], out.tau, v_c, a_c)
        parts = [dx, out.filter_derivative]
        if self.observer is not None:
            eta = x[:6] if not self.plant.five_dof else (x[0], x[1], x[2], 0.0, x[4], x[5])
            parts.append(observer_derivative(self.controller.params.omega_c, x[:3], water_track(eta, nu_r),
                                             x[17:20], x[20:23], x[23:26]))
        if self.integrals is not None:
            parts.append(self.controller.integral_rate(out.velocity_error, out.demand))
        return np.concatenate(parts)


class _Rows:
    def __init__(self, n: int) -> None:
        self.time = np.empty(n)
        self.state = np.empty((n, 17))
        self.ref = np.empty((n, 9))
        self.tau = np.empty((n, 3))
        self.diag = np.empty((n, len(DIAGNOSTICS)))
        self.nu_r = np.empty((n, 3))
        self.v_c = np.empty((n, 3))
        self.v_c_dot = np.empty((n, 3))
        self.chi = np.empty((n, 3))
        self.n = 0

    def add(self, t, x, ref, out, nu_r, water, chi) -> None:
        i = self.n
        self.time[i] = t
        self.state[i] = x[:17]
        self.ref[i] = (*ref[0], *ref[1], *ref[2])
        self.tau[i] = out.tau
        self.diag[i] = (out.u_d, out.theta_d, out.psi_d, out.q_d, out.r_d, *out.e, *out.v_c_hat)
        self.nu_r[i] = nu_r
        v_c, v_c_dot = water
        self.v_c[i] = ZERO3 if v_c is None else v_c
        self.v_c_dot[i] = ZERO3 if v_c_dot is None else v_c_dot
        self.chi[i] = ZERO3 if chi is None else chi
        self.n += 1

    def record(self, completed: bool = True, error: str | None = None) -> LoopRecord:
        n = self.n
        s = self.state[:n]
        return LoopRecord(
            self.time[:n].copy(), s[:, :6].copy(), s[:, 6:12].copy(), self.ref[:n, :3].copy(),
            self.ref[:n, 3:6].copy(), self.ref[:n, 6:9].copy(), self.tau[:n].copy(), self.diag[:n].copy(),
            s[:, 12:17].copy(), completed, error, self.nu_r[:n].copy(), self.v_c[:n].copy(), self.chi[:n].copy(),
            self.v_c_dot[:n].copy(),
        )


def simulate_continuous(
    loop: ClosedLoop, eta0, nu0, *, stop_time: float, output_step: float, t0: float = 0.0,
    rtol: float = 1e-8, atol: float = 1e-9, max_step: float = 0.05,
) -> LoopRecord:
    """The continuous-time closed loop in ``solve_ivp`` (RK45), sampled every ``output_step``."""
    n = step_count(t0, stop_time, output_step, ParameterError)
    t_eval = t0 + output_step * np.arange(n + 1)
    x0 = loop.initial_state(eta0, nu0, t0)
    try:
        sol = solve_ivp(loop.rhs, (t0, t_eval[-1]), x0, method="RK45", t_eval=t_eval, rtol=rtol, atol=atol,
                        max_step=max_step)
        error = None if sol.status == 0 else f"solve_ivp failed: {sol.message}"
        ts, xs = sol.t, sol.y.T
    except (ValueError, ArithmeticError) as exc:  # SingularityError, NonFiniteError are ValueErrors
        error, ts, xs = str(exc), t_eval[:1], x0[None, :]
    rows = _Rows(len(ts))
    for t, x in zip(ts, xs):
        ref, out, water, nu_r = loop.control(t, x)
        rows.add(t, x, ref, out, nu_r, water, None if loop.integrals is None else x[loop.integrals])
    return rows.record(error is None, error)


def simulate_sampled(
    loop: ClosedLoop, eta0, nu0, *, stop_time: float, step: float, t0: float = 0.0,
    plant_substep: float | None = None, algorithm: str = "gauss-seidel",
) -> LoopRecord:
    """The sampled-data loop: at each t_k = t0 + k h the controller output is computed from the
    plant state and reference at t_k, then the plant is integrated to t_{k+1} by RK4 and the
    filters advanced, with the output held (the controller as :class:`DigitalController`
    runs it, with or without sampling compensation). ``plant_substep`` defaults to h (one
    RK4 step). In a current, the plant holds v_c(t_k) + v_c_dot(t_k) (t - t_k) over each step
    and gives the controller nu_r in that current at the step's end, as the plant FMU does.

    ``algorithm="jacobi"`` is the exchange of a Jacobi master (and of libcosim and ecos): the
    output for the step from t_k (k >= 1) is computed from the inputs at t_{k-1}, and the
    filters step with the inputs at t_k. A diverging loop stops with the controller's
    :class:`~controller.sampling.DivergedError` message; the rows so far are kept.
    """
    if algorithm not in ("gauss-seidel", "jacobi"):
        raise ParameterError(f"algorithm must be 'gauss-seidel' or 'jacobi', got {algorithm!r}")
    jacobi = algorithm == "jacobi"
    n = step_count(t0, stop_time, step, ParameterError)
    x = loop.initial_state(eta0, nu0, t0).tolist()
    plant, trajectory = loop.plant, loop.trajectory
    ctrl = DigitalController(loop.controller)
    plant_substep = step if plant_substep is None else plant_substep
    rows = _Rows(n + 1)
    xp = x[:12]
    held = loop.water(t0)[0]  # the current the plant integrated with, at the state's time
    seen = None  # the controller's inputs when it computed its output (Jacobi: one step old)
    for k in range(n + 1):
        t = t0 + k * step
        try:
            ref = trajectory.evaluate(t)
            nu_r = relative_velocity(xp, xp[6:], held)
            inputs = (xp[:6], xp[6:], *ref, nu_r)
            if not jacobi or seen is None:
                seen = inputs
            given = ctrl.output(t, *seen, stale=seen is not inputs)
        except ValueError as exc:
            return rows.record(False, f"t = {t:.9g} s: {exc}")
        z, out = given[:2]
        v_c, a_c = loop.water(t)
        rows.add(t, xp + list(z), ref, out, nu_r, (v_c, a_c), ctrl.chi)
        if k == n:
            break
        tau = out.tau
        try:
            xp = plant.advance(xp, tau, step, plant_substep, t, v_c, a_c)
            ctrl.step(step, given, None if seen is inputs else inputs)
        except ValueError as exc:
            return rows.record(False, f"t = {t:.9g} s: {exc}")
        if v_c is not None:
            held = v_c if not any(a_c) else [c + a * step for c, a in zip(v_c, a_c)]
        seen = inputs
    return rows.record()

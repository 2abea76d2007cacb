"""The control law as a digital controller: the output held over a step tracks like the continuous law.

A controller that samples every h and holds its output lags the continuous design by about
half a step, which on the spiral is a steady error of 0.67 h m. :class:`SampledLaw` chooses
the held output with what the controller knows (its own vehicle model, its step, the outputs
it gave, the reference's derivatives), so that the sampled loop follows the continuous one
to second order in h with a small constant. Per step [t_k, t_k + h]:

1. **Predict the middle of the step.** From the measured state x_k, the controller's model
   is integrated over h/2 (two-stage Runge-Kutta) with its last output held; with inputs
   that are ``delay`` steps old, the outputs it gave over those steps are replayed first.
   The reference is carried to the same time by its Taylor series (p_d, p_d_dot, p_d_ddot).
2. **Filters driven by a ramp.** The tracking differentiators see the raw commands
   (u_d, theta_d, psi_d) of the guidance as a ramp through their values at t_k and at the
   predicted middle of the step, and are advanced exactly for that ramp (a first-order-hold
   discretization). A staircase input would bias the filtered rates by w_f^2 c h^2 / 12 for a
   command moving at rate c, which the law turns into a heading error.
3. **The law at the middle of the step**, on the predicted state and filter state: the
   one-point Gauss quadrature of the continuous law's output over the step.
4. **Implicit correction.** The prediction used the last output; the output that is
   consistent with its own prediction solves tau = law(x_mid(tau)). Linearized, the
   actuated rates (u, q, r) respond to tau with the gains (k_u, k_q, k_r), so one Newton step
   gives tau_k = (tau_mid + c tau_prev) / (1 + c) with c = k h / 2 per channel. On the
   integrator v' = tau this is the implicit midpoint rule, stable at any k h, where the plain
   prediction is stable only for k h < 1.

On a steady motion (a helix) the continuous closed loop is a fixed point of the sampled one
(constant tau, commands moving as ramps), which is why the remaining error is small.
See docs/sampling.md for the equations and measurements.

Plain floats only, no numpy: this runs inside the controller FMU at every step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from auv_model.errors import NonFiniteError
from auv_model.integrators import rk4_step

from .backstepping import _INPUT_NAMES as INPUT_NAMES
from .backstepping import BacksteppingController
from .guidance import wrap
from .observer import CurrentObserver, ObserverState, water_track

Vector3 = tuple[float, float, float]


#: The longest step, as omega_f h, over which the command rates are fed forward (SampledLaw.feeds_forward).
FEEDFORWARD_MAX_OMEGA_H = 2.0


class Ramp(NamedTuple):
    """Raw commands along a step as a ramp: value at the step's start and rate of change."""

    start: Vector3  # (theta_d, psi_d, u_d) at t_k
    rate: Vector3  # d/dt of (theta_d, psi_d, u_d)


class SampledLaw:
    """Sampling compensation around a :class:`~controller.backstepping.BacksteppingController`.

    With ``current_estimation`` the controller's model of the vehicle moves through the water
    in the estimated current (v_c_hat + a_c_hat s over the step, :meth:`_dynamics`); with
    ``integral_action`` the disturbance estimate k_i chi is added to its surge, pitch and yaw
    accelerations.
    """

    def __init__(self, law: BacksteppingController) -> None:
        self.law = law
        c = law.params
        self._gains = (c.k_u, c.k_q, c.k_r)
        self._k_i = c.k_i
        self._integrating = any(c.k_i)
        self._estimating = c.current_estimation
        self._derivative = law.model.derivative_list
        self._transition = law.filter_transition
        # how far the filters run off a ramp per unit of (rate input - ramp slope)
        self._feedforward = c.feedforward
        # the law without the feed-forward, for steps too long for it (feeds_forward)
        self._plain = law if not c.feedforward else BacksteppingController(
            c.replace(command_feedforward=False), law.model.params, diagonal_form=law.diagonal_form)
        self._offset_gain = 2.0 * c.zeta_f / c.omega_f
        self._inv_omega_u = 1.0 / c.omega_u
        self.predicted: list[float] | None = None  # the state predicted for the middle of the last step

    def feeds_forward(self, h: float) -> bool:
        """The command rates are fed forward over a step of ``h``: with the feed-forward on
        (:attr:`ControllerParameters.feedforward`) and omega_f h <= :data:`FEEDFORWARD_MAX_OMEGA_H`.
        Longer steps than that (0.5 s at the default omega_f = 4 rad/s) leave the rates predicted
        for the middle of the step too far off: the filters alone track better there."""
        return self._feedforward and self.law.params.omega_f * h <= FEEDFORWARD_MAX_OMEGA_H

    # -- prediction ---------------------------------------------------------------------

    def _dynamics(self, current, integral):
        """The controller's model as x_dot = g(s, x, tau), None when it is the plain still-water
        model (the exact code path of the law without current estimation or integrals).

        With current estimation the state is x = [eta, nu_r1, omega] (the velocity through the
        water), in which the plant's equations in a current are the still-water ones with the
        current v_c_hat + a_c_hat s (s the time since the estimate ``current`` = (v_c_hat,
        a_c_hat)) added to the position's rate (the force -m R^T a_c of the water's
        acceleration is left to the integrals; the law includes it); with ``integral`` the
        disturbance estimate k_i chi is added to the surge, pitch and yaw accelerations.
        """
        integrating = integral is not None and self._integrating
        if current is None and not integrating:
            return None
        f = self._derivative
        vx = vy = vz = ax = ay = az = du = dq = dr = 0.0
        if current is not None:
            (vx, vy, vz), (ax, ay, az) = current
        if integrating:
            (ku, kq, kr), (xu, xq, xr) = self._k_i, integral
            du, dq, dr = ku * xu, kq * xq, kr * xr

        def dynamics(s, x, tau):
            out = f(x, tau)
            out[0] += vx + ax * s
            out[1] += vy + ay * s
            out[2] += vz + az * s
            out[6] += du
            out[10] += dq
            out[11] += dr
            return out

        return dynamics

    def _predict(self, x: list[float], tau, h: float, dynamics=None, s0: float = 0.0) -> list[float]:
        """x after h seconds with tau held, by the controller's model (the midpoint rule, a
        two-stage Runge-Kutta step; a cheaper Euler step for the velocities loses the large
        transients at h = 0.5 s); ``dynamics`` from :meth:`_dynamics` at the time ``s0`` after
        its current estimate (None: the still-water model)."""
        q = 0.5 * h
        if dynamics is None:
            f = self._derivative
            d = f(x, tau)
            d = f([a + q * b for a, b in zip(x, d)], tau)
        else:
            d = dynamics(s0, x, tau)
            d = dynamics(s0 + q, [a + q * b for a, b in zip(x, d)], tau)
        return [a + h * b for a, b in zip(x, d)]

    def _replay(self, x: list[float], applied, h: float, dynamics=None) -> list[float]:
        """x carried over the steps whose outputs ``applied`` were held (one RK4 step each)."""
        if dynamics is None:
            f = self._derivative
            for tau in applied:
                x = rk4_step(lambda _t, s, tau=tau: f(s, tau), 0.0, x, h)
            return x
        for j, tau in enumerate(applied):
            x = rk4_step(lambda s, y, tau=tau: dynamics(s, y, tau), j * h, x, h)
        return x

    @staticmethod
    def _reference(p_d, p_d_dot, p_d_ddot, s: float):
        """(p_d, p_d_dot) s seconds later, by the reference's Taylor series."""
        hs = 0.5 * s * s
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = p_d, p_d_dot, p_d_ddot
        return ((px + vx * s + ax * hs, py + vy * s + ay * hs, pz + vz * s + az * hs),
                (vx + ax * s, vy + ay * s, vz + az * s))

    @staticmethod
    def _ramp(c0, c1, dt: float) -> Ramp:
        """The ramp through the guidance commands c0 (at t) and c1 (dt later)."""
        return Ramp((c0.theta_d, c0.psi_d, c0.u_d),
                    ((c1.theta_d - c0.theta_d) / dt, wrap(c1.psi_d - c0.psi_d) / dt, (c1.u_d - c0.u_d) / dt))

    def _state(self, eta, nu, nu_r) -> list[float]:
        """The model's state: [eta, nu], with current estimation [eta, nu_r1, omega]."""
        if not self._estimating:
            return [*eta, *nu]
        return [*eta, nu_r[0], nu_r[1], nu_r[2], nu[3], nu[4], nu[5]]

    def _law_velocity(self, x, current):
        """(the velocity of the state x, which is the law's velocity: nu, or with current
        estimation nu_r and omega; the current estimate v_c_hat or None)."""
        if not self._estimating or current is None:
            return x[6:], None
        return x[6:], current[0]

    @staticmethod
    def _carried(current, s: float):
        """The current estimate carried ``s`` seconds ahead with its rate."""
        if current is None or s == 0.0:
            return current
        (vx, vy, vz), a = current
        return (vx + a[0] * s, vy + a[1] * s, vz + a[2] * s), a

    # -- the output and the filters -----------------------------------------------------

    def output(self, eta, nu, p_d, p_d_dot, p_d_ddot, z, h: float, applied, delay: int = 0, *,
               nu_r=None, current=None, integral=None):
        """(output, ramp) for the step [t, t + h] that starts now.

        ``eta`` ... ``p_d_ddot`` and ``nu_r`` are the inputs, ``delay`` steps old (0: taken at
        t); ``z`` the filter state at t; ``applied`` the outputs held over the last steps,
        oldest first: at least ``delay`` of them, or none (then ``delay`` must be 0 and the
        uncompensated law at the inputs is the first guess). ``current`` is the current
        estimate (v_c_hat, a_c_hat) at the inputs' time, ``integral`` the integrals chi at t.
        The filters' ramp runs through the commands at the inputs (carried to t) and at the
        predicted middle of the step. The diagnostics of the output are those of the law at
        the middle of the step, except the position error e (the measured one) and v_c_hat
        (the estimate at t) and the velocity errors (those at t, which the integrals integrate).
        """
        forward = self.feeds_forward(h)
        law = self.law if forward else self._plain
        x = self._state(eta, nu, nu_r)
        e = (eta[0] - p_d[0], eta[1] - p_d[1], eta[2] - p_d[2])
        dynamics = self._dynamics(current if self._estimating else None, integral)
        if delay:
            x = self._replay(x, applied[-delay:], h, dynamics)
            p_d, p_d_dot = self._reference(p_d, p_d_dot, p_d_ddot, delay * h)
        now = self._carried(current, delay * h)
        nu0, v_c0 = self._law_velocity(x, now)
        if applied:
            guess = applied[-1]
        else:
            guess = law.evaluate(x[:6], nu0, p_d, p_d_dot, p_d_ddot, z, current=now, integral=integral).tau
        hh = 0.5 * h
        xm = self.predicted = self._predict(x, guess, hh, dynamics, delay * h)
        pm, vm = self._reference(p_d, p_d_dot, p_d_ddot, hh)
        middle = self._carried(now, hh)
        eta_m, (nu_m, v_c_m) = xm[:6], self._law_velocity(xm, middle)
        gm = law._guidance(eta_m, nu_m, pm, vm, z[2], v_c_m)
        g0 = law._guidance(x[:6], nu0, p_d, p_d_dot, z[2], v_c0)
        ramp = self._ramp(g0, gm, hh)
        out = law.evaluate(eta_m, nu_m, pm, vm, p_d_ddot, self.advance_filters(z, ramp, hh, feedforward=forward), gm,
                           current=middle, integral=integral, lead=hh)
        # the implicit correction (a convex combination: within the actuator limits when the law
        # clips); an integral adds k_i h/2 to the rate at which the middle's error follows tau
        X, M, N = out.tau
        (ku, kq, kr), (iu, iq, ir) = self._gains, self._k_i
        cu, cq, cr = hh * (ku + iu * hh), hh * (kq + iq * hh), hh * (kr + ir * hh)
        tau = ((X + cu * guess[0]) / (1.0 + cu), (M + cq * guess[1]) / (1.0 + cq), (N + cr * guess[2]) / (1.0 + cr))
        changes = {"tau": tau, "e": e}
        if v_c0 is not None:
            changes["v_c_hat"] = tuple(v_c0)
        if integral is not None:  # the integrals advance with the errors at the sample, not at the middle
            changes["velocity_error"] = law.velocity_errors(x[:6], nu0, z, g0)
        out = out._replace(**changes)
        return out, ramp

    def ramp(self, eta, nu, p_d, p_d_dot, p_d_ddot, z, h: float, tau, *, nu_r=None, current=None,
             integral=None) -> Ramp:
        """The command ramp over [t, t + h] for inputs taken at t with ``tau`` held (for the
        filters when the inputs changed after the output was given): through the commands at
        t and at the predicted middle of the step."""
        law = self.law
        hh = 0.5 * h
        x = self._state(eta, nu, nu_r)
        xm = self._predict(x, tau, hh, self._dynamics(current if self._estimating else None, integral))
        pm, vm = self._reference(p_d, p_d_dot, p_d_ddot, hh)
        nu0, v_c0 = self._law_velocity(x, current)
        nu_m, v_c_m = self._law_velocity(xm, self._carried(current, hh))
        g0 = law._guidance(x[:6], nu0, p_d, p_d_dot, z[2], v_c0)
        gm = law._guidance(xm[:6], nu_m, pm, vm, z[2], v_c_m)
        return self._ramp(g0, gm, hh)

    def advance_filters(self, z, ramp: Ramp, h: float, rates=None, *, feedforward: bool = True,
                        ) -> tuple[float, float, float, float, float]:
        """z after h seconds driven by the ramp: the exact solution of the filter equations.

        For an input c0 + c1 s and a rate input rho (the command rate the filters are fed: 0
        without the command feed-forward, else ``rates`` = (u_d_dot, theta_d_dot, psi_d_dot),
        or the ramp's own slope c1 when None) the second-order filter follows c0 + c1 s + d with
        d = 2 zeta (rho - c1) / w_f at the rate c1 (d = -2 zeta c1 / w_f, the lag behind a ramp,
        without feed-forward), and its deviation from that evolves by the same transition matrix
        as with a held input; the first-order one follows c0 + c1 s + (rho - c1) / w_u, its
        deviation decaying by exp(-w_u h). ``feedforward`` false: rho = 0 whatever the
        controller's setting (a step too long for the feed-forward). With the feed-forward, a step's rate input is the
        command's rate at the middle of the step (its mean over the step to second order),
        where the ramp's slope, through the commands at t and at the middle, is the rate a
        quarter of a step in: fed to the filters over a whole step, that would bias them by
        theta_d_ddot h / 4.
        """
        a00, a01, a10, a11, decay = self._transition(h)
        th_f, th_f_dot, psi_f, psi_f_dot, u_f = z
        (th0, psi0, u0), (r_th, r_psi, r_u) = ramp
        if not (self._feedforward and feedforward):
            rho_u = rho_th = rho_psi = 0.0
        elif rates is None:
            rho_u, rho_th, rho_psi = r_u, r_th, r_psi
        else:
            rho_u, rho_th, rho_psi = rates
        gain = self._offset_gain
        # theta: y = theta_f - (th0 + r s + d) tends to 0, theta_f_dot to r
        d = gain * (rho_th - r_th)
        y = th_f - th0 - d
        v = th_f_dot - r_th
        th = th0 + r_th * h + d + a00 * y + a01 * v
        th_dot = r_th + a10 * y + a11 * v
        # psi: towards the turn of psi_d nearest to psi_f
        p0 = psi_f + wrap(psi0 - psi_f)
        d = gain * (rho_psi - r_psi)
        y = psi_f - p0 - d
        v = psi_f_dot - r_psi
        ps = p0 + r_psi * h + d + a00 * y + a01 * v
        ps_dot = r_psi + a10 * y + a11 * v
        # u: y = u_f - (u0 + r s + d_u) decays
        d_u = (rho_u - r_u) * self._inv_omega_u
        uf = u0 + r_u * h + d_u + decay * (u_f - u0 - d_u)
        return (th, th_dot, ps, ps_dot, uf)


class DivergenceWatch:
    """Tells a diverged closed loop from the inputs the controller sees.

    The loop is declared diverged when a body speed or rate exceeds ``speed_limit`` (m/s or
    rad/s; the controller's ``divergence_speed``, 0: never); non-finite inputs are refused
    before, naming the inputs. The message says from when the position error grew: the last
    time it was within twice its smallest value so far (:meth:`record` notes it each step).
    """

    def __init__(self, omega_f: float, speed_limit: float = 10.0) -> None:
        self.omega_f = omega_f
        self.speed_limit = speed_limit
        self.e_min = math.inf
        self.t_low = self.e_low = None
        self.limit: float | None = None  # the limit in force: also at least twice the start's speeds

    def check(self, t: float, eta, nu, p_d, h: float | None, compensated: bool, ahead: float = 0.0) -> None:
        """Raise :class:`DivergedError` if a speed or rate exceeds the limit (the inputs are finite);
        ``ahead`` > 0: the speeds are the controller's prediction for that much later.

        The limit is ``speed_limit``, or twice the largest speed or rate of the first inputs
        seen if that is more: a start the user chose fast is not a divergence."""
        limit = self.limit
        if limit is None:
            limit = self.limit = max(self.speed_limit, 2.0 * max(abs(x) for x in nu)) if self.speed_limit else 0.0
        if limit and (abs(nu[0]) > limit or abs(nu[1]) > limit or abs(nu[2]) > limit or abs(nu[3]) > limit
                      or abs(nu[4]) > limit or abs(nu[5]) > limit):
            e = math.dist(eta[:3], p_d)
            fast = max(abs(x) for x in nu)
            since = "" if self.t_low is None else f", growing since t = {self.t_low:.6g} s (|e| = {self.e_low:.3g} m)"
            step = "the step" if h is None else f"the step h = {h:.6g} s"
            hint = ("" if compensated else
                    "; the sampling compensation (compensate_sampling = true) extends the stable range")
            when = "" if not ahead else f" the controller predicts for t = {t + ahead:.6g} s with its last output"
            raise DivergedError(
                f"the closed loop diverged: at t = {t:.6g} s the position error is {e:.3g} m and the largest speed "
                f"or rate{when} {fast:.3g} (m/s, rad/s) exceeds {limit:g} (divergence_speed){since}; {step} is likely too "
                f"large for the controller's gains and filters (omega_f h = "
                f"{'?' if h is None else format(h * self.omega_f, '.3g')}): use a smaller step{hint}"
            )

    def record(self, t: float, e) -> None:
        """Note the position error e = (ex, ey, ez) at t (for the message's "growing since")."""
        n = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        if n <= 2.0 * self.e_min:
            self.t_low, self.e_low = t, n
            if n < self.e_min:
                self.e_min = n


class DivergedError(ValueError):
    """The closed loop diverged (raised by :class:`DivergenceWatch`)."""


class Given(NamedTuple):
    """What :meth:`DigitalController.output` gives for a step, and :meth:`DigitalController.step`
    holds over it."""

    z: tuple  # the filter state at t
    out: object  # the ControlOutput held over the step
    ramp: Ramp | None  # the filters' command ramp (None: to be computed)
    inputs: tuple  # (eta, nu, p_d, p_d_dot, p_d_ddot, nu_r) the output was computed from
    t: float  # the time of the output
    observer: ObserverState | None  # the current observer after the inputs' measurement


NU_R_NAMES = ("nu_r.u", "nu_r.v", "nu_r.w")


def _checked_inputs(eta, nu, p_d, p_d_dot, nu_r):
    """``nu_r`` after checking that the controller's inputs are finite (NonFiniteError naming
    those that are not); nu_1 for ``nu_r`` None (still water)."""
    values = (*eta, *nu, *p_d, *p_d_dot, *(() if nu_r is None else nu_r))
    if not math.isfinite(sum(values)):
        bad = [f"{n} = {x!r}" for n, x in zip(INPUT_NAMES + NU_R_NAMES, values) if not math.isfinite(x)]
        raise NonFiniteError(f"controller input(s) {', '.join(bad)}: each must be a finite number")
    return (nu[0], nu[1], nu[2]) if nu_r is None else nu_r


class DigitalController:
    """The controller as a sampled-data component: what the controller FMU runs, and the pure
    sampled loop with it, so that both compute the same numbers.

    :meth:`output` gives the output for the step that starts at the current time (from the
    current inputs); :meth:`step` advances the filters, the current observer and the
    integrals over the step with the output held. With ``compensate_sampling`` false the
    output is the law at the inputs, the filters are driven by its commands held and the
    integrals advance by its velocity errors (the continuous law evaluated at the sample
    instants). With it, the law at the middle of the step takes the integrals carried there
    with the predicted errors, and the integrals advance by the errors measured at the sample:
    those at the middle are predictions by the controller's model, which a plant unlike that
    model does not follow (a bias of order h). The observer takes each measurement once, at the time it was made (inputs one step
    old were taken at the previous step).
    """

    def __init__(self, law: BacksteppingController) -> None:
        c = law.params
        self.law = law
        self.sampled = SampledLaw(law) if c.compensate_sampling else None
        self.delay = c.input_delay
        self.z: tuple | None = None  # filter state; None until the first output fixes it
        self.applied: list = []  # outputs held over the last steps, oldest first (at most max(delay, 1))
        self.h = c.sample_time or None  # the step assumed for the next output
        self.watch = DivergenceWatch(c.omega_f, c.divergence_speed)
        self.observer = CurrentObserver(c.omega_c) if c.current_estimation else None
        self.chi: tuple | None = (0.0, 0.0, 0.0) if c.integral_action else None  # the velocity errors' integrals

    def _measured(self, t: float, eta, nu_r) -> ObserverState | None:
        """The observer after the measurement (eta, nu_r) taken at t (None without estimation)."""
        if self.observer is None:
            return None
        if self.law.params.five_dof:
            eta = (eta[0], eta[1], eta[2], 0.0, eta[4], eta[5])
        return self.observer.corrected(t, eta, water_track(eta, nu_r))

    def output(self, t: float, eta, nu, p_d, p_d_dot, p_d_ddot, nu_r=None, *, stale: bool = False) -> Given:
        """The output for the step from t, from the inputs as they are now (``nu_r``: the
        water-relative velocity; None: still water, nu_r = nu_1).

        ``stale`` says that the inputs were not set since the last step (a Jacobi master reads
        the outputs before it sets the inputs): with ``input_delay_steps`` = -1 (detect) the
        inputs are then taken as one step old, else as current.
        """
        law = self.law
        nu_r = _checked_inputs(eta, nu, p_d, p_d_dot, nu_r)
        self.watch.check(t, eta, nu, p_d, self.h, self.sampled is not None)
        delay = min(int(stale) if self.delay < 0 else self.delay, len(self.applied)) if self.h is not None else 0
        measured = t - delay * self.h if delay else t
        observer = self._measured(measured, eta, nu_r)
        current = None if observer is None else observer.current(measured)
        z = self.z if self.z is not None else law.initial_filter_state(
            eta, nu, p_d, p_d_dot, nu_r, None if current is None else current[0])
        inputs = (eta, nu, p_d, p_d_dot, p_d_ddot, nu_r)
        if self.sampled is None or self.h is None:
            out, ramp = law.evaluate(eta, nu, p_d, p_d_dot, p_d_ddot, z, nu_r=nu_r, current=current,
                                     integral=self.chi), None
        else:
            out, ramp = self.sampled.output(eta, nu, p_d, p_d_dot, p_d_ddot, z, self.h, self.applied, delay,
                                            nu_r=nu_r, current=current, integral=self.chi)
            # a loop can leave any physical range within one long step: the prediction tells first
            xm = self.sampled.predicted
            self.watch.check(t, xm[:6], xm[6:], p_d, self.h, True, ahead=(delay + 0.5) * self.h)
        if not math.isfinite(sum(out.tau)):  # the law overflowed: never hand a non-finite force on
            names = ", ".join(f"tau.{n} = {x!r}" for n, x in zip("XMN", out.tau))
            error = math.sqrt(sum(x * x for x in out.e))
            raise NonFiniteError(f"the law's outputs are not finite ({names}) at a position error of "
                                 f"{error:.3g} m: the closed loop has left the range the law can compute (gains, "
                                 f"step or start far out; the divergence watch, divergence_speed, is "
                                 f"{'off' if not self.law.params.divergence_speed else 'on'})")
        self.watch.record(t, out.e)
        return Given(z, out, ramp, inputs, t, observer)

    def step(self, h: float, given: Given, inputs=None) -> None:
        """Advance over [t, t + h] with the output ``given`` (as :meth:`output` returned it) held.

        ``inputs`` (eta, nu, p_d, p_d_dot, p_d_ddot, nu_r) are the inputs at t when they differ
        from those the output was computed from (a master that sets them after reading the
        outputs): the filters then follow the commands of the current inputs, and the observer
        takes their measurement.
        """
        z, out, ramp, seen, t, observer = given
        law = self.law
        if inputs is not None:
            eta, nu, p_d, p_d_dot, p_d_ddot, nu_r = inputs
            inputs = (eta, nu, p_d, p_d_dot, p_d_ddot, _checked_inputs(eta, nu, p_d, p_d_dot, nu_r))
            observer = self._measured(t, inputs[0], inputs[5])
        current = None if observer is None else observer.current(t)
        if inputs is not None and self.z is None:  # the filters start at the commands of these inputs
            z = law.initial_filter_state(*inputs[:4], inputs[5], None if current is None else current[0])
        if self.sampled is None:
            if inputs is not None:
                out = law.evaluate(*inputs[:5], z, nu_r=inputs[5], current=current, integral=self.chi)
            rates = out.command_rate if law.params.feedforward else None
            self.z = law.advance_filters(z, out.theta_d, out.psi_d, out.u_d, h, rates)
        else:
            if inputs is not None or ramp is None:  # (ramp None: the first output, before h was known)
                source = seen if inputs is None else inputs  # (taken at t: the first output has no delay)
                ramp = self.sampled.ramp(*source[:5], z, h, out.tau, nu_r=source[5], current=current,
                                         integral=self.chi)
            forward = self.sampled.feeds_forward(self.h if self.h is not None else h)  # as the output was made
            rates = out.command_rate if forward else None  # at the middle of the step
            self.z = self.sampled.advance_filters(z, ramp, h, rates, feedforward=forward)
        if self.chi is not None:
            errors = out.velocity_error
            if inputs is not None and self.sampled is not None:  # the errors of the current inputs
                eta, nu, p_d, p_d_dot, _, nu_r = inputs
                velocity = law.velocity(nu, nu_r)
                command = law._guidance(eta, velocity, p_d, p_d_dot, z[2], None if current is None else current[0])
                errors = law.velocity_errors(eta, velocity, z, command)
            rate = law.integral_rate(errors, out.demand)
            self.chi = (self.chi[0] + h * rate[0], self.chi[1] + h * rate[1], self.chi[2] + h * rate[2])
        if observer is not None:
            self.observer.commit(observer)
        self.applied.append(out.tau)
        del self.applied[: -max(self.delay, 1)]
        self.h = h

    # -- complete state (for FMU get/set state) -------------------------------------

    def state(self) -> dict:
        w = self.watch
        observer = None if self.observer is None or self.observer.state is None else [
            self.observer.state.t, *(list(x) for x in self.observer.state[1:])]
        return {"z": None if self.z is None else list(self.z), "applied": [list(t) for t in self.applied],
                "h": self.h, "watch": [w.e_min, w.t_low, w.e_low, w.limit], "observer": observer,
                "chi": None if self.chi is None else list(self.chi)}

    def restore(self, state: dict) -> None:
        self.z = None if state["z"] is None else tuple(state["z"])
        self.applied = [tuple(t) for t in state["applied"]]
        self.h = state["h"]
        self.watch.e_min, self.watch.t_low, self.watch.e_low, self.watch.limit = state["watch"]
        if self.observer is not None:
            self.observer.restore(state.get("observer"))
        if self.chi is not None and state.get("chi") is not None:
            self.chi = tuple(float(x) for x in state["chi"])

"""Steps 1 and 2: attitude and dynamic backstepping with tracking differentiators (docs/control.md).

:class:`BacksteppingController` is a pure function of its inputs and its five filter states
z = [theta_f, theta_f_dot, psi_f, psi_f_dot, u_f]: :meth:`BacksteppingController.evaluate`
returns tau_a = (X, M, N), the diagnostics and z_dot. Nothing is mutated.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from auv_model import ACTUATED, AUVModel, CANONICAL, VehicleParameters
from auv_model.errors import NonFiniteError, ParameterError
from auv_model.kinematics import check_theta

from .guidance import command_rates, guidance, wrap
from .parameters import NOMINAL, ControllerParameters

ZERO3 = (0.0, 0.0, 0.0)

#: Names of the five tracking-differentiator states, in state-vector order.
FILTER_STATES = ("theta_f", "theta_f_dot", "psi_f", "psi_f_dot", "u_f")

_INPUT_NAMES = (
    "eta.x", "eta.y", "eta.z", "eta.phi", "eta.theta", "eta.psi",
    "nu.u", "nu.v", "nu.w", "nu.p", "nu.q", "nu.r",
    "p_d.x", "p_d.y", "p_d.z", "p_d_dot.x", "p_d_dot.y", "p_d_dot.z",
)


class ControlOutput(NamedTuple):
    tau: tuple[float, float, float]  # (X [N], M [N m], N [N m])
    u_d: float
    theta_d: float
    psi_d: float
    q_d: float
    r_d: float
    e: tuple[float, float, float]
    filter_derivative: tuple[float, float, float, float, float]
    #: the velocity errors (e_u, e_q, e_r) the integrals integrate (m/s, rad/s)
    velocity_error: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: tau before the actuator limits (equal to tau without saturate_tau)
    demand: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: the current estimate the guidance used (NED, m/s; zeros without current estimation)
    v_c_hat: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: the commands' analytic rates (u_d_dot, theta_d_dot, psi_d_dot) the filters were fed
    #: (zeros without the feed-forward, ControllerParameters.feedforward)
    command_rate: tuple[float, float, float] = (0.0, 0.0, 0.0)


class BacksteppingController:
    """Guidance + attitude backstepping + dynamic backstepping for the underactuated AUV.

    ``model`` is the controller's model of the vehicle (M_hat, D_hat), which may differ from
    the plant. The control law is the general SPD form,
    tau_a = W_aa^-1 (alpha - W_a: f_hat(nu)) with W = M_hat^-1; ``diagonal_form=True`` uses
    the scalar form instead, which is valid only for a diagonal model.
    """

    def __init__(
        self,
        params: ControllerParameters = NOMINAL,
        model: VehicleParameters = CANONICAL,
        *,
        diagonal_form: bool = False,
    ) -> None:
        if diagonal_form and not model.is_diagonal:
            raise ParameterError("the diagonal form of the control law needs a diagonal vehicle model (no couplings)")
        self.params = params
        self.model = AUVModel(model, five_dof=params.five_dof)
        W = self.model.M_inv_entries  # M_hat^-1 on its blocks (u), (p), (v, r), (w, q)
        # W_aa (rows and columns u, q, r) is diagonal: q and r lie in different blocks of W.
        # tau_a = W_aa^-1 alpha - P f with P = W_aa^-1 W_a:, evaluated on the nonzero entries
        # of W_aa^-1 and P only (row i of P is W_aa^-1[i, i] times row ACTUATED[i] of W).
        W_aa_inv = [1.0 / W[a, a] for a in ACTUATED]
        self._Waa_inv_rows = tuple(((i, w),) for i, w in enumerate(W_aa_inv))
        self._P_rows = tuple(
            tuple((k, x) for k in range(6) if (a, k) in W and (x := w * W[a, k]) != 0.0)
            for a, w in zip(ACTUATED, W_aa_inv)
        )
        M = self.model.M_entries
        self._m_diag = (M[0, 0], M[4, 4], M[5, 5])
        self.diagonal_form = diagonal_form
        self._e_sat = params.e_sat if params.saturate_error else None
        self._discrete: dict[float, tuple[float, float, float, float, float]] = {}  # h -> filter transition

    # -- filters ------------------------------------------------------------------------

    def initial_filter_state(self, eta, nu, p_d, p_d_dot, nu_r=None, v_c_hat=None) -> tuple[float, float, float, float, float]:
        """z(t0): the filters start at the raw commands with zero rates."""
        cmd = self._guidance(eta, self.velocity(nu, nu_r), p_d, p_d_dot, float(eta[5]), v_c_hat)
        return (cmd.theta_d, 0.0, cmd.psi_d, 0.0, cmd.u_d)

    def velocity(self, nu, nu_r=None):
        """The body velocity the law works with: nu over ground, or with ``current_estimation``
        the water-relative (u_r, v_r, w_r) of ``nu_r`` and the rates of nu (``nu_r`` None: still
        water, nu_r = nu_1)."""
        if not self.params.current_estimation or nu_r is None:
            return nu
        return (nu_r[0], nu_r[1], nu_r[2], nu[3], nu[4], nu[5])

    def _guidance(self, eta, nu, p_d, p_d_dot, psi_hold: float, v_c_hat=None):
        """The guidance command for the law velocity ``nu``; with a current estimate ``v_c_hat``
        (NED) the demanded velocity through the water is xi - v_c_hat."""
        c = self.params
        phi = 0.0 if c.five_dof else eta[3]
        if v_c_hat is not None:
            p_d_dot = (p_d_dot[0] - v_c_hat[0], p_d_dot[1] - v_c_hat[1], p_d_dot[2] - v_c_hat[2])
        return guidance(
            eta[:3], p_d, p_d_dot, phi, nu[1], nu[2], K=c.K, u_min=c.u_min, h_min=c.h_min,
            theta_max=c.theta_max, e_sat=self._e_sat, psi_hold=psi_hold,
        )

    # -- control law --------------------------------------------------------------------

    def evaluate(self, eta, nu, p_d, p_d_dot, p_d_ddot, z, command=None, *, nu_r=None, current=None,
                 integral=None, lead: float = 0.0) -> ControlOutput:
        """tau_a, diagnostics and the filter-state derivative for the given inputs and filter state.

        ``p_d_ddot`` is part of the interface (the reference provides it); the filtered
        derivative estimates do not need it. ``command``: the guidance command for these inputs
        when the caller has computed it already (:mod:`controller.sampling`).

        With ``current_estimation`` the law works with the water-relative velocity ``nu_r``
        (u_r, v_r, w_r; None: nu's) and the current estimate ``current`` = (v_c_hat, a_c_hat)
        (NED; None: still water): the guidance demands xi - v_c_hat through the water and the model's
        forces include -m R^T a_c_hat. With ``integral_action``, ``integral`` holds the
        integrals chi of the velocity errors (None: zero), taken ``lead`` seconds ahead
        (chi + lead e) as the sampled law evaluates the middle of a step.
        """
        c = self.params
        values = (*eta, *nu, *p_d, *p_d_dot)
        if not math.isfinite(sum(values)):
            bad = [f"{n} = {x!r}" for n, x in zip(_INPUT_NAMES, values) if not math.isfinite(x)]
            raise NonFiniteError(f"controller input(s) {', '.join(bad)}: each must be a finite number")
        th_f, th_f_dot, psi_f, psi_f_dot, u_f = z
        v_c_hat = a_c_hat = None
        if c.current_estimation:
            nu = self.velocity(nu, nu_r)
            if current is not None:
                v_c_hat, a_c_hat = current

        if command is None:
            cmd = self._guidance(eta, nu, p_d, p_d_dot, psi_f, v_c_hat)
        else:
            cmd = command
        f = self.model.hydrodynamic_forces(nu)
        rates = self._command_rates(eta, nu, p_d_ddot, a_c_hat, cmd, f) if c.feedforward else None

        z_dot = self.filter_derivative(z, cmd.theta_d, cmd.psi_d, cmd.u_d, rates)
        _, th_f_ddot, _, psi_f_ddot, u_f_dot = z_dot
        if c.command_filtered:
            th_r, psi_r, u_r = th_f, psi_f, u_f
        else:
            th_r, psi_r, u_r = cmd.theta_d, cmd.psi_d, cmd.u_d

        # attitude backstepping: (theta_d, psi_d) -> (q_d, r_d)
        u, v, w, p, q, r = nu
        phi, theta, psi = eta[3], eta[4], eta[5]
        if c.five_dof:
            phi, p = 0.0, 0.0
        cth, sth, cphi, sphi, e_th, e_psi, A, B, q_d, r_d = self._attitude(phi, theta, psi, z, th_r, psi_r)
        # measured Euler rates [phi_dot, theta_dot, psi_dot] = T_Theta nu2
        qr = sphi * q + cphi * r
        phi_dot = 0.0 if c.five_dof else p + qr * sth / cth
        th_dot = cphi * q - sphi * r
        psi_dot = qr / cth
        A_dot = th_f_ddot - c.k_theta * (th_dot - th_f_dot)
        B_dot = psi_f_ddot - c.k_psi * (psi_dot - psi_f_dot)
        # G_dot = phi_dot dG/dphi + theta_dot dG/dtheta
        q_d_dot = (
            (-sphi * phi_dot) * A + (cphi * cth * phi_dot - sphi * sth * th_dot) * B
            + cphi * A_dot + sphi * cth * B_dot
        )
        r_d_dot = (
            (-cphi * phi_dot) * A + (-sphi * cth * phi_dot - cphi * sth * th_dot) * B
            - sphi * A_dot + cphi * cth * B_dot
        )

        # dynamic backstepping: (u_d, q_d, r_d) -> tau_a
        e_u, e_q, e_r = u - u_r, q - q_d, r - r_d
        alpha_u = u_f_dot - c.k_u * e_u
        alpha_q = q_d_dot - c.k_q * e_q
        alpha_r = r_d_dot - c.k_r * e_r
        if c.cross_term:  # - G^-T [e_theta, e_psi]
            alpha_q -= cphi * e_th + sphi / cth * e_psi
            alpha_r -= -sphi * e_th + cphi / cth * e_psi
        if c.integral_action:  # - k_i chi, the integrals taken ``lead`` seconds ahead
            ki_u, ki_q, ki_r = c.k_i
            chi_u, chi_q, chi_r = ZERO3 if integral is None else integral
            alpha_u -= ki_u * (chi_u + lead * e_u)
            alpha_q -= ki_q * (chi_q + lead * e_q)
            alpha_r -= ki_r * (chi_r + lead * e_r)
        if a_c_hat is not None and any(a_c_hat):  # the force of the water's acceleration, -m R^T a_c
            m = self.model.params.m
            x, y, z = a_c_hat
            cpsi, spsi = math.cos(psi), math.sin(psi)
            x1, y1 = cpsi * x + spsi * y, cpsi * y - spsi * x  # R^T as in auv_model.ned_to_body
            x2, z2 = cth * x1 - sth * z, sth * x1 + cth * z
            f = (f[0] - m * x2, f[1] - m * (cphi * y1 + sphi * z2), f[2] - m * (cphi * z2 - sphi * y1), f[3], f[4], f[5])
        tau = self._diagonal_law(alpha_u, alpha_q, alpha_r, f) if self.diagonal_form else self._general_law(
            alpha_u, alpha_q, alpha_r, f
        )
        demand = tau
        if c.saturate_tau:
            tau = tuple(min(max(t, -lim), lim) for t, lim in zip(tau, c.tau_max))
        return ControlOutput(
            tau, cmd.u_d, cmd.theta_d, cmd.psi_d, q_d, r_d, cmd.e,
            z_dot, (e_u, e_q, e_r), demand, ZERO3 if v_c_hat is None else tuple(v_c_hat),
            ZERO3 if rates is None else rates,
        )

    def _command_rates(self, eta, nu, p_d_ddot, a_c_hat, cmd, f) -> tuple[float, float, float]:
        """(u_d_dot, theta_d_dot, psi_d_dot) of the guidance command ``cmd`` along the motion
        (:func:`controller.guidance.command_rates`): the law velocity's sway and heave move with
        the model's accelerations M_hat^-1 f (the actuators' share of them, zero for a diagonal
        model, is left out), the command with the current estimate's rate ``a_c_hat``."""
        c = self.params
        phi, theta = eta[3], eta[4]
        p_rate, q, r = nu[3], nu[4], nu[5]
        if c.five_dof:
            phi, p_rate = 0.0, 0.0
        phi_dot = 0.0 if c.five_dof else p_rate + (math.sin(phi) * q + math.cos(phi) * r) * math.tan(theta)
        W = self.model.M_inv_entries
        v_dot = sum(W[1, k] * f[k] for k in (1, 5) if (1, k) in W)
        w_dot = sum(W[2, k] * f[k] for k in (2, 4) if (2, k) in W)
        return command_rates(cmd, p_d_ddot, ZERO3 if a_c_hat is None else a_c_hat, phi, phi_dot,
                             nu[1], nu[2], v_dot, w_dot, K=c.K, u_min=c.u_min, h_min=c.h_min,
                             theta_max=c.theta_max, e_sat=self._e_sat)

    def _attitude(self, phi: float, theta: float, psi: float, z, th_r: float, psi_r: float):
        """The attitude backstepping step: (cos theta, sin theta, cos phi, sin phi, e_theta, e_psi,
        A, B, q_d, r_d) for the attitude, the filter state z and the references th_r, psi_r."""
        c = self.params
        cth = check_theta(theta)
        sth = math.sin(theta)
        cphi, sphi = math.cos(phi), math.sin(phi)
        e_th = theta - th_r
        e_psi = wrap(psi - psi_r)
        A = z[1] - c.k_theta * e_th
        B = z[3] - c.k_psi * e_psi
        return cth, sth, cphi, sphi, e_th, e_psi, A, B, cphi * A + sphi * cth * B, -sphi * A + cphi * cth * B

    def velocity_errors(self, eta, nu, z, command) -> tuple[float, float, float]:
        """(e_u, e_q, e_r) of the law velocity ``nu`` (:meth:`velocity`) against the demand of
        the guidance command ``command`` and the filter state z, without the rest of the law
        (what the integrals of a sampled law integrate at the samples)."""
        c = self.params
        if c.command_filtered:
            th_r, psi_r, u_r = z[0], z[2], z[4]
        else:
            th_r, psi_r, u_r = command.theta_d, command.psi_d, command.u_d
        phi = 0.0 if c.five_dof else eta[3]
        q_d, r_d = self._attitude(phi, eta[4], eta[5], z, th_r, psi_r)[8:]
        return (nu[0] - u_r, nu[4] - q_d, nu[5] - r_d)

    def integral_rate(self, errors, demand) -> tuple[float, float, float]:
        """chi_dot for the velocity errors ``errors`` (e_u, e_q, e_r) and the law's ``demand``
        (tau before the limits): the errors, except that a channel whose demand is at or beyond
        the vehicle's limit tau_max (whether or not saturate_tau clips it) stops integrating in
        the direction that would drive the demand further out (anti-windup). Zeros without
        integral action."""
        c = self.params
        if not c.integral_action:
            return ZERO3
        (eu, eq, er), (X, M, N) = errors, demand
        return (0.0 if X * eu < 0.0 and abs(X) >= c.tau_max_X else eu,
                0.0 if M * eq < 0.0 and abs(M) >= c.tau_max_M else eq,
                0.0 if N * er < 0.0 and abs(N) >= c.tau_max_N else er)

    def advance_filters(self, z, theta_d: float, psi_d: float, u_d: float, h: float,
                        rates=None) -> tuple[float, float, float, float, float]:
        """z after h seconds with the raw commands held: the exact solution of the linear
        filter equations of :meth:`filter_derivative` (a zero-order-hold discretization). With
        the commands' ``rates`` (u_d_dot, theta_d_dot, psi_d_dot; command feed-forward) the
        commands move as ramps at those rates over the step instead (a first-order hold), which
        the fed-forward filters follow without lag: their deviation from the ramp evolves by the
        same transition.

        With e = theta_f - theta_d, [e, e_dot] evolves by Phi(h) = exp(A h), A = [[0, 1], [-w^2, -2 zeta w]]
        (:func:`filter_transition`); psi is filtered towards psi_f + wrap(psi_d - psi_f) (the nearest
        turn of psi_d), and u_f - u_d decays by exp(-w_u h). Phi is computed once per step size.
        """
        a00, a01, a10, a11, decay = self.filter_transition(h)
        th_f, th_f_dot, psi_f, psi_f_dot, u_f = z
        e = th_f - theta_d
        d = wrap(psi_d - psi_f)  # psi_f moves towards psi_f + d
        if rates is not None:
            du, dth, dpsi = rates
            return (
                theta_d + dth * h + a00 * e + a01 * (th_f_dot - dth),
                dth + a10 * e + a11 * (th_f_dot - dth),
                psi_f + d + dpsi * h - a00 * d + a01 * (psi_f_dot - dpsi),
                dpsi - a10 * d + a11 * (psi_f_dot - dpsi),
                u_d + du * h + decay * (u_f - u_d),
            )
        return (
            theta_d + a00 * e + a01 * th_f_dot,
            a10 * e + a11 * th_f_dot,
            psi_f + d - a00 * d + a01 * psi_f_dot,
            -a10 * d + a11 * psi_f_dot,
            u_d + decay * (u_f - u_d),
        )

    def filter_transition(self, h: float) -> tuple[float, float, float, float, float]:
        """(Phi_00, Phi_01, Phi_10, Phi_11, exp(-w_u h)): the filters' transition over h seconds."""
        try:
            return self._discrete[h]
        except KeyError:
            return self._discretize(h)

    def _discretize(self, h: float) -> tuple[float, float, float, float, float]:
        if not (h > 0.0 and math.isfinite(h)):
            raise ParameterError(f"filter step must be a finite number > 0 s, got {h!r}")
        c = self.params
        entry = (*filter_transition(c.omega_f, c.zeta_f, h), math.exp(-c.omega_u * h))
        if len(self._discrete) < 64:  # a few step sizes per run; bounded all the same
            self._discrete[h] = entry
        return entry

    def filter_derivative(self, z, theta_d: float, psi_d: float, u_d: float,
                          rates=None) -> tuple[float, float, float, float, float]:
        """z_dot of the tracking differentiators driven by the raw commands.

        theta_f_ddot = w_f^2 (theta_d - theta_f) - 2 zeta w_f theta_f_dot, the same for psi with
        wrap(psi_d - psi_f), and u_f_dot = w_u (u_d - u_f). With the commands' rates ``rates`` =
        (u_d_dot, theta_d_dot, psi_d_dot) (command feed-forward) the filters follow the rates too:
        theta_f_ddot = w_f^2 (theta_d - theta_f) + 2 zeta w_f (theta_d_dot - theta_f_dot) and
        u_f_dot = w_u (u_d - u_f) + u_d_dot, which follow a command moving at a steady rate
        without lag.
        """
        c = self.params
        th_f, th_f_dot, psi_f, psi_f_dot, u_f = z
        wf, zf = c.omega_f, c.zeta_f
        if rates is None:
            return (
                th_f_dot,
                wf * wf * (theta_d - th_f) - 2.0 * zf * wf * th_f_dot,
                psi_f_dot,
                wf * wf * wrap(psi_d - psi_f) - 2.0 * zf * wf * psi_f_dot,
                c.omega_u * (u_d - u_f),
            )
        du, dth, dpsi = rates
        return (
            th_f_dot,
            wf * wf * (theta_d - th_f) + 2.0 * zf * wf * (dth - th_f_dot),
            psi_f_dot,
            wf * wf * wrap(psi_d - psi_f) + 2.0 * zf * wf * (dpsi - psi_f_dot),
            c.omega_u * (u_d - u_f) + du,
        )

    def _general_law(self, alpha_u: float, alpha_q: float, alpha_r: float, f) -> tuple[float, float, float]:
        """tau_a = W_aa^-1 alpha - (W_aa^-1 W_a:) f, for any SPD model M_hat and any D_hat."""
        alpha = (alpha_u, alpha_q, alpha_r)
        return tuple(
            sum([c * alpha[j] for j, c in wrow]) - sum([c * f[k] for k, c in prow])
            for wrow, prow in zip(self._Waa_inv_rows, self._P_rows)
        )

    def _diagonal_law(self, alpha_u: float, alpha_q: float, alpha_r: float, f) -> tuple[float, float, float]:
        """The scalar form for a diagonal model: X = m11 alpha_u - f_1, M = m55 alpha_q - f_5, N = m66 alpha_r - f_6."""
        m11, m55, m66 = self._m_diag
        return (m11 * alpha_u - f[0], m55 * alpha_q - f[4], m66 * alpha_r - f[5])


def filter_transition(omega: float, zeta: float, h: float) -> tuple[float, float, float, float]:
    """exp(A h) for the second-order filter A = [[0, 1], [-w^2, -2 zeta w]] (w = omega > 0,
    zeta > 0), as its entries (a00, a01, a10, a11), in closed form.

    With s = zeta w and b^2 = s^2 - w^2 = w^2 (zeta^2 - 1), (A + s I)^2 = b^2 I, hence
    exp(A h) = exp(-s h) [C I + S (A + s I)] with C = cosh(b h), S = sinh(b h) / b (overdamped),
    C = cos(|b| h), S = sin(|b| h) / |b| (underdamped) and C = 1, S = h (critically damped,
    zeta = 1), so that a00 = E (C + s S), a01 = E S, a10 = -w^2 E S, a11 = E (C - s S) with
    E = exp(-s h).
    """
    w, s = omega, zeta * omega
    if zeta == 1.0:
        e = math.exp(-s * h)
        ec, es = e, e * h
    elif zeta < 1.0:
        b = w * math.sqrt((1.0 - zeta) * (1.0 + zeta))
        e = math.exp(-s * h)
        ec, es = e * math.cos(b * h), e * math.sin(b * h) / b
    else:
        b = w * math.sqrt((zeta - 1.0) * (zeta + 1.0))
        if b * h < 1.0:
            e = math.exp(-s * h)
            ec, es = e * math.cosh(b * h), e * math.sinh(b * h) / b
        else:  # exp(-s h) cosh(b h) from the two decaying exponentials (no overflow for long steps)
            slow = math.exp(-w / (zeta + math.sqrt((zeta - 1.0) * (zeta + 1.0))) * h)  # exp((b - s) h)
            fast = math.exp(-(b + s) * h)
            ec, es = 0.5 * (slow + fast), 0.5 * (slow - fast) / b
    return (ec + s * es, es, -w * w * es, ec - s * es)

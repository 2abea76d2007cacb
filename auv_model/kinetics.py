"""Kinetics (Fossen 2011, Chapter 6; paper Eq. 3-4): M nu_dot + C(nu) nu + D(nu) nu + g(eta) = tau.

tau = [X, 0, 0, 0, M, N]: a single propeller and independent pitch and yaw moments. The
actuated degrees of freedom are a = {u, q, r}, 0-based indices :data:`ACTUATED`.
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import TYPE_CHECKING

from .errors import NonFiniteError
from .integrators import rk4_steps
from .kinematics import eta_dot, ned_to_body
from .parameters import BLOCK_ENTRIES, CANONICAL, PAIRS, VehicleParameters

if TYPE_CHECKING:
    import numpy as np

#: 0-based indices of the actuated DOFs (surge, pitch, yaw) in nu and tau.
ACTUATED = (0, 4, 5)


def skew(x) -> np.ndarray:
    """S(x), with S(x) y = x cross y."""
    import numpy as np  # deferred: the list-based hot path (the FMUs' runtime) runs without numpy

    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def coriolis_from_mass(A: np.ndarray, nu) -> np.ndarray:
    """The skew-symmetric C(nu) that belongs to a symmetric 6x6 inertia matrix A (MSS ``m2c``).

    a = A11 nu1 + A12 nu2, b = A21 nu1 + A22 nu2, C = [[0, -S(a)], [-S(a), -S(b)]].
    """
    import numpy as np

    nu = np.asarray(nu, dtype=float)
    A = 0.5 * (A + A.T)
    a = A[:3, :3] @ nu[:3] + A[:3, 3:] @ nu[3:]
    b = A[3:, :3] @ nu[:3] + A[3:, 3:] @ nu[3:]
    C = np.zeros((6, 6))
    C[:3, 3:] = -skew(a)
    C[3:, :3] = -skew(a)
    C[3:, 3:] = -skew(b)
    return C


class AUVModel:
    """The 6-DOF AUV (docs/model.md), with its matrices computed once.

    ``five_dof=True`` is the 5-DOF reduction: phi = p = 0 are imposed, so their
    derivatives are zero and they are read as zero wherever they appear.

    The hot path (:meth:`hydrodynamic_forces`, :meth:`acceleration`, :meth:`derivative_list`)
    works on plain floats: ``M_entries``, ``M_inv_entries`` and ``D_L_entries`` hold the
    entries of M, M^-1 and D_L on their blocks (u), (p), (v, r), (w, q) (by 0-based
    (row, column); every other entry is zero), M^-1 from the closed-form inverses of the
    blocks. The 6 x 6 numpy arrays ``M``, ``M_inv``, ... are computed on first access.
    """

    def __init__(self, params: VehicleParameters = CANONICAL, five_dof: bool = False) -> None:
        self.params = params
        self.five_dof = bool(five_dof)
        self.M_entries = params.mass_entries()
        self.M_inv_entries = invert_blocks(self.M_entries)
        self.D_L_entries = params.linear_damping_entries()
        self.is_diagonal = params.is_diagonal
        self._m = params.m  # M_RB = diag(m, m, m, I_x, I_y, I_z) with r_g = 0
        pick = lambda entries: tuple(entries[ij] for ij in BLOCK_ENTRIES)  # noqa: E731
        self._coefficients = (
            pick(self.M_entries) + pick(self.D_L_entries) + params.quadratic_damping_coefficients()
            + pick(self.M_inv_entries)
        )

    # -- matrices (for tests, diagnostics and readers; numpy arrays, read-only) -------------

    @cached_property
    def M_RB(self) -> np.ndarray:
        return _frozen(self.params.rigid_body_mass_matrix())

    @cached_property
    def M_A(self) -> np.ndarray:
        return _frozen(self.params.added_mass_matrix())

    @cached_property
    def M(self) -> np.ndarray:
        return _frozen(self.M_RB + self.M_A)

    @cached_property
    def M_inv(self) -> np.ndarray:
        import numpy as np

        return _frozen(np.linalg.inv(self.M))

    @cached_property
    def D_L(self) -> np.ndarray:
        return _frozen(self.params.linear_damping_matrix())

    @cached_property
    def d_quadratic(self) -> np.ndarray:
        return _frozen(self.params.quadratic_damping())

    def coriolis_matrix(self, nu) -> np.ndarray:
        """C(nu) = C_RB(nu) + C_A(nu), Munk moments kept (Fossen 2011, Thm 3.2)."""
        return coriolis_from_mass(self.M_RB, nu) + coriolis_from_mass(self.M_A, nu)

    def damping_matrix(self, nu) -> np.ndarray:
        """D(nu) = D_L + diag(d_i |nu_i|)."""
        import numpy as np

        return self.D_L + np.diag(self.d_quadratic * np.abs(np.asarray(nu, dtype=float)))

    @staticmethod
    def restoring_forces(eta) -> np.ndarray:
        """g(eta) = 0: neutrally buoyant with CB = CG, no restoring force or moment."""
        import numpy as np

        return np.zeros(6)

    # -- hot path -----------------------------------------------------------------------
    #
    # M, M^-1 and D_L of this vehicle are block-diagonal under the DOF permutation
    # (u), (p), (v, r), (w, q): the test couplings are the only off-diagonal entries a
    # VehicleParameters can hold. The hot path spells the products out on those blocks in
    # plain floats; :func:`_sparse_coefficients` checks the structure once.

    def hydrodynamic_forces(self, nu) -> list[float]:
        """f(nu) = -C(nu) nu - D(nu) nu (g = 0), six floats.

        C(nu) nu = [nu2 x a, nu1 x a + nu2 x b] with [a; b] = M nu, which is the
        skew-symmetric form of C applied to nu without building C.
        """
        u, v, w, p, q, r = nu
        if self.five_dof:
            p = 0.0
        (m11, m22, m26, m33, m35, m44, m53, m55, m62, m66,
         d11, d22, d26, d33, d35, d44, d53, d55, d62, d66, q1, q2, q3, q4, q5, q6) = self._coefficients[:26]
        a0 = m11 * u
        a1 = m22 * v + m26 * r
        a2 = m33 * w + m35 * q
        b0 = m44 * p
        b1 = m53 * w + m55 * q
        b2 = m62 * v + m66 * r
        return [
            -(q * a2 - r * a1) - d11 * u - q1 * abs(u) * u,
            -(r * a0 - p * a2) - d22 * v - d26 * r - q2 * abs(v) * v,
            -(p * a1 - q * a0) - d33 * w - d35 * q - q3 * abs(w) * w,
            -(v * a2 - w * a1 + q * b2 - r * b1) - d44 * p - q4 * abs(p) * p,
            -(w * a0 - u * a2 + r * b0 - p * b2) - d53 * w - d55 * q - q5 * abs(q) * q,
            -(u * a1 - v * a0 + p * b1 - q * b0) - d62 * v - d66 * r - q6 * abs(r) * r,
        ]

    def acceleration(self, nu, tau_a, force=None) -> list[float]:
        """nu_dot = M^-1 (f(nu) + tau), with tau = [X, 0, 0, 0, M, N] from ``tau_a = (X, M, N)``;
        ``force`` (three floats, N) is a further body-frame force added to f(nu) before tau."""
        f0, f1, f2, f3, f4, f5 = self.hydrodynamic_forces(nu)
        if force is not None:
            f0 += force[0]
            f1 += force[1]
            f2 += force[2]
        f0 += tau_a[0]
        f4 += tau_a[1]
        f5 += tau_a[2]
        i11, i22, i26, i33, i35, i44, i53, i55, i62, i66 = self._coefficients[26:]
        return [
            i11 * f0,
            i22 * f1 + i26 * f5,
            i33 * f2 + i35 * f4,
            0.0 if self.five_dof else i44 * f3,
            i53 * f2 + i55 * f4,
            i62 * f1 + i66 * f5,
        ]

    def derivative_list(self, x, tau_a) -> list[float]:
        """x_dot for x = [eta, nu] (12 floats) as a list; the form the integrators call."""
        eta, nu = x[:6], x[6:12]
        if self.five_dof:
            eta = (eta[0], eta[1], eta[2], 0.0, eta[4], eta[5])
            nu = (nu[0], nu[1], nu[2], 0.0, nu[4], nu[5])
        deta = eta_dot(eta, nu)
        if self.five_dof:
            deta = (deta[0], deta[1], deta[2], 0.0, deta[4], deta[5])
        out = [*deta, *self.acceleration(nu, tau_a)]
        if not math.isfinite(sum(out)):
            raise NonFiniteError("state derivative is not finite" + _describe(x[:12], tau_a))
        return out

    def derivative_in_current(self, x, tau_a, v_c, a_c) -> list[float]:
        """x_dot for x = [eta, nu] (nu over ground) in an irrotational ocean current of NED
        velocity ``v_c`` and acceleration ``a_c`` (m/s, m/s^2; three floats each), as a list.

        Fossen 2011, the equations of motion with ocean currents (r_g = 0, docs/model.md)::

            v_c^b = R^T v_c,  a_c^b = R^T a_c,  nu_r = nu - [v_c^b; 0]
            eta_dot = J(eta) nu
            nu_r_dot = M^-1 (f(nu_r) - [m a_c^b; 0] + tau)
            nu_dot = nu_r_dot + [a_c^b - omega x v_c^b; 0]

        computed in this order of operations (the native plant repeats it). With a zero current
        this is :meth:`derivative_list` up to the signs of zeros; the plant calls that then.
        """
        eta, nu = x[:6], x[6:12]
        if self.five_dof:
            eta = (eta[0], eta[1], eta[2], 0.0, eta[4], eta[5])
            nu = (nu[0], nu[1], nu[2], 0.0, nu[4], nu[5])
        d0, d1, d2, d3, d4, d5, cu, cv, cw, au, av, aw = eta_dot(eta, nu, (v_c, a_c))
        u, v, w, p, q, r = nu
        m = self._m
        deta = (d0, d1, d2, 0.0, d4, d5) if self.five_dof else (d0, d1, d2, d3, d4, d5)
        du, dv, dw, dp, dq, dr = self.acceleration((u - cu, v - cv, w - cw, p, q, r), tau_a, (-m * au, -m * av, -m * aw))
        out = [*deta, du + (au - (q * cw - r * cv)), dv + (av - (r * cu - p * cw)), dw + (aw - (p * cv - q * cu)),
               dp, dq, dr]
        if not math.isfinite(sum(out)):
            raise NonFiniteError("state derivative is not finite" + _describe(x[:12], tau_a, (*v_c, *a_c)))
        return out

    def advance(self, x, tau_a, h: float, max_substep: float, t: float = 0.0, v_c=None, a_c=None) -> list[float]:
        """x = [eta, nu] at t + h from x at t, with ``tau_a`` held over the step and the current
        v_c(t + s) = v_c + a_c s (a first-order hold; ``None`` for zero), by equal RK4
        substeps no longer than ``max_substep`` (:func:`~auv_model.integrators.rk4_steps`).

        With a zero current (every component exactly 0, or None) this integrates
        :meth:`derivative_list`, the still-water equations; otherwise
        :meth:`derivative_in_current` with the current evaluated at the time of each stage,
        counted from the start of the step.
        """
        if _zero(v_c) and _zero(a_c):
            derivative = self.derivative_list
            return rk4_steps(lambda _t, s: derivative(s, tau_a), t, x, h, max_substep)
        cx, cy, cz = ZERO3 if v_c is None else v_c
        ax, ay, az = a_c = ZERO3 if a_c is None else a_c
        derivative = self.derivative_in_current
        return rk4_steps(lambda s, y: derivative(y, tau_a, (cx + ax * s, cy + ay * s, cz + az * s), a_c),
                         t, x, h, max_substep, local_time=True)

    def derivative(self, x, tau_a) -> np.ndarray:
        """x_dot for the 12-state x = [eta, nu] under the actuated input tau_a = (X, M, N), as an array."""
        import numpy as np

        return np.array(self.derivative_list([float(xi) for xi in x], [float(t) for t in tau_a]))


def relative_velocity(eta, nu, v_c) -> tuple[float, float, float]:
    """(u_r, v_r, w_r) = nu_1 - R(Theta)^T v_c: the body velocity through the water of a
    vehicle at ``eta`` moving at ``nu`` over ground in a current of NED velocity ``v_c`` (what
    a DVL in water-track mode measures); nu_1 itself, exactly, in still water (``v_c`` None or 0)."""
    if _zero(v_c):
        return (nu[0], nu[1], nu[2])
    cu, cv, cw = ned_to_body(eta[3], eta[4], eta[5], v_c[0], v_c[1], v_c[2])
    return (nu[0] - cu, nu[1] - cv, nu[2] - cw)


#: Names of the 12 states [eta, nu] and the three actuated inputs, for messages.
STATE_NAMES = ("eta.x", "eta.y", "eta.z", "eta.phi", "eta.theta", "eta.psi",
               "nu.u", "nu.v", "nu.w", "nu.p", "nu.q", "nu.r")
INPUT_NAMES = ("X", "M", "N")


ZERO3 = (0.0, 0.0, 0.0)


def _zero(vector) -> bool:
    """True for None or a vector whose components are all exactly 0 (still water)."""
    return vector is None or not any(vector)


CURRENT_NAMES = ("v_c.x", "v_c.y", "v_c.z", "v_c_dot.x", "v_c_dot.y", "v_c_dot.z")


def _describe(x, tau_a, current=()) -> str:
    """The state and input in one line: the entries that are not finite, or else the largest
    position, angle and velocity and the input (a state that left any physical range)."""
    values = [*zip(STATE_NAMES, x), *zip(("tau_a." + n for n in INPUT_NAMES), tau_a), *zip(CURRENT_NAMES, current)]
    bad = [f"{name} = {v!r}" for name, v in values if not math.isfinite(v)]
    if bad:
        return " because of " + ", ".join(bad)
    largest = [max(group, key=lambda item: abs(item[1])) for group in (values[0:3], values[3:6], values[6:12])]
    return (": the state has left any physical range (largest: " + ", ".join(f"{n} = {v:.3g}" for n, v in largest)
            + ") under the input tau_a = (" + ", ".join(f"{v:.3g}" for v in tau_a) + ")"
            + ("" if not current else " in the current (v_c, v_c_dot) = (" + ", ".join(f"{v:.3g}" for v in current) + ")"))


def invert_blocks(entries: dict[tuple[int, int], float]) -> dict[tuple[int, int], float]:
    """The inverse of a block-diagonal matrix given by its entries on :data:`BLOCK_ENTRIES`:
    1 / x for the 1 x 1 blocks and each diagonal 2 x 2 block, the closed form
    [[a, b], [c, d]]^-1 = [[d, -b], [-c, a]] / (a d - b c) for each coupled 2 x 2 block.

    Raises ZeroDivisionError for a singular matrix (a validated mass matrix is positive definite).
    """
    inverse = {(0, 0): 1.0 / entries[0, 0], (3, 3): 1.0 / entries[3, 3]}
    for i, j in PAIRS:
        a, b, c, d = entries[i, i], entries[i, j], entries[j, i], entries[j, j]
        if b == 0.0 and c == 0.0:
            inverse.update({(i, i): 1.0 / a, (i, j): 0.0, (j, i): 0.0, (j, j): 1.0 / d})
        else:
            det = a * d - b * c
            inverse.update({(i, i): d / det, (i, j): -b / det, (j, i): -c / det, (j, j): a / det})
    return inverse


def _frozen(A: np.ndarray) -> np.ndarray:
    A.setflags(write=False)
    return A

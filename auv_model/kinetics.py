"""Kinetics (Fossen 2011, Chapter 6; paper Eq. 3-4): M nu_dot + C(nu) nu + D(nu) nu + g(eta) = tau.

tau = [X, 0, 0, 0, M, N]: a single propeller and independent pitch and yaw moments. The
actuated degrees of freedom are a = {u, q, r}, 0-based indices :data:`ACTUATED`.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import NonFiniteError
from .kinematics import eta_dot
from .parameters import CANONICAL, VehicleParameters

#: 0-based indices of the actuated DOFs (surge, pitch, yaw) in nu and tau.
ACTUATED = (0, 4, 5)


def skew(x) -> np.ndarray:
    """S(x), with S(x) y = x cross y."""
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def coriolis_from_mass(A: np.ndarray, nu) -> np.ndarray:
    """The skew-symmetric C(nu) that belongs to a symmetric 6x6 inertia matrix A (MSS ``m2c``).

    a = A11 nu1 + A12 nu2, b = A21 nu1 + A22 nu2, C = [[0, -S(a)], [-S(a), -S(b)]].
    """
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
    """

    def __init__(self, params: VehicleParameters = CANONICAL, five_dof: bool = False) -> None:
        self.params = params
        self.five_dof = bool(five_dof)
        self.M_RB = params.rigid_body_mass_matrix()
        self.M_A = params.added_mass_matrix()
        self.M = self.M_RB + self.M_A
        self.M_inv = np.linalg.inv(self.M)
        self.D_L = params.linear_damping_matrix()
        self.d_quadratic = params.quadratic_damping()
        for arr in (self.M, self.M_inv, self.D_L, self.d_quadratic):
            arr.setflags(write=False)
        self.is_diagonal = params.is_diagonal
        self._coefficients = _sparse_coefficients(self.M, self.M_inv, self.D_L, self.d_quadratic)

    # -- matrices (for tests, diagnostics and readers) ----------------------------------

    def coriolis_matrix(self, nu) -> np.ndarray:
        """C(nu) = C_RB(nu) + C_A(nu), Munk moments kept (Fossen 2011, Thm 3.2)."""
        return coriolis_from_mass(self.M_RB, nu) + coriolis_from_mass(self.M_A, nu)

    def damping_matrix(self, nu) -> np.ndarray:
        """D(nu) = D_L + diag(d_i |nu_i|)."""
        return self.D_L + np.diag(self.d_quadratic * np.abs(np.asarray(nu, dtype=float)))

    @staticmethod
    def restoring_forces(eta) -> np.ndarray:
        """g(eta) = 0: neutrally buoyant with CB = CG, no restoring force or moment."""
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

    def acceleration(self, nu, tau_a) -> list[float]:
        """nu_dot = M^-1 (tau + f(nu)), with tau = [X, 0, 0, 0, M, N] from ``tau_a = (X, M, N)``."""
        f0, f1, f2, f3, f4, f5 = self.hydrodynamic_forces(nu)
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
            raise NonFiniteError(
                f"state derivative is not finite for state {list(x)} and input tau_a={list(tau_a)}"
            )
        return out

    def derivative(self, x, tau_a) -> np.ndarray:
        """x_dot for the 12-state x = [eta, nu] under the actuated input tau_a = (X, M, N)."""
        return np.array(self.derivative_list([float(xi) for xi in x], [float(t) for t in tau_a]))


#: (row, column) of the entries of M, M^-1 and D_L that the hot path reads, in its order.
_BLOCK_ENTRIES = ((0, 0), (1, 1), (1, 5), (2, 2), (2, 4), (3, 3), (4, 2), (4, 4), (5, 1), (5, 5))


def _sparse_coefficients(M, M_inv, D_L, d_quadratic) -> tuple[float, ...]:
    """The block entries of M and D_L, the quadratic coefficients, and the block entries of M^-1,
    as one flat tuple of floats; checks that nothing lies outside the blocks."""
    mask = np.zeros((6, 6), dtype=bool)
    for i, j in _BLOCK_ENTRIES:
        mask[i, j] = True
    for name, A in (("M", M), ("M^-1", M_inv), ("D_L", D_L)):
        if np.any(A[~mask] != 0.0):
            raise ValueError(f"{name} has entries outside the (u), (p), (v, r), (w, q) blocks")
    pick = lambda A: tuple(float(A[i, j]) for i, j in _BLOCK_ENTRIES)  # noqa: E731
    return pick(M) + pick(D_L) + tuple(float(x) for x in d_quadratic) + pick(M_inv)

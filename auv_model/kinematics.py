"""Kinematics (Fossen 2011, Section 2.2; paper Eq. 1-2): eta_dot = J(eta) nu.

zyx Euler angles Theta = (phi, theta, psi); R = R_z(psi) R_y(theta) R_x(phi).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .errors import SingularityError

if TYPE_CHECKING:
    import numpy as np

#: |cos(theta)| below this is treated as the theta = +-90 deg singularity of T_Theta.
COS_THETA_MIN = 1e-6


def rotation_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """R_b^n(Theta): body-fixed to NED linear velocity (MSS ``Rzyx``)."""
    import numpy as np  # deferred: the list-based hot path (the FMUs' runtime) runs without numpy

    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
            [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
            [-sth, cth * sphi, cth * cphi],
        ]
    )


def check_theta(theta: float) -> float:
    """cos(theta), after checking that theta is away from +-90 deg; raises :class:`SingularityError`."""
    cth = math.cos(theta)
    if abs(cth) < COS_THETA_MIN:
        raise SingularityError(
            f"pitch angle theta = {math.degrees(theta):.6g} deg is at the +-90 deg singularity of the "
            "zyx Euler-angle kinematics (T_Theta is undefined there)"
        )
    return cth


def attitude_transform(phi: float, theta: float) -> np.ndarray:
    """T_Theta(Theta): body angular rates to Euler-angle rates (MSS ``Tzyx``); singular at theta = +-90 deg."""
    import numpy as np

    cth = check_theta(theta)
    cphi, sphi = math.cos(phi), math.sin(phi)
    tth = math.sin(theta) / cth
    return np.array(
        [
            [1.0, sphi * tth, cphi * tth],
            [0.0, cphi, -sphi],
            [0.0, sphi / cth, cphi / cth],
        ]
    )


def kinematics_matrix(eta) -> np.ndarray:
    """J(eta) = blkdiag(R_b^n, T_Theta), 6 x 6."""
    import numpy as np

    J = np.zeros((6, 6))
    J[:3, :3] = rotation_matrix(eta[3], eta[4], eta[5])
    J[3:, 3:] = attitude_transform(eta[3], eta[4])
    return J


def ned_to_body(phi: float, theta: float, psi: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """R(Theta)^T [x, y, z]: a NED vector in the body frame (the transpose of the rotation of
    :func:`eta_dot`: R_z(psi)^T first, then R_y(theta)^T, then R_x(phi)^T)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    x1 = cpsi * x + spsi * y
    y1 = cpsi * y - spsi * x
    x2 = cth * x1 - sth * z
    z2 = sth * x1 + cth * z
    return (x2, cphi * y1 + sphi * z2, cphi * z2 - sphi * y1)


def body_to_ned(phi: float, theta: float, psi: float, u: float, v: float, w: float) -> tuple[float, float, float]:
    """R(Theta) [u, v, w]: a body-frame vector in NED (the linear part of :func:`eta_dot`)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    v1 = cphi * v - sphi * w
    w1 = sphi * v + cphi * w
    u2 = cth * u + sth * w1
    return (cpsi * u2 - spsi * v1, spsi * u2 + cpsi * v1, -sth * u + cth * w1)


def eta_dot(eta, nu, to_body=None) -> tuple[float, ...]:
    """J(eta) nu as six floats, without building J (the form used in the hot path); with
    ``to_body`` = (a, b), two NED vectors, also R(Theta)^T a and R(Theta)^T b (the operations of
    :func:`ned_to_body`), 12 floats in all, with the trigonometric functions taken once."""
    phi, theta, psi = eta[3], eta[4], eta[5]
    u, v, w, p, q, r = nu
    cth = check_theta(theta)
    cphi, sphi = math.cos(phi), math.sin(phi)
    sth = math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    # R [u, v, w]: the body velocity rotated by R_x(phi), then R_y(theta), then R_z(psi)
    v1 = cphi * v - sphi * w
    w1 = sphi * v + cphi * w
    u2 = cth * u + sth * w1
    w2 = -sth * u + cth * w1
    qr = sphi * q + cphi * r
    out = (
        cpsi * u2 - spsi * v1,
        spsi * u2 + cpsi * v1,
        w2,
        p + qr * sth / cth,
        cphi * q - sphi * r,
        qr / cth,
    )
    if to_body is None:
        return out
    (x, y, z), (xa, ya, za) = to_body
    x1, y1 = cpsi * x + spsi * y, cpsi * y - spsi * x
    x2, z2 = cth * x1 - sth * z, sth * x1 + cth * z
    xa1, ya1 = cpsi * xa + spsi * ya, cpsi * ya - spsi * xa
    xa2, za2 = cth * xa1 - sth * za, sth * xa1 + cth * za
    return out + (x2, cphi * y1 + sphi * z2, cphi * z2 - sphi * y1, xa2, cphi * ya1 + sphi * za2, cphi * za2 - sphi * ya1)

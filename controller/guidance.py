"""Step 0, kinematic guidance (docs/control.md): position error -> (u_d, theta_d, psi_d).

xi = p_d_dot - K sigma(e) is the inertial velocity that makes e_dot = -K e. The closed form
solves R(phi, theta_d, psi_d) [u_d, v, w] = xi for the commanded surge u_d and the two
angles, using the measured sway and heave, then applies the floors, the pitch clip and the
angle wrapping.
"""

from __future__ import annotations

import math
from typing import NamedTuple

TWO_PI = 2.0 * math.pi


def wrap(angle: float) -> float:
    """angle wrapped to (-pi, pi] (returned unchanged when already inside)."""
    if -math.pi < angle <= math.pi:
        return angle
    a = math.fmod(angle + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


class GuidanceCommand(NamedTuple):
    u_d: float      # desired surge speed, m/s (>= u_min)
    theta_d: float  # desired pitch, rad (clipped to +-theta_max)
    psi_d: float    # desired yaw, rad, wrapped to (-pi, pi]
    xi: tuple[float, float, float]  # desired inertial velocity, m/s
    e: tuple[float, float, float]   # position error p - p_d, m
    heading_defined: bool           # False when the horizontal command is below h_min (psi_d held)


def guidance(
    p, p_d, p_d_dot, phi: float, v: float, w: float, *,
    K, u_min: float, h_min: float, theta_max: float, e_sat: float | None, psi_hold: float,
) -> GuidanceCommand:
    """The closed-form guidance with its floors, pitch clip and heading hold.

    ``e_sat`` None means no error saturation. ``psi_hold`` is returned as psi_d when the
    horizontal part of xi is below ``h_min`` (a near-vertical command has no heading).
    """
    ex, ey, ez = p[0] - p_d[0], p[1] - p_d[1], p[2] - p_d[2]
    if e_sat is None:
        sx, sy, sz = ex, ey, ez
    else:
        sx, sy, sz = (e_sat * math.tanh(ex / e_sat), e_sat * math.tanh(ey / e_sat), e_sat * math.tanh(ez / e_sat))
    xi_x = p_d_dot[0] - K[0] * sx
    xi_y = p_d_dot[1] - K[1] * sy
    xi_z = p_d_dot[2] - K[2] * sz
    cphi, sphi = math.cos(phi), math.sin(phi)
    v1 = cphi * v - sphi * w  # roll-free sway v'
    w1 = sphi * v + cphi * w  # roll-free heave w'
    rho2 = xi_x * xi_x + xi_y * xi_y
    h = math.sqrt(max(rho2 - v1 * v1, h_min * h_min))
    heading_defined = rho2 >= h_min * h_min
    if heading_defined:
        psi_d = wrap(math.atan2(xi_y, xi_x) - math.atan2(v1, h))
    else:
        psi_d = wrap(psi_hold)
    u_d = math.sqrt(max(h * h + xi_z * xi_z - w1 * w1, 0.0))
    if u_d < u_min:
        u_d = u_min
    theta_d = math.atan2(w1, u_d) - math.atan2(xi_z, h)
    if theta_d > theta_max:
        theta_d = theta_max
    elif theta_d < -theta_max:
        theta_d = -theta_max
    return GuidanceCommand(u_d, theta_d, psi_d, (xi_x, xi_y, xi_z), (ex, ey, ez), heading_defined)

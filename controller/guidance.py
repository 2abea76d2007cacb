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


def command_rates(
    command: GuidanceCommand, p_d_ddot, a_c, phi: float, phi_dot: float, v: float, w: float,
    v_dot: float, w_dot: float, *, K, u_min: float, h_min: float, theta_max: float, e_sat: float | None,
) -> tuple[float, float, float]:
    """(u_d_dot, theta_d_dot, psi_d_dot): the time derivative of :func:`guidance`'s command
    along the motion the guidance asks for, in closed form (docs/control.md, "Feed-forward of
    the command rates").

    xi = p_d_dot - K sigma(e) - v_c, so xi_dot = p_d_ddot - K sigma'(e) e_dot - a_c, with the
    position error moving as the guidance makes it move, e_dot = -K sigma(e) (the kinematic
    loop the backstepping steps make the vehicle fly), ``a_c`` the current's rate (zeros in
    still water) and sigma' = 1 - tanh^2(e / e_sat) with error saturation (1 without). The
    roll-free sway and heave move with ``v_dot``, ``w_dot`` (the model's) and the roll rate
    ``phi_dot``. A command held at a floor or a clip has the rate 0, and so has the heading where
    it is not defined (below h_min).
    """
    xi_x, xi_y, xi_z = command.xi
    rates = []
    for i in range(3):
        slope = 1.0
        if e_sat is not None:
            t = math.tanh(command.e[i] / e_sat)
            slope = 1.0 - t * t
        sigma = command.e[i] if e_sat is None else e_sat * math.tanh(command.e[i] / e_sat)
        rates.append(p_d_ddot[i] + K[i] * slope * K[i] * sigma - a_c[i])
    dx, dy, dz = rates
    cphi, sphi = math.cos(phi), math.sin(phi)
    v1, w1 = cphi * v - sphi * w, sphi * v + cphi * w
    v1_dot = cphi * v_dot - sphi * w_dot - phi_dot * w1
    w1_dot = sphi * v_dot + cphi * w_dot + phi_dot * v1
    rho2 = xi_x * xi_x + xi_y * xi_y
    h2 = rho2 - v1 * v1
    if h2 > h_min * h_min:
        h = math.sqrt(h2)
        h_dot = (xi_x * dx + xi_y * dy - v1 * v1_dot) / h
    else:
        h, h_dot = h_min, 0.0
    psi_dot = 0.0
    if command.heading_defined:
        psi_dot = (xi_x * dy - xi_y * dx) / rho2 - (h * v1_dot - v1 * h_dot) / (h * h + v1 * v1)
    u_d = command.u_d
    u_dot = (h * h_dot + xi_z * dz - w1 * w1_dot) / u_d if u_d > u_min else 0.0
    theta_dot = 0.0
    if -theta_max < command.theta_d < theta_max:
        theta_dot = ((u_d * w1_dot - w1 * u_dot) / (u_d * u_d + w1 * w1)
                     - (h * dz - xi_z * h_dot) / (xi_z * xi_z + h * h))
    return u_dot, theta_dot, psi_dot

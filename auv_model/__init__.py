"""auv_model: the 6-DOF underactuated AUV of the paper (pure Python; knows nothing of FMI).

The hot path (state derivative, RK4 steps, parameter checks) computes with plain floats and
needs nothing beyond the standard library: that is what the FMUs run. The functions and
attributes that return numpy arrays (``mass_matrix``, ``AUVModel.M_inv``, ``rotation_matrix``,
``rk4_integrate``, ...) import numpy on first use.

Notation (Fossen 2011 / SNAME):

=========  ==========================================  =============
symbol     meaning                                      unit
=========  ==========================================  =============
eta        [x, y, z, phi, theta, psi]: NED position      m, rad
           of the CG and zyx Euler angles
nu         [u, v, w, p, q, r]: body-fixed linear and     m/s, rad/s
           angular velocity over ground (surge, sway,
           heave, roll, pitch, yaw)
v_c, a_c   NED velocity of the water (irrotational       m/s, m/s^2
           ocean current) and its time derivative
nu_r       nu - [R^T v_c; 0]: velocity through the       m/s, rad/s
           water, on which the hydrodynamics act
tau        [X, Y, Z, K, M, N] body forces and moments;   N, N m
           underactuated: tau = [X, 0, 0, 0, M, N]
tau_a      the actuated part (X, M, N)                   N, N m
M          M_RB + M_A, inertia incl. added mass          kg, kg m^2
C(nu)      C_RB + C_A, Coriolis-centripetal (skew)       -
D(nu)      D_L + D_NL(nu), damping                       -
J(eta)     blkdiag(R_b^n, T_Theta), kinematics            -
=========  ==========================================  =============

Frames: NED inertial frame (z down), body frame at the CG (x forward, y starboard,
z down). Euler angles zyx: R = R_z(psi) R_y(theta) R_x(phi). Indices are 0-based in code.
"""

from .current import CurrentParameters, OceanCurrent, current_table
from .errors import AUVError, InfeasibleReferenceError, NonFiniteError, ParameterError, SingularityError
from .integrators import rk4_integrate, rk4_step, substep_count
from .kinematics import attitude_transform, body_to_ned, eta_dot, kinematics_matrix, ned_to_body, rotation_matrix
from .kinetics import ACTUATED, AUVModel, coriolis_from_mass, relative_velocity, skew
from .parameters import (
    CANONICAL,
    COUPLINGS,
    LAMBDA,
    PlantSettings,
    VehicleParameters,
    parameter_names,
    parameter_table,
    settings_table,
    vehicle_variant,
)

__all__ = [
    "ACTUATED", "AUVError", "AUVModel", "CANONICAL", "COUPLINGS", "CurrentParameters", "InfeasibleReferenceError",
    "LAMBDA", "NonFiniteError", "OceanCurrent", "ParameterError", "PlantSettings", "SingularityError",
    "VehicleParameters", "attitude_transform", "body_to_ned", "coriolis_from_mass", "current_table", "eta_dot",
    "kinematics_matrix", "ned_to_body", "parameter_names", "parameter_table", "relative_velocity",
    "rk4_integrate", "rk4_step", "rotation_matrix", "settings_table", "skew", "substep_count",
    "vehicle_variant",
]

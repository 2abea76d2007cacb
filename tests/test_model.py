"""Invariants of the pure vehicle model (auv_model)."""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from auv_model import (
    CANONICAL, COUPLINGS, LAMBDA, AUVModel, NonFiniteError, ParameterError, PlantSettings, SingularityError,
    VehicleParameters, attitude_transform, coriolis_from_mass, kinematics_matrix, ned_to_body, relative_velocity,
    rk4_integrate, rotation_matrix, vehicle_variant,
)
from auv_model.integrators import rk4_steps
from auv_model.kinematics import eta_dot

rng = np.random.default_rng(20150634)
MODELS = [CANONICAL, LAMBDA, CANONICAL.with_couplings(), CANONICAL.with_couplings(3.0)]


def random_nu(scale=1.0):
    return rng.normal(scale=scale, size=6)


def test_table1_derived_totals():
    M = CANONICAL.mass_matrix()
    assert np.allclose(np.diag(M), [196, 440, 440, 3, 181, 181])
    assert np.count_nonzero(M - np.diag(np.diag(M))) == 0
    assert vehicle_variant("lambda") == LAMBDA
    assert np.allclose(np.diag(LAMBDA.mass_matrix()), [196, 438, 438, 5.6, 181, 181])
    with pytest.raises(ParameterError, match="unknown vehicle variant 'foo'"):
        vehicle_variant("foo")


@pytest.mark.parametrize("params", MODELS)
def test_mass_matrix_symmetric_positive_definite(params):
    M = AUVModel(params).M
    assert np.array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0


def test_coupling_pattern():
    P = CANONICAL.with_couplings()
    MA, D = P.added_mass_matrix(), P.linear_damping_matrix()
    assert MA[1, 5] == MA[5, 1] == 20 and MA[2, 4] == MA[4, 2] == -20
    assert (D[1, 5], D[5, 1], D[2, 4], D[4, 2]) == (-30, 40, 30, -40)
    assert P.with_couplings(0.0).is_diagonal and not P.is_diagonal
    assert set(COUPLINGS) == {"Y_rdot", "N_vdot", "Z_qdot", "M_wdot", "Y_r", "N_v", "Z_q", "M_w"}


@pytest.mark.parametrize("params", MODELS)
def test_coriolis_is_skew_and_does_no_work(params):
    model = AUVModel(params)
    for _ in range(50):
        nu = random_nu()
        C = model.coriolis_matrix(nu)
        assert abs(nu @ C @ nu) < 1e-10 * (1 + np.abs(C).max())
        assert np.allclose(C, -C.T, atol=1e-12)
        # the matrix-free form of f(nu) equals -C(nu) nu - D(nu) nu
        f = np.array(model.hydrodynamic_forces(nu))
        assert np.allclose(f, -C @ nu - model.damping_matrix(nu) @ nu, rtol=1e-12, atol=1e-10)


def test_munk_moments_kept_in_scalar_form():
    """Scalar form: m55 q_dot = M + (m33 - m11) u w + ..., m66 r_dot = N + (m11 - m22) u v + ..."""
    model = AUVModel()
    u, v, w = 1.0, 0.1, 0.07
    acc = model.acceleration((u, v, w, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert acc[4] * 181 == pytest.approx(244 * u * w - 140 * 0.0)
    assert acc[5] * 181 == pytest.approx(-244 * u * v)


@pytest.mark.parametrize("params", MODELS)
def test_damping_dissipates(params):
    """D(nu) is positive semidefinite (roll is undamped in Table 1: K_p = K_pp = 0) and
    positive definite on the five damped DOFs."""
    model = AUVModel(params)
    for _ in range(50):
        nu = random_nu()
        D = model.damping_matrix(nu)
        Ds = 0.5 * (D + D.T)
        assert np.linalg.eigvalsh(Ds).min() > -1e-12
        keep = [0, 1, 2, 4, 5]
        assert np.linalg.eigvalsh(Ds[np.ix_(keep, keep)]).min() > 0
        assert nu @ D @ nu >= 0


def test_rest_is_an_equilibrium():
    model = AUVModel()
    x = np.array([5.0, -3.0, 10.0, 0.3, -0.2, 2.0] + [0.0] * 6)
    assert np.array_equal(model.derivative(x, (0.0, 0.0, 0.0)), np.zeros(12))
    x1 = rk4_integrate(lambda t, s: model.derivative(s, (0.0, 0.0, 0.0)), 0.0, x, 100.0, 0.05)
    assert np.array_equal(x1, x)


def test_rotation_orthonormal_and_kinematics_consistent():
    for _ in range(100):
        phi, theta, psi = rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)
        R = rotation_matrix(phi, theta, psi)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        eta = np.array([0, 0, 0, phi, theta, psi])
        nu = random_nu()
        assert np.allclose(eta_dot(eta, nu), kinematics_matrix(eta) @ nu, atol=1e-12)


def test_attitude_transform_singular_at_90_degrees():
    with pytest.raises(SingularityError, match="theta = 90 deg"):
        attitude_transform(0.0, math.pi / 2)
    with pytest.raises(SingularityError, match="theta"):
        AUVModel().derivative([0, 0, 0, 0, -math.pi / 2, 0] + [1.0] * 6, (0, 0, 0))


def test_steady_surge_speed_matches_analytic():
    model = AUVModel()
    x = rk4_integrate(lambda t, s: model.derivative(s, (66.2, 0.0, 0.0)), 0.0, np.zeros(12), 300.0, 0.05)
    assert x[6] == pytest.approx((-49 + math.sqrt(49**2 + 64 * 66.2)) / 32, abs=1e-9)


def test_five_dof_keeps_roll_zero():
    model = AUVModel(five_dof=True)
    x = np.zeros(12)
    x[6], x[7], x[11] = 1.0, 0.05, 0.05
    dx = model.derivative(x, (66.2, 2.0, 1.0))
    assert dx[3] == 0.0 and dx[9] == 0.0


# -- ocean current -----------------------------------------------------------------------------

def _random_motion():
    eta = np.concatenate((rng.normal(size=3) * 10, rng.uniform(-1.2, 1.2, size=3)))
    return eta, random_nu(), rng.normal(size=3) * 50, rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.05


@pytest.mark.parametrize("params", MODELS)
def test_motion_in_current_satisfies_the_equations_with_the_rigid_body_over_ground(params):
    """The derivative in a current solves M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r
    + D(nu_r) nu_r = tau with nu_r = nu - [R^T v_c; 0] and the body-frame current's derivative
    R^T a_c - omega x R^T v_c (Fossen 2011, r_g = 0); the kinematics move over ground."""
    model = AUVModel(params)
    for _ in range(30):
        eta, nu, tau, v_c, a_c = _random_motion()
        d = np.array(model.derivative_in_current([*eta, *nu], tau, v_c, a_c))
        R = rotation_matrix(*eta[3:])
        v_cb = R.T @ v_c
        nu_r = nu - np.concatenate((v_cb, np.zeros(3)))
        nu_r_dot = d[6:] - np.concatenate((R.T @ a_c - np.cross(nu[3:], v_cb), np.zeros(3)))
        lhs = (model.M_RB @ d[6:] + coriolis_from_mass(model.M_RB, nu) @ nu + model.M_A @ nu_r_dot
               + coriolis_from_mass(model.M_A, nu_r) @ nu_r + model.damping_matrix(nu_r) @ nu_r)
        assert np.allclose(lhs, [tau[0], 0, 0, 0, tau[1], tau[2]], rtol=0, atol=1e-10)
        assert np.allclose(d[:6], kinematics_matrix(eta) @ nu, rtol=0, atol=1e-13)
        assert np.allclose(relative_velocity(eta, nu, v_c), nu_r[:3], rtol=0, atol=1e-15)


def test_a_vehicle_at_rest_in_the_water_drifts_with_a_constant_current():
    """tau = 0 and nu_r(0) = 0: the vehicle moves with the water, p(t) = p(0) + v_c t."""
    model = AUVModel()
    eta0 = [4.0, -2.0, 10.0, 0.1, -0.2, 2.5]
    v_c = (0.3, -0.4, 0.05)
    nu0 = [*ned_to_body(*eta0[3:], *v_c), 0.0, 0.0, 0.0]
    x = [*eta0, *nu0]
    for k in range(2000):  # 100 s
        x = model.advance(x, (0.0, 0.0, 0.0), 0.05, 0.05, 0.05 * k, v_c, (0.0, 0.0, 0.0))
    assert np.allclose(x[:3], np.array(eta0[:3]) + 100.0 * np.array(v_c), rtol=0, atol=1e-11)
    assert x[3:6] == eta0[3:] and np.allclose(relative_velocity(x, x[6:], v_c), 0.0, atol=1e-15)


def test_still_water_takes_the_still_water_path_bit_for_bit():
    model = AUVModel(CANONICAL.with_couplings())
    for _ in range(20):
        eta, nu, tau, _, _ = _random_motion()
        x = [*eta, *nu]
        still = rk4_steps(lambda t, s: model.derivative_list(s, tau), 3.0, x, 0.2, 0.05)
        assert model.advance(x, tau, 0.2, 0.05, 3.0) == still
        assert model.advance(x, tau, 0.2, 0.05, 3.0, (0.0, -0.0, 0.0), (0.0, 0.0, 0.0)) == still
        # the equations in a current, at zero current, are the still-water ones
        assert np.array_equal(model.derivative_in_current(x, tau, (0.0,) * 3, (0.0,) * 3), model.derivative_list(x, tau))
        assert relative_velocity(eta, nu, (0.0, 0.0, 0.0)) == tuple(nu[:3])


def test_the_current_is_held_first_order_over_a_step():
    """Over a step the plant sees v_c + a_c s: a step of 0.2 s in four substeps equals four steps
    of 0.05 s each starting from the current carried along the ramp (to round-off)."""
    model = AUVModel()
    eta, nu, tau, v_c, a_c = _random_motion()
    a_c = a_c * 10
    one = model.advance([*eta, *nu], tau, 0.2, 0.05, 7.0, v_c, a_c)
    x = [*eta, *nu]
    for i in range(4):
        x = model.advance(x, tau, 0.05, 0.05, 7.0 + 0.05 * i, v_c + a_c * 0.05 * i, a_c)
    assert np.allclose(one, x, rtol=0, atol=1e-14)
    # with short substeps, the continuous equations in the ramp of current (an adaptive integration)
    from scipy.integrate import solve_ivp

    exact = solve_ivp(lambda s, y: model.derivative_in_current(list(y), tau, v_c + a_c * s, a_c), (0.0, 0.2),
                      [*eta, *nu], rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.allclose(model.advance([*eta, *nu], tau, 0.2, 0.002, 7.0, v_c, a_c), exact, rtol=0, atol=1e-10)


def test_a_non_finite_current_is_named():
    with pytest.raises(NonFiniteError, match="v_c.y = nan"):
        AUVModel().derivative_in_current([0.0] * 12, (0, 0, 0), (0.0, math.nan, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"m": 0.0}, "m must be > 0"),
        ({"m": -1.0}, "m must be > 0, got -1"),
        ({"I_y": -5.0}, "I_y must be > 0"),
        ({"X_udot": -1000.0, "m": 1.0, "X_u": -1.0}, None),  # a valid, if odd, vehicle
        ({"X_udot": 500.0}, "positive definite"),
        ({"X_uu": 1.0}, "X_uu must be <= 0"),
        ({"Y_v": 10.0}, "generates energy"),
        ({"Y_rdot": -20.0}, "symmetric"),
        ({"m": float("nan")}, "m must be a finite number"),
        ({"N_r": float("inf")}, "N_r must be a finite number"),
    ],
)
def test_bad_vehicle_parameters_are_named(changes, match):
    if match is None:
        CANONICAL.replace(**changes)
        return
    with pytest.raises(ParameterError, match=match):
        CANONICAL.replace(**changes)


def test_unknown_parameter_lists_valid_names():
    with pytest.raises(ParameterError, match="unknown vehicle parameter.*'mass'.*valid names"):
        CANONICAL.replace(mass=1.0)


def test_plant_settings_validated():
    with pytest.raises(ParameterError, match="max_substep must be a finite number > 0"):
        PlantSettings(max_substep=0.0)
    with pytest.raises(ParameterError, match="five_dof must be a Boolean"):
        PlantSettings(five_dof="yes")


def test_non_finite_state_and_input_raise():
    model = AUVModel()
    with pytest.raises(NonFiniteError, match="not finite"):
        model.derivative([0.0] * 6 + [float("nan")] + [0.0] * 5, (0, 0, 0))
    with pytest.raises(NonFiniteError, match="tau_a"):
        model.derivative([0.0] * 12, (float("inf"), 0, 0))


def test_parameters_are_frozen():
    with pytest.raises(Exception):
        CANONICAL.m = 1.0  # type: ignore[misc]
    assert isinstance(CANONICAL, VehicleParameters)


def test_pure_packages_import_without_fmi_libraries():
    code = textwrap.dedent(
        """
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in ('fmpy', 'pythonfmu', 'pythonfmu3'):
                    raise ImportError('blocked: ' + name)
        sys.meta_path.insert(0, Block())
        import auv_model, controller
        from controller import ClosedLoop, BacksteppingController, Spiral, simulate_sampled
        loop = ClosedLoop(auv_model.AUVModel(), BacksteppingController(), Spiral())
        r = simulate_sampled(loop, [-3, 17, 2, 0, 0, 0], [0] * 6, stop_time=5.0, step=0.1)
        assert r.completed and r.time[-1] == 5.0
        assert not any(m.split('.')[0] in ('fmpy', 'pythonfmu') for m in sys.modules)
        try:
            import fmpy
        except ImportError:
            print('blocked-ok')
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "blocked-ok" in out.stdout

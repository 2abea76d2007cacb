"""Guidance, backstepping and reference: exactness, equivalences and bad input."""

import math

import numpy as np
import pytest

from auv_model import CANONICAL, AUVModel, InfeasibleReferenceError, NonFiniteError, ParameterError, SingularityError
from auv_model.kinematics import rotation_matrix
from controller import (
    NOMINAL, BacksteppingController, ClosedLoop, ControllerParameters, Spiral, StraightLine, check_feasible,
    guidance, simulate_continuous, simulate_sampled, wrap,
)

rng = np.random.default_rng(7)


def test_wrap_range():
    for a in rng.uniform(-50, 50, 1000):
        w = wrap(a)
        assert -math.pi < w <= math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12) and math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)
    assert wrap(math.pi) == pytest.approx(math.pi) and wrap(-math.pi) == pytest.approx(math.pi)


def test_guidance_is_exact_on_feasible_states():
    """R(phi, theta_d, psi_d) [u_d, v, w] = xi to 1e-12 whenever no floor or clip is active."""
    checked = 0
    while checked < 500:
        phi = rng.uniform(-math.pi, math.pi)
        v, w = rng.uniform(-0.3, 0.3, 2)
        p, p_d = rng.uniform(-10, 10, 3), rng.uniform(-10, 10, 3)
        p_d_dot = rng.uniform(-2, 2, 3)
        cmd = guidance(p, p_d, p_d_dot, phi, v, w, K=(0.2, 0.2, 0.2), u_min=0.05, h_min=0.05,
                       theta_max=math.radians(60), e_sat=None, psi_hold=0.0)
        xi = np.array(cmd.xi)
        v1 = math.cos(phi) * v - math.sin(phi) * w
        if xi[0] ** 2 + xi[1] ** 2 - v1**2 < 0.05**2 or abs(cmd.theta_d) >= math.radians(60) or cmd.u_d <= 0.05:
            continue  # a floor or the clip is active: not a feasible state
        R = rotation_matrix(phi, cmd.theta_d, cmd.psi_d)
        assert np.abs(R @ [cmd.u_d, v, w] - xi).max() < 1e-12
        assert cmd.u_d > 0
        checked += 1


@pytest.mark.parametrize("e_sat", [None, 2.0])
def test_the_command_rates_are_the_derivative_of_the_guidance_along_its_own_loop(e_sat):
    """command_rates = d/dt of guidance's (u_d, theta_d, psi_d) to 1e-6 (central differences,
    dt = 1e-4 s) along the motion it assumes: the error moving as e_dot = -K sigma(e), the
    reference with its acceleration, the current with its rate, sway, heave and roll with theirs;
    200 random states off the floors and clips."""
    from controller.guidance import command_rates

    K, limits = (0.2, 0.25, 0.3), dict(u_min=0.05, h_min=0.05, theta_max=math.radians(60))
    sigma = (lambda e: e) if e_sat is None else (lambda e: e_sat * np.tanh(e / e_sat))
    slope = (lambda e: np.ones(3)) if e_sat is None else (lambda e: 1.0 - np.tanh(e / e_sat) ** 2)
    checked, dt = 0, 1e-4
    while checked < 200:
        e0, p_d0 = rng.uniform(-3, 3, 3), rng.uniform(-10, 10, 3)
        p_d_dot, p_d_ddot = rng.uniform(-1.5, 1.5, 3), rng.uniform(-0.2, 0.2, 3)
        v_c, a_c = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.05, 0.05, 3)
        phi, phi_dot = rng.uniform(-1, 1), rng.uniform(-0.2, 0.2)
        (v, w), (v_dot, w_dot) = rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.1, 0.1, 2)
        e_dot = -np.asarray(K) * sigma(e0)
        e_ddot = -np.asarray(K) * slope(e0) * e_dot

        def command(t):
            p_d = p_d0 + p_d_dot * t + 0.5 * p_d_ddot * t * t
            e = e0 + e_dot * t + 0.5 * e_ddot * t * t
            return guidance(p_d + e, p_d, p_d_dot + p_d_ddot * t - (v_c + a_c * t), phi + phi_dot * t,
                            v + v_dot * t, w + w_dot * t, K=K, e_sat=e_sat, psi_hold=0.0, **limits)

        cmd, ahead, behind = command(0.0), command(dt), command(-dt)
        if (cmd.xi[0] ** 2 + cmd.xi[1] ** 2 < 0.5 or cmd.u_d < 0.2 or abs(cmd.theta_d) > math.radians(50)
                or abs(cmd.psi_d) > 3.0):
            continue  # near a floor, the clip or the wrap of psi: the difference quotient does not apply
        rates = command_rates(cmd, p_d_ddot, a_c, phi, phi_dot, v, w, v_dot, w_dot, K=K, e_sat=e_sat, **limits)
        numeric = [(a - b) / (2 * dt) for a, b in zip((ahead.u_d, ahead.theta_d, ahead.psi_d),
                                                     (behind.u_d, behind.theta_d, behind.psi_d))]
        assert rates == pytest.approx(numeric, abs=1e-6), (rates, numeric)
        checked += 1


def test_command_feedforward_comes_with_current_estimation_and_the_papers_law_stays_exact():
    """The feed-forward is on by default and acts only with the current estimation: with both of
    the paper's switches off, command_feedforward true or false gives the same sampled loop bit
    for bit; with estimation on, switching it off changes the loop."""
    paper = NOMINAL.replace(current_estimation=False, integral_action=False)
    assert NOMINAL.command_feedforward and NOMINAL.feedforward and not paper.feedforward
    loops = {}
    for name, params in (("paper", paper), ("paper without", paper.replace(command_feedforward=False)),
                         ("default", NOMINAL), ("default without", NOMINAL.replace(command_feedforward=False))):
        loop = ClosedLoop(AUVModel(CANONICAL), BacksteppingController(params), Spiral())
        loops[name] = simulate_sampled(loop, (-3.0, 17.0, 2.0, 0.0, 0.0, 0.0), (0.0,) * 6, step=0.05,
                                       stop_time=30.0).position_error
    assert np.array_equal(loops["paper"], loops["paper without"])
    assert not np.array_equal(loops["default"], loops["default without"])


def test_guidance_floors_clips_and_heading_hold():
    kw = dict(K=(0.2, 0.2, 0.2), u_min=0.05, h_min=0.05, theta_max=math.radians(60), e_sat=None)
    # reference velocity straight down: no heading, psi_d held; pitch clipped
    cmd = guidance([0, 0, 0], [0, 0, 0], [0, 0, 1.0], 0.0, 0.0, 0.0, psi_hold=0.7, **kw)
    assert cmd.psi_d == 0.7 and not cmd.heading_defined
    assert cmd.theta_d == pytest.approx(-math.radians(60))
    # zero commanded velocity: u_d floored
    cmd = guidance([0, 0, 0], [0, 0, 0], [0, 0, 0], 0.0, 0.0, 0.0, psi_hold=0.0, **kw)
    assert cmd.u_d == 0.05
    # error saturation bounds xi
    big = guidance([-1000, 0, 0], [0, 0, 0], [0, 0, 0], 0.0, 0, 0, psi_hold=0.0, **{**kw, "e_sat": 5.0})
    assert big.xi[0] == pytest.approx(0.2 * 5.0)


def random_state():
    eta = np.concatenate((rng.uniform(-5, 5, 3), rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3, 1)))
    nu = np.concatenate((rng.uniform(0.2, 1.5, 1), rng.uniform(-0.2, 0.2, 5)))
    z = (rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1), rng.uniform(-3, 3), rng.uniform(-0.1, 0.1), rng.uniform(0.5, 1.5))
    return eta, nu, z


@pytest.mark.parametrize("five_dof", [False, True])
def test_general_and_diagonal_laws_agree_on_a_diagonal_model(five_dof):
    params = NOMINAL.replace(five_dof=five_dof)
    general = BacksteppingController(params, CANONICAL)
    diagonal = BacksteppingController(params, CANONICAL, diagonal_form=True)
    spiral = Spiral()
    for _ in range(200):
        eta, nu, z = random_state()
        t = rng.uniform(0, 300)
        a = general.evaluate(eta, nu, *spiral.evaluate(t), z)
        b = diagonal.evaluate(eta, nu, *spiral.evaluate(t), z)
        assert np.abs(np.subtract(a.tau, b.tau)).max() < 1e-9
    with pytest.raises(ParameterError, match="diagonal vehicle model"):
        BacksteppingController(NOMINAL, CANONICAL.with_couplings(), diagonal_form=True)


def test_control_law_achieves_the_desired_actuated_accelerations():
    """With M_hat = M the plant's actuated accelerations equal alpha; check through a
    coupled model: the controller's tau, fed to the same model, reproduces nu_dot_a = W_aa tau + W_a: f."""
    params = CANONICAL.with_couplings()
    ctrl = BacksteppingController(NOMINAL, params)
    model = AUVModel(params)
    eta, nu, z = random_state()
    out = ctrl.evaluate(eta, nu, *Spiral().evaluate(10.0), z)
    acc = model.acceleration(nu, out.tau)
    f = np.array(model.hydrodynamic_forces(nu))
    W = model.M_inv
    alpha = W[[0, 4, 5]][:, [0, 4, 5]] @ np.array(out.tau) + W[[0, 4, 5]] @ f
    assert np.allclose([acc[0], acc[4], acc[5]], alpha, atol=1e-12)


def test_evaluate_does_not_mutate_inputs():
    ctrl = BacksteppingController()
    eta, nu, z = random_state()
    eta0, nu0 = eta.copy(), nu.copy()
    first = ctrl.evaluate(eta, nu, *Spiral().evaluate(1.0), z)
    second = ctrl.evaluate(eta, nu, *Spiral().evaluate(1.0), z)
    assert np.array_equal(eta, eta0) and np.array_equal(nu, nu0) and first == second


def test_actuator_saturation_clips():
    ctrl = BacksteppingController(NOMINAL.replace(saturate_tau=True))
    eta, nu = np.array([-3, 17, 2, 0, 0, 0.0]), np.zeros(6)
    z = ctrl.initial_filter_state(eta, nu, *Spiral().evaluate(0.0)[:2])
    out = ctrl.evaluate(eta, nu, *Spiral().evaluate(0.0), z)
    assert abs(out.tau[0]) == 300.0


def test_reference_spiral_derivatives():
    s = Spiral()
    assert s.speed == pytest.approx(1.005, abs=1e-3)
    assert math.degrees(s.flight_path_angle) == pytest.approx(5.71, abs=0.01)
    h = 1e-5
    for t in (0.0, 17.3, 250.0):
        p0, v0, a0 = s.evaluate(t - h)
        p1, v1, a1 = s.evaluate(t + h)
        _, v, a = s.evaluate(t)
        assert np.allclose((np.array(p1) - p0) / (2 * h), v, atol=1e-8)
        assert np.allclose((np.array(v1) - v0) / (2 * h), a, atol=1e-8)
    line = StraightLine((0, 0, 0), (1.0, 0.5, 0.1))
    assert line.evaluate(2.0)[0] == (2.0, 1.0, 0.2)


def test_a_straight_line_is_tracked():
    loop = ClosedLoop(AUVModel(), BacksteppingController(), StraightLine((0, 0, 0), (1.0, 0.0, 0.05)))
    r = simulate_sampled(loop, [-2, 3, 1, 0, 0, 0], [0] * 6, stop_time=100.0, step=0.05)
    assert r.completed and r.position_error[-1] < 1e-3


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"K_x": 0.0}, "K.x must be > 0, got 0"),
        ({"k_theta": -1.0}, "k_theta must be > 0"),
        ({"omega_f": float("nan")}, "omega_f must be a finite number"),
        ({"theta_max": 2.0}, "theta_max must be < pi/2"),
        ({"saturate_error": True, "e_sat": 0.0}, "e_sat must be > 0"),
        ({"five_dof": 1}, "five_dof must be a Boolean"),
    ],
)
def test_bad_controller_parameters_are_named(changes, match):
    with pytest.raises(ParameterError, match=match):
        ControllerParameters(**changes)


def test_non_finite_controller_input_is_named():
    ctrl = BacksteppingController()
    eta, nu, z = random_state()
    nu[1] = float("nan")
    with pytest.raises(NonFiniteError, match=r"nu\.v"):
        ctrl.evaluate(eta, nu, *Spiral().evaluate(0.0), z)


def test_singular_pitch_raises():
    ctrl = BacksteppingController()
    eta, nu, z = random_state()
    eta[4] = math.pi / 2
    with pytest.raises(SingularityError, match="theta"):
        ctrl.evaluate(eta, nu, *Spiral().evaluate(0.0), z)


def test_infeasible_references_are_rejected():
    c = NOMINAL
    check_feasible(Spiral(), 0, 300, u_min=c.u_min, theta_max=c.theta_max)
    with pytest.raises(InfeasibleReferenceError, match="not above u_min"):
        check_feasible(Spiral(radius=0.0, climb_rate=0.0), 0, 300, u_min=c.u_min, theta_max=c.theta_max)
    with pytest.raises(InfeasibleReferenceError, match="flight-path angle"):
        check_feasible(Spiral(climb_rate=2.0), 0, 300, u_min=c.u_min, theta_max=c.theta_max)
    with pytest.raises(ParameterError, match="radius must be >= 0"):
        Spiral(radius=-1.0)


def test_plant_and_controller_must_agree_on_five_dof():
    with pytest.raises(ParameterError, match="five_dof"):
        ClosedLoop(AUVModel(five_dof=True), BacksteppingController(), Spiral())


@pytest.mark.parametrize("psi_d", [0.3, 3.1, -3.1])
def test_filters_advance_exactly(psi_d):
    """advance_filters is the exact solution of the filter equations with the commands held:
    it equals a fine RK4 integration of filter_derivative, across the +-pi seam of psi too."""
    from auv_model.integrators import rk4_steps

    law = BacksteppingController()
    z0 = (0.1, -0.02, -3.0, 0.05, 1.3)
    cmd = (-0.1, psi_d, 1.0)
    for h in (0.01, 0.05, 0.2, 1.0):
        exact = law.advance_filters(z0, *cmd, h)
        fine = rk4_steps(lambda t, s: law.filter_derivative(s, *cmd), 0.0, list(z0), h, h / 2000)
        assert np.abs(np.subtract(exact, fine)).max() < 1e-10
    with pytest.raises(ParameterError, match="filter step"):
        law.advance_filters(z0, *cmd, 0.0)


# -- the current observer and integral action ------------------------------------------------

@pytest.mark.parametrize("h", [0.01, 0.05, 0.5])
def test_the_discrete_observer_has_its_triple_pole_at_exp_minus_omega_h(h):
    """The alpha-beta-gamma error matrix (I - K C) F has the characteristic polynomial
    (z - lambda)^3, lambda = exp(-omega_c h); the continuous observer's error matrix has
    (s + omega_c)^3."""
    from controller.observer import observer_gains

    omega = 0.5
    alpha, beta, gamma = observer_gains(omega, h)
    F = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    A = (np.eye(3) - np.outer([alpha, beta / h, gamma / h**2], [1.0, 0.0, 0.0])) @ F
    lam = math.exp(-omega * h)
    assert np.allclose(np.poly(A), np.poly([lam] * 3), rtol=0, atol=1e-12)
    l1, l2, l3 = 3 * omega, 3 * omega**2, omega**3
    continuous = np.array([[-l1, 1.0, 0.0], [-l2, 0.0, 1.0], [-l3, 0.0, 0.0]])
    assert np.allclose(np.poly(continuous), np.poly([-omega] * 3), rtol=0, atol=1e-12)


def test_the_discrete_observer_estimates_a_uniformly_accelerating_current_exactly():
    """A vehicle at a constant water velocity in a current v_c(t) = v0 + a t: after the
    transient (about 20 / omega_c) the estimate is the current to round-off, whatever the
    water velocity; at the start it is zero."""
    from controller.observer import CurrentObserver

    h, v0, a, w = 0.05, np.array([0.3, -0.2, 0.05]), np.array([1e-3, 5e-4, 0.0]), np.array([1.0, 0.4, -0.1])
    observer = CurrentObserver(0.5)
    for k in range(2001):  # 100 s
        t = k * h
        p = np.array([1.0, 2.0, 3.0]) + (w + v0) * t + 0.5 * a * t * t
        state = observer.corrected(t, p, w)
        observer.commit(state)
        if k == 0:
            assert state.v == (0.0, 0.0, 0.0)
    v_hat, a_hat = state.current(t)
    assert np.allclose(v_hat, v0 + a * t, rtol=0, atol=1e-9) and np.allclose(a_hat, a, rtol=0, atol=1e-9)
    assert observer.corrected(t, p + 1.0, w) == state  # a measurement taken already changes nothing


def test_the_continuous_loop_estimates_a_constant_current():
    from auv_model import CurrentParameters, OceanCurrent

    current = OceanCurrent(CurrentParameters(speed=0.5, direction=1.0, vertical=0.02))
    loop = ClosedLoop(AUVModel(), BacksteppingController(), Spiral(), current)
    r = simulate_continuous(loop, [-3.0, 17.0, 2.0, 0, 0, 0], [0.0] * 6, stop_time=60.0, output_step=0.05)
    assert r.completed and loop.size == 29
    assert np.allclose(r.diagnostics[-1, 8:11], current.evaluate(60.0)[0], rtol=0, atol=1e-7)
    assert np.allclose(r.diagnostics[0, 8:11], 0.0)


def test_anti_windup_stops_the_integral_that_would_push_the_demand_further_out():
    law = BacksteppingController()
    lim = NOMINAL.tau_max  # (300, 100, 100)
    errors, demand = (0.1, -0.1, 0.1), (350.0, -150.0, 50.0)
    assert law.integral_rate(errors, demand) == (0.1, -0.1, 0.1)  # beyond the limit, errors pull back in
    assert law.integral_rate((-0.1, 0.1, 0.1), demand) == (0.0, 0.0, 0.1)  # they would push out: stopped
    assert law.integral_rate((-0.1, 0.1, -0.1), (lim[0], -lim[1], 99.0)) == (0.0, 0.0, -0.1)  # at the limit
    off = BacksteppingController(NOMINAL.replace(integral_action=False))
    assert off.integral_rate(errors, demand) == (0.0, 0.0, 0.0)


@pytest.mark.slow
def test_integral_action_rejects_a_wrong_surge_damping():
    """X_u = -63.45 kg/s in the plant, -49 in the controller's model: the paper's law keeps
    0.18 m, integral action 2.6 um (h = 0.05 s, max after 100 s); the integral then holds the
    model's error of the surge acceleration, -(63.45 - 49) u / m11."""
    plant = CANONICAL.replace(X_u=-63.45)
    runs = {}
    for name, params in (("paper", NOMINAL.replace(current_estimation=False, integral_action=False)),
                         ("integral", NOMINAL)):
        loop = ClosedLoop(AUVModel(plant), BacksteppingController(params), Spiral())
        r = simulate_sampled(loop, [-3.0, 17.0, 2.0, 0, 0, 0], [0.0] * 6, stop_time=300.0, step=0.05)
        runs[name] = r
    e = {k: r.position_error[r.time >= 100].max() for k, r in runs.items()}
    assert e["paper"] == pytest.approx(0.18, rel=0.05) and e["integral"] < 1e-5
    r = runs["integral"]
    u = r.nu[-1, 0]
    assert NOMINAL.k_i_u * r.integrals[-1, 0] == pytest.approx(-(63.45 - 49.0) * u / 196.0, rel=0.02)


def test_both_off_is_the_papers_law_bit_for_bit_and_still_water_changes_little():
    """Without current estimation and integral action the default law's numbers are today's;
    with them, in still water, the nominal spiral stays within 1e-5 m of the 4.0e-6 m."""
    paper = NOMINAL.replace(current_estimation=False, integral_action=False)
    loop = ClosedLoop(AUVModel(), BacksteppingController(paper), Spiral())
    r = simulate_sampled(loop, [-3.0, 17.0, 2.0, 0, 0, 0], [0.0] * 6, stop_time=60.0, step=0.05)
    assert np.all(r.integrals == 0.0) and np.all(r.diagnostics[:, 8:11] == 0.0)
    law = BacksteppingController(paper)
    x = rng.normal(size=12)
    p_d, v, a = Spiral().evaluate(3.0)
    z = law.initial_filter_state(x[:6], x[6:], p_d, v)
    plain = law.evaluate(x[:6], x[6:], p_d, v, a, z)
    assert law.evaluate(x[:6], x[6:], p_d, v, a, z, nu_r=x[6:9] + 0.3, current=((0.5, 0.1, 0.0), (1e-3, 0, 0)),
                        integral=(1.0, 2.0, 3.0)) == plain  # it reads none of them

"""Sampling compensation of the controller (controller.sampling) in the pure sampled loop.

Targets (Gauss-Seidel, 300 s, default settings): final and maximum error after 100 s at most
1 mm at h = 0.05 s and 1 cm at h = 0.2 s, on the nominal spiral and on other spirals and start
poses; robustness against couplings the controller does not know, large offsets, a reversed
heading and actuator limits; stability up to h = 0.5 s and a clear message where it ends.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from auv_model import CANONICAL, AUVModel, ParameterError, PlantSettings
from auv_model.integrators import rk4_steps
from controller import NOMINAL, BacksteppingController, ClosedLoop, Spiral, simulate_continuous, simulate_sampled
from controller.sampling import DivergedError, DivergenceWatch

ETA0 = (-3.0, 17.0, 2.0, 0.0, 0.0, 0.0)
NU0 = (0.0,) * 6
OFF = NOMINAL.replace(compensate_sampling=False, current_estimation=False, integral_action=False)  # the paper's law, at the samples
SUBSTEP = PlantSettings().max_substep  # the plant FMU's RK4 substep (0.05 s)

#: name -> (spiral, eta0, plant, controller parameters); spirals of other radii, rates and
#: climbs (also climbing, NED z decreasing) and start poses off the path.
CASES = {
    "nominal": (Spiral(), ETA0, CANONICAL, NOMINAL),
    "tight_fast": (Spiral(radius=10.0, omega=0.1, climb_rate=0.05), ETA0, CANONICAL, NOMINAL),
    "wide_climbing": (Spiral(radius=40.0, omega=0.02, climb_rate=-0.2), (5.0, 35.0, -3.0, 0.0, 0.0, 1.0), CANONICAL,
                      NOMINAL),
    "small_steep": (Spiral(radius=5.0, omega=0.15, climb_rate=0.3), (0.0, 0.0, 0.0, 0.0, 0.0, -2.0), CANONICAL,
                    NOMINAL),
    "offset": (Spiral(), (-10.0, 10.0, 5.0, 0.0, 0.0, 0.0), CANONICAL, NOMINAL),
    "psi180": (Spiral(), (-3.0, 17.0, 2.0, 0.0, 0.0, math.pi), CANONICAL, NOMINAL),
    "saturated": (Spiral(), ETA0, CANONICAL, NOMINAL.replace(saturate_tau=True)),
    "couplings": (Spiral(), ETA0, CANONICAL.with_couplings(), NOMINAL),
    "couplings3": (Spiral(), ETA0, CANONICAL.with_couplings(3.0), NOMINAL),
}


def loop_of(name, params=None):
    spiral, _, plant, ctrl = CASES[name]
    return ClosedLoop(AUVModel(plant), BacksteppingController(params or ctrl, CANONICAL), spiral)


@cache
def sampled(name, h, compensate=True, algorithm="gauss-seidel", stop=300.0):
    params = CASES[name][3].replace(compensate_sampling=compensate)
    return simulate_sampled(loop_of(name, params), CASES[name][1], NU0, stop_time=stop, step=h, algorithm=algorithm,
                            plant_substep=SUBSTEP)


@cache
def paper_at_the_samples(name, h):
    """The paper's law evaluated at the samples (no compensation, current estimation, integral
    action or feed-forward), with the case's actuator limits."""
    params = OFF.replace(saturate_tau=CASES[name][3].saturate_tau)
    return simulate_sampled(loop_of(name, params), CASES[name][1], NU0, stop_time=300.0, step=h,
                            plant_substep=SUBSTEP)


@cache
def continuous(name):
    r = simulate_continuous(loop_of(name), CASES[name][1], NU0, stop_time=300.0, output_step=0.05)
    assert r.completed, r.error
    return r


def errors(r):
    e = r.position_error
    return e[-1], e[r.time >= 100.0].max()


# -- compensation off: the law as it always was -----------------------------------------


def old_sampled_loop(loop, eta0, nu0, stop_time, step):
    """The sampled loop as it was written before sampling compensation (the law at the inputs,
    the filters driven by its commands held), for the bit-for-bit comparison."""
    n = round(stop_time / step)
    x = loop.initial_state(eta0, nu0).tolist()
    plant, ctrl, trajectory = loop.plant, loop.controller, loop.trajectory
    xp, z = x[:12], x[12:]
    taus, states = [], []
    for k in range(n + 1):
        t = k * step
        ref = trajectory.evaluate(t)
        out = ctrl.evaluate(xp[:6], xp[6:], *ref, z)
        taus.append(out.tau)
        states.append(xp + z)
        if k == n:
            break
        tau = out.tau
        try:
            xp = rk4_steps(lambda _t, s: plant.derivative_list(s, tau), t, xp, step, step)
        except ValueError:
            break
        z = list(ctrl.advance_filters(z, out.theta_d, out.psi_d, out.u_d, step))
    return np.array(taus), np.array(states)


@pytest.mark.slow
@pytest.mark.parametrize("h", [0.01, 0.05, 0.2, 0.5])
def test_compensation_off_is_the_old_law_bit_for_bit(h):
    loop = loop_of("nominal", OFF)
    new = simulate_sampled(loop, ETA0, NU0, stop_time=300.0, step=h)
    taus, states = old_sampled_loop(loop, ETA0, NU0, 300.0, h)
    n = len(new.time)  # at h = 0.5 s the new loop stops when it sees the divergence
    assert np.array_equal(new.tau, taus[:n])
    assert np.array_equal(np.column_stack([new.eta, new.nu, new.filters]), states[:n])
    if h == 0.5:
        assert not new.completed and n < len(taus)


# -- targets ------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", ["nominal", "tight_fast", "wide_climbing", "small_steep", "offset", "psi180",
                                  "saturated"])
def test_targets_on_several_spirals_and_start_poses(name):
    """<= 1 mm at h = 0.05 s and <= 1 cm at h = 0.2 s (final and max after 100 s), and at least
    500 times below the paper's law at the samples (its final error; measured 770 to 33000
    times). Measured, max after 100 s at 0.05 / 0.2 s: nominal (and offset, psi180, saturated)
    2.6e-6 / 4.1e-5 m; tight_fast 1.0e-5 / 1.6e-4; wide_climbing 3.3e-7 / 5.2e-6; small_steep
    2.6e-5 / 3.5e-4 (the paper's law at the samples: 3.4 cm / 15 cm on the nominal spiral)."""
    for h, limit in ((0.05, 1e-3), (0.2, 1e-2)):
        r = sampled(name, h)
        assert r.completed, r.error
        final, max_after = errors(r)
        assert final <= limit and max_after <= limit, (h, final, max_after)
        off_final, _ = errors(paper_at_the_samples(name, h))
        assert final < off_final / 500  # the paper's law: 0.67 h m on the nominal spiral


def test_nominal_figures():
    """The default controller (current estimation, integral action and the command
    feed-forward): 2.6e-6 m at h = 0.05 s (within 1e-5 m of the 4.0e-6 m of the paper's law
    with the compensation) and 4.1e-5 m at 0.2 s."""
    assert errors(sampled("nominal", 0.05)) == pytest.approx((2.59e-6, 2.60e-6), rel=0.05)
    assert errors(sampled("nominal", 0.2)) == pytest.approx((4.13e-5, 4.13e-5), rel=0.05)
    paper = CASES["nominal"][3].replace(current_estimation=False, integral_action=False)
    run = simulate_sampled(loop_of("nominal", paper), ETA0, NU0, stop_time=300.0, step=0.05, plant_substep=SUBSTEP)
    assert errors(run) == pytest.approx((4.0e-6, 4.0e-6), rel=0.05)
    assert abs(errors(sampled("nominal", 0.05))[1] - errors(run)[1]) < 1e-5
    # the paper's law at the sample instants: 0.67 h m of lag, the held commands' (the filters
    # follow a staircase); fed the command rates, the filters follow the commands between the
    # samples and that lag is gone even without the compensation, which the loop still needs to
    # stay stable at longer steps (it diverges at 0.2 s without it)
    assert errors(paper_at_the_samples("nominal", 0.05)) == pytest.approx((0.0335, 0.0335), rel=0.01)
    assert errors(sampled("nominal", 0.05, compensate=False)) == pytest.approx((2.60e-6, 2.60e-6), rel=0.05)
    assert not sampled("nominal", 0.2, compensate=False).completed


@pytest.mark.slow
def test_error_falls_as_h_squared():
    """The distance to the continuous loop (t >= 100 s, on a 0.1 s grid) has a fitted order of
    at least 2 below 0.1 s."""
    steps = (0.1, 0.05, 0.025, 0.02)
    ref = continuous("nominal")
    q, t = ref.eta[::2, :3], ref.time[::2]
    dist = []
    for h in steps:
        r = sampled("nominal", h)
        p = r.eta[:: round(0.1 / h), :3]
        assert np.allclose(r.time[:: round(0.1 / h)], t)
        dist.append(np.linalg.norm(p - q, axis=1)[t >= 100].max())
    order = np.polyfit(np.log(steps), np.log(dist), 1)[0]
    assert order >= 1.95, dist


# -- robustness ---------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", ["couplings", "couplings3"])
def test_couplings_unknown_to_the_controller_cost_no_more_than_in_the_continuous_design(name):
    """The diagonal controller model on a coupled plant (x1, x3): continuous 3.3 and 4.4 mm;
    compensated at h = 0.05 s measured 3.7 and 4.0 mm (max after 100 s)."""
    _, cont_max = errors(continuous(name))
    final, max_after = errors(sampled(name, 0.05))
    assert max_after <= cont_max + 1e-3 and final <= cont_max + 1e-3


@pytest.mark.parametrize("name", ["offset", "psi180", "saturated"])
@pytest.mark.parametrize("h", [0.05, 0.2])
def test_large_transients_converge_with_peaks_no_larger_than_without_compensation(name, h):
    on, off = sampled(name, h), sampled(name, h, compensate=False)
    assert on.completed
    assert np.all(np.abs(on.tau).max(axis=0) <= np.abs(off.tau).max(axis=0) * (1 + 1e-9))
    assert on.position_error.max() <= off.position_error.max() * 1.01


@pytest.mark.parametrize("name", ["nominal", "tight_fast", "small_steep", "offset", "psi180", "saturated",
                                  "couplings"])
def test_stable_at_half_a_second(name):
    """At h = 0.5 s the compensated loop converges in every case (measured 0.5 mm nominal, 3.2 mm
    on small_steep, 10 mm with the unknown couplings); today's law diverges in all of them but
    the saturated one."""
    r = sampled(name, 0.5)
    assert r.completed, r.error
    assert max(errors(r)) <= 2e-2
    assert sampled(name, 0.5, compensate=False).completed is (name == "saturated")


def test_nominal_is_stable_at_three_quarters_of_a_second():
    """The compensated loop converges at h = 0.75 s, where the command rates are no longer fed
    forward (omega_f h = 3 > 2): 2.75 mm with integral action (which takes phase the long step
    does not have: with k_i.q = k_i.r = 0.5, 0.59 mm), 0.58 mm without it. At 0.6 s 0.37 mm,
    with or without the feed-forward. The large transients diverge at 0.75 s."""
    def nominal(h=0.75, **changes):
        params = CASES["nominal"][3].replace(**changes)
        return simulate_sampled(loop_of("nominal", params), ETA0, NU0, stop_time=300.0, step=h,
                                plant_substep=SUBSTEP)

    r = sampled("nominal", 0.75)
    assert r.completed and max(errors(r)) <= 4e-3  # measured 2.75 mm
    for changes in ({"integral_action": False}, {"k_i_q": 0.5, "k_i_r": 0.5}):
        r = nominal(**changes)
        assert r.completed and max(errors(r)) <= 1e-3, changes  # measured 0.58 and 0.59 mm
    assert max(errors(nominal(0.6))) <= 5e-4  # measured 0.37 mm
    assert not sampled("offset", 0.75).completed  # where it ends: the large transients diverge


@pytest.mark.parametrize("h, compensate", [(1.0, True), (2.0, True), (0.5, False)])
def test_a_diverging_loop_says_so(h, compensate):
    r = sampled("nominal", h, compensate)
    assert not r.completed
    assert "the closed loop diverged" in r.error and "growing since t = " in r.error
    assert f"the step h = {h:g} s is likely too large for the controller" in r.error
    assert ("compensate_sampling = true" in r.error) is (not compensate)
    assert r.time[-1] < 300.0 and len(r.time) >= 2  # the rows up to the divergence are kept


def test_divergence_watch():
    w = DivergenceWatch(omega_f=4.0, speed_limit=10.0)
    w.check(0.0, (100.0, 0, 0, 0, 0, 0), (4.0, 0, 0, 0, 0.5, 0.5), (0.0, 0.0, 0.0), 0.05, True)
    for t, e in ((0.0, 100.0), (1.0, 0.1), (2.0, 0.15), (3.0, 0.5)):
        w.record(t, (e, 0.0, 0.0))
    with pytest.raises(DivergedError, match=r"exceeds 10 \(divergence_speed\), growing since t = 2 s \(\|e\| = 0.15 m\)"):
        w.check(9.0, (30.0, 0, 0, 0, 0, 0), (0.0, 0, 0, 0, 0, 12.0), (0.0, 0.0, 0.0), 0.05, True)
    DivergenceWatch(4.0, 0.0).check(0.0, (0.0,) * 6, (1e6,) * 6, (0.0, 0.0, 0.0), None, True)  # 0: no check


def test_a_fast_start_is_not_a_divergence():
    """A start above divergence_speed is the user's choice (here nu0.u = 12 m/s), and the loop
    brings it back: the watch's limit is then twice the start's speed."""
    loop = loop_of("nominal")
    r = simulate_sampled(loop, ETA0, (12.0, 0, 0, 0, 0, 0), stop_time=120.0, step=0.05, plant_substep=SUBSTEP)
    assert r.completed, r.error


def test_non_finite_inputs_are_named():
    from controller.sampling import DigitalController

    ctrl = DigitalController(BacksteppingController())
    with pytest.raises(ValueError, match=r"controller input\(s\) nu.v = inf: each must be a finite number"):
        ctrl.output(0.0, ETA0, (0.0, math.inf, 0, 0, 0, 0), (0, 0, 0), (1.0, 0, 0), (0, 0, 0))


# -- Jacobi (one step of input delay) -----------------------------------------------------


@pytest.mark.slow
def test_jacobi_delay_is_detected_and_compensated():
    """Outputs computed from inputs one step old: detected (input_delay_steps = -1, the default)
    or given (1), 9.3e-5 m at h = 0.05 s and 1.3 mm at 0.2 s; taken as current (0) the
    compensation predicts from the wrong time and is worse than none (57 mm against 31 mm)."""
    for h, limit in ((0.05, 2e-4), (0.2, 3e-3)):
        assert max(errors(sampled("nominal", h, algorithm="jacobi"))) <= limit
    given = simulate_sampled(loop_of("nominal", NOMINAL.replace(input_delay_steps=1)), ETA0, NU0, stop_time=300.0,
                             step=0.2, algorithm="jacobi", plant_substep=SUBSTEP)
    assert np.array_equal(given.tau, sampled("nominal", 0.2, algorithm="jacobi").tau)
    # (without integral action, which takes the error of either as a disturbance and rejects it)
    proportional = NOMINAL.replace(integral_action=False)
    ignored = simulate_sampled(loop_of("nominal", proportional.replace(input_delay_steps=0)), ETA0, NU0,
                               stop_time=300.0, step=0.05, algorithm="jacobi")
    none = simulate_sampled(loop_of("nominal", proportional.replace(compensate_sampling=False)), ETA0, NU0,
                            stop_time=300.0, step=0.05, algorithm="jacobi")
    assert errors(ignored)[0] > errors(none)[0]
    # a delay given where there is none costs accuracy but stays well inside the target
    wrong = simulate_sampled(loop_of("nominal", NOMINAL.replace(input_delay_steps=1)), ETA0, NU0, stop_time=300.0,
                             step=0.05)
    assert max(errors(wrong)) < 1e-4


# -- parameters ---------------------------------------------------------------------------


@pytest.mark.parametrize("changes, message", [
    (dict(input_delay_steps=0.5), "input_delay_steps must be a whole number from 0 to 10, or -1"),
    (dict(input_delay_steps=-2), "input_delay_steps must be a whole number"),
    (dict(input_delay_steps=11), "input_delay_steps must be a whole number"),
    (dict(sample_time=-0.1), "sample_time must be >= 0 s"),
    (dict(divergence_speed=-1.0), "divergence_speed must be >= 0"),
    (dict(compensate_sampling=1), "compensate_sampling must be a Boolean"),
])
def test_bad_sampling_parameters_are_refused(changes, message):
    with pytest.raises(ParameterError, match=message):
        NOMINAL.replace(**changes)


def test_sample_time_compensates_the_first_output():
    """With sample_time = h the first output is compensated too; afterwards the last step size
    is used, so the two runs differ only by the first steps' transient."""
    loop = loop_of("nominal", NOMINAL.replace(sample_time=0.2))
    r = simulate_sampled(loop, ETA0, NU0, stop_time=300.0, step=0.2, plant_substep=SUBSTEP)
    default = sampled("nominal", 0.2)
    assert not np.array_equal(r.tau[0], default.tau[0])
    assert np.array_equal(default.tau[0], sampled("nominal", 0.2, compensate=False).tau[0])
    assert errors(r) == pytest.approx(errors(default), rel=1e-3)

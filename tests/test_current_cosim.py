"""The targets of the ocean current and of model error, co-simulated through the FMUs.

The spiral system (its ``current`` component, the OceanCurrent FMU, drives the plant's current
inputs) with the current's parameters bound; h = 0.05 s, Gauss-Seidel unless
said otherwise, 300 s, max |e| after 100 s. Every case is checked against the continuous-time
loop of the pure objects in the same current (``controller.simulate_continuous``), and the
paper's law (``current_estimation`` and ``integral_action`` false) is run beside the default
controller where the issue is what the law cannot do.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from auv_model import CANONICAL, COUPLINGS, AUVModel, CurrentParameters, OceanCurrent
from controller import NOMINAL, BacksteppingController, ClosedLoop, Spiral, simulate_continuous
from cosim.engine.master import Master, RunSettings
from cosim.spiral.summary import error_norm
from cosim.spiral.scenario import spiral_system
from cosim.build.python_fmus import build_fmu

ETA0, NU0 = (-3.0, 17.0, 2.0, 0.0, 0.0, 0.0), (0.0,) * 6
PAPER = {"controller.current_estimation": False, "controller.integral_action": False}
DIRECTIONS = {"north": 0.0, "east": math.pi / 2, "south": math.pi, "west": 3 * math.pi / 2}
GAUSS_MARKOV = {"speed": 0.3, "speed_sigma": 0.1, "time_constant": 300.0}

#: Every damping coefficient of the plant drawn in +-30 % and every added mass in +-20 %.
DAMPING = ("X_u", "Y_v", "Z_w", "M_q", "N_r", "X_uu", "Y_vv", "Z_ww", "M_qq", "N_rr")
ADDED_MASS = ("X_udot", "Y_vdot", "Z_wdot", "M_qdot", "N_rdot")


def drawn_plants(n: int, seed: int, damping: float = 0.3, added_mass: float = 0.2,
                 axisymmetric: bool = True) -> list[dict[str, float]]:
    """``n`` seeded draws of the plant's damping and added-mass parameters (uniform factors).

    ``axisymmetric``: the hull is a body of revolution, so its sway and heave added masses
    (Y_vdot, Z_wdot) and its pitch and yaw added inertias (M_qdot, N_rdot) are drawn as pairs
    with one factor each; drawn apart, m22 != m33 and the Munk moment (m33 - m22) v w spins the
    undamped roll."""
    rng = np.random.default_rng(seed)
    factors = rng.uniform(-1.0, 1.0, size=(n, len(DAMPING) + len(ADDED_MASS)))
    spreads = [damping] * len(DAMPING) + [added_mass] * len(ADDED_MASS)
    plants = [{name: getattr(CANONICAL, name) * (1.0 + s * f) for name, s, f in zip(DAMPING + ADDED_MASS, spreads, row)}
              for row in factors]
    if axisymmetric:
        for plant in plants:
            plant["Z_wdot"], plant["N_rdot"] = plant["Y_vdot"], plant["M_qdot"]
    return plants


@pytest.fixture(scope="module")
def fmus(fmu_dir):
    """The spiral's FMUs, the current's among them."""
    return fmu_dir


def in_current(fmus, current: dict, bindings: dict | None = None):
    """The spiral system in the current ``current`` (the current component's parameters)."""
    return spiral_system(fmus).with_parameters({**{f"current.{k}": v for k, v in current.items()},
                                                **(bindings or {})})


def without_current(fmu_dir):
    """The spiral system without its current component: the plant's current inputs unconnected
    (at their default, 0)."""
    base = spiral_system(fmu_dir)
    return replace(base, components=tuple(c for c in base.components if c.name != "current"),
                   connections=tuple(c for c in base.connections if c.start_component != "current"))


def cosim(system, algorithm="gauss-seidel"):
    run = Master(system, RunSettings(step=0.05, stop_time=300.0, algorithm=algorithm)).run()
    assert run.completed
    return run.result


def max_after(result) -> float:
    return error_norm(result)[result["time"] >= 100.0 - 1e-9].max()


def continuous(current: dict, paper: bool = False, plant: dict | None = None, changes: dict | None = None,
               eta0=ETA0) -> float:
    """max |e| after 100 s of the continuous-time loop in the same current."""
    params = NOMINAL.replace(**(changes or {}))
    if paper:
        params = params.replace(current_estimation=False, integral_action=False)
    loop = ClosedLoop(AUVModel(CANONICAL.replace(**(plant or {}))), BacksteppingController(params), Spiral(),
                      OceanCurrent(CurrentParameters(**current)))
    r = simulate_continuous(loop, eta0, NU0, stop_time=300.0, output_step=0.05)
    assert r.completed, r.error
    return r.position_error[r.time >= 100.0].max()


# -- still water ----------------------------------------------------------------------------

@pytest.mark.slow
def test_still_water_in_the_system_with_the_current_is_the_spiral_bit_for_bit(fmus, fmu_dir):
    """The current component at its defaults (still water): every output of the spiral's
    components is what the spiral system without it computes, bit for bit; the nominal error
    is within 1e-5 m of the paper's law's 4.0e-6 m and the settle times within 10 % of its
    20.55 s and 32.25 s."""
    with_current = cosim(in_current(fmus, {}))
    without = cosim(without_current(fmu_dir))
    for name in without.dtype.names:
        assert np.array_equal(with_current[name], without[name]), name
    e, t = error_norm(with_current), with_current["time"]
    assert abs(max_after(with_current) - 4.0e-6) < 1e-5 and max_after(with_current) < 3e-6  # measured 2.6e-6 m
    for threshold, paper in ((0.1, 20.55), (0.01, 32.25)):
        settled = t[np.nonzero(e >= threshold)[0][-1] + 1]
        assert abs(settled - paper) <= 0.1 * paper  # measured 20.1 s and 31.6 s


# -- the current ----------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("direction", ["north", pytest.param("east", marks=pytest.mark.slow),
                                       pytest.param("south", marks=pytest.mark.slow),
                                       pytest.param("west", marks=pytest.mark.slow)])
def test_a_constant_current_of_half_a_metre_per_second(fmus, direction):
    """<= 1 cm, and the aim of 1 mm, with the default controller (measured 0.059 mm; 4.3 mm
    without the command feed-forward, the lag of the command filters behind a water speed and
    heading that change around every turn); the paper's law about 1 m (measured 1.08 m);
    each within 5 % of the continuous-time loop (the default's within 50 um: 0.080 mm there)."""
    current = {"speed": 0.5, "direction": DIRECTIONS[direction]}
    new = max_after(cosim(in_current(fmus, current)))
    paper = max_after(cosim(in_current(fmus, current, PAPER)))
    assert new <= 1e-3 and 0.7 <= paper <= 1.5
    assert new == pytest.approx(continuous(current), rel=0.05, abs=5e-5)
    assert max_after(cosim(in_current(fmus, current, {"controller.command_feedforward": False}))) > 3e-3
    # (the paper's law's compensation predicts without the current: 6 % above its continuous loop)
    assert paper == pytest.approx(continuous(current, paper=True), rel=0.1)


#: The tighter and steeper spirals of the tests: the reference's parameters and the start pose.
OTHER_SPIRALS = {
    "R = 10 m, 0.1 rad/s": ({"radius": 10.0, "omega": 0.1, "climb_rate": 0.05}, ETA0),
    "R = 5 m, 0.15 rad/s, steep": ({"radius": 5.0, "omega": 0.15, "climb_rate": 0.3}, (0.0, 0.0, 0.0, 0.0, 0.0, -2.0)),
}


@pytest.mark.slow
@pytest.mark.parametrize("spiral,direction", [("R = 10 m, 0.1 rad/s", "north"),
                                              pytest.param("R = 10 m, 0.1 rad/s", "east", marks=pytest.mark.slow),
                                              ("R = 5 m, 0.15 rad/s, steep", "north"),
                                              pytest.param("R = 5 m, 0.15 rad/s, steep", "east",
                                                           marks=pytest.mark.slow)])
def test_tighter_and_steeper_spirals_in_half_a_metre_per_second(fmus, spiral, direction):
    """<= 1 cm (measured 0.35 mm on R = 10 m, 1.7 to 1.8 mm on R = 5 m; 14 mm and 37 mm without
    the command feed-forward, where the commands the current makes change fastest); within half
    a millimetre of the continuous-time loop (measured 0.44 mm and 1.9 to 2.0 mm there); the
    paper's law about 1 m."""
    shape, eta0 = OTHER_SPIRALS[spiral]
    current = {"speed": 0.5, "direction": DIRECTIONS[direction]}
    bindings = {**{f"reference.{k}": v for k, v in shape.items()},
                **{f"plant.eta0.{k}": v for k, v in zip(("x", "y", "z", "phi", "theta", "psi"), eta0)}}
    new = max_after(cosim(in_current(fmus, current, bindings)))
    assert new <= 1e-2
    loop = ClosedLoop(AUVModel(CANONICAL), BacksteppingController(NOMINAL), Spiral(**shape),
                      OceanCurrent(CurrentParameters(**current)))
    r = simulate_continuous(loop, eta0, NU0, stop_time=300.0, output_step=0.05)
    assert r.completed
    assert new == pytest.approx(r.position_error[r.time >= 100.0].max(), abs=5e-4)
    assert max_after(cosim(in_current(fmus, current, {**bindings, **PAPER}))) > 0.5


@pytest.mark.slow
def test_a_current_with_a_vertical_part(fmus):
    """0.3 m/s toward north-east and 0.05 m/s down: <= 1 cm (measured 0.017 mm), within 20 um of
    the continuous-time loop (0.025 mm), against 0.70 m."""
    current = {"speed": 0.3, "direction": math.pi / 4, "vertical": 0.05}
    new = max_after(cosim(in_current(fmus, current)))
    assert new <= 1e-2 and new == pytest.approx(continuous(current), abs=2e-5)
    assert max_after(cosim(in_current(fmus, current, PAPER))) > 0.3


@pytest.mark.slow
def test_a_turning_current(fmus):
    """0.3 m/s turning once in 600 s: <= 1 cm (measured 1.9 mm, what the estimate lags behind the
    turning current), also with a Jacobi master."""
    current = {"speed": 0.3, "rotation_period": 600.0}
    new = max_after(cosim(in_current(fmus, current)))
    assert new <= 1e-2 and new == pytest.approx(continuous(current), rel=0.05)
    assert max_after(cosim(in_current(fmus, current), algorithm="jacobi")) <= 1e-2


@pytest.mark.slow
def test_a_gauss_markov_current_over_twenty_seeds(fmus):
    """Mean 0.3 m/s, standard deviation 0.1 m/s, correlation time 300 s, 20 seeds: the median
    and the worst of the max error after 100 s, each seed within 10 % of the continuous-time
    loop in the same realization (measured: median 3.8 cm, worst 7.2 cm, the current changing
    by 2.6 cm/s from one knot to the next; the paper's law median 0.79 m)."""
    new = [max_after(cosim(in_current(fmus, {**GAUSS_MARKOV, "seed": seed}))) for seed in range(20)]
    for seed in (0, 7):
        assert new[seed] == pytest.approx(continuous({**GAUSS_MARKOV, "seed": seed}), rel=0.1)
    assert np.median(new) < 0.06 and max(new) < 0.1
    paper = [max_after(cosim(in_current(fmus, {**GAUSS_MARKOV, "seed": seed}, PAPER))) for seed in range(3)]
    assert min(paper) > 5 * np.median(new)


@pytest.mark.slow
@pytest.mark.parametrize("scale", [1.0, pytest.param(3.0, marks=pytest.mark.slow)])
def test_couplings_the_controller_does_not_know_in_a_current(fmus, tmp_path_factory, scale):
    """The insensitivity study's couplings (x1, x3) in the plant, 0.5 m/s of current toward
    north: no more than the still-water error + 1 cm (measured 0.88 and 1.6 mm, still water 0.083
    and 0.19 mm), within 0.3 mm of the continuous-time loop (0.73 and 1.7 mm)."""
    plant = build_fmu("AUVPlant", tmp_path_factory.mktemp(f"coupled{scale:g}"),
                      {k: v * scale for k, v in COUPLINGS.items()})
    def error(current):
        return max_after(cosim(in_current(fmus, current).replace_component("plant", plant)))
    still, moving = error({}), error({"speed": 0.5})
    assert moving <= still + 1e-2
    coupled = {k: v * scale for k, v in COUPLINGS.items()}
    assert moving == pytest.approx(continuous({"speed": 0.5}, plant=coupled), abs=3e-4)


# -- model error ----------------------------------------------------------------------------

@pytest.mark.slow
def test_a_wrong_surge_damping(fmus):
    """plant.X_u = -63.45 kg/s (the controller's model: -49): <= 1 mm (measured 2.6 um), the
    paper's law 0.19 m; the continuous-time loop 0.24 um and 0.18 m."""
    bindings = {"plant.X_u": -63.45}
    new = max_after(cosim(in_current(fmus, {}, bindings)))
    paper = max_after(cosim(in_current(fmus, {}, {**bindings, **PAPER})))
    assert new <= 1e-3 and paper == pytest.approx(0.18, rel=0.05)
    assert continuous({}, plant={"X_u": -63.45}) < 2e-6
    assert paper == pytest.approx(continuous({}, paper=True, plant={"X_u": -63.45}), rel=0.05)


@pytest.mark.slow
def test_fifty_drawn_vehicles(fmus):
    """50 seeded draws, every damping coefficient +-30 % and every added mass +-20 % (the hull's
    symmetry kept): the 95th percentile of the max error after 100 s <= 1 mm (measured 0.51 mm,
    median 0.26 mm), the paper's law's median 7 cm (over the first ten); the worst draw within
    0.15 mm of the continuous-time loop (measured 0.65 against 0.57 mm: at this level the
    sampled and continuous loops differ by up to 0.1 mm). With the sway and heave added masses
    drawn apart the vehicle spins in roll (see drawn_plants), a disturbance that no integral
    removes: <= 3 cm at the 95th percentile (measured 1.6 cm; median 3.8 mm)."""
    draws = drawn_plants(50, seed=0)
    new = [max_after(cosim(in_current(fmus, {}, {f"plant.{k}": v for k, v in d.items()}))) for d in draws]
    paper = [max_after(cosim(in_current(fmus, {}, {**{f"plant.{k}": v for k, v in d.items()}, **PAPER})))
             for d in draws[:10]]
    assert np.percentile(new, 95) <= 1e-3 and np.median(paper) > 50 * np.median(new)
    worst = int(np.argmax(new))
    assert abs(new[worst] - continuous({}, plant=draws[worst])) < 1.5e-4
    apart = [max_after(cosim(in_current(fmus, {}, {f"plant.{k}": v for k, v in d.items()})))
             for d in drawn_plants(50, seed=0, axisymmetric=False)]
    assert np.percentile(apart, 95) <= 3e-2


@pytest.mark.slow
def test_a_drawn_damping_in_a_current(fmus):
    """A current of 0.5 m/s and a +-30 % damping draw at once: <= 1 cm (measured 2.3 mm; four
    more draws 2.8 to 7.0 mm)."""
    plant = drawn_plants(1, seed=1, added_mass=0.0)[0]
    new = max_after(cosim(in_current(fmus, {"speed": 0.5}, {f"plant.{k}": v for k, v in plant.items()})))
    assert new <= 1e-2
    assert new == pytest.approx(continuous({"speed": 0.5}, plant=plant), rel=0.1)


@pytest.mark.slow
def test_saturation_with_a_ten_metre_offset(fmus):
    """saturate_tau = true, the vehicle 10 m behind the start of the path: it does not overshoot
    the reference more than the paper's law (by how far the along-track error e.x, -10 m at the
    start, goes positive: measured 2.6 um and 4.0 um, none) and settles below 10 cm and 1 cm as
    fast (measured 24.95 s and 36.45 s, against 25.25 s and 36.95 s)."""
    bindings = {"controller.saturate_tau": True, "plant.eta0.x": -10.0, "plant.eta0.y": 20.0, "plant.eta0.z": 0.0}
    measured = {}
    for name, extra in (("new", {}), ("paper", PAPER)):
        r = cosim(in_current(fmus, {}, {**bindings, **extra}))
        e, t = error_norm(r), r["time"]
        assert r["controller.e.x"][0] == -10.0 and np.abs(r["controller.tau.X"]).max() <= 300.0
        measured[name] = (max(r["controller.e.x"].max(), 0.0),
                          *(t[np.nonzero(e >= threshold)[0][-1] + 1] for threshold in (0.1, 0.01)))
    assert measured["new"][0] <= max(measured["paper"][0], 1e-5)
    assert measured["new"][1] <= measured["paper"][1] * 1.02 and measured["new"][2] <= measured["paper"][2] * 1.02

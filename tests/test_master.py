"""The co-simulation master on the spiral system: semantics, sampled-data bias and errors."""

from __future__ import annotations

import numpy as np
import pytest

from auv_model import CANONICAL, AUVModel, PlantSettings
from controller import NOMINAL, BacksteppingController, ClosedLoop, Spiral, simulate_sampled
from cosim.errors import SystemCheckError
from cosim.engine.master import Master, RunSettings, SimulationError
from cosim.spiral.continuous import run_continuous
from cosim.spiral.scenario import spiral_system
from cosim.spiral.summary import error_norm
from cosim.build.python_fmus import build_fmu

ETA0, NU0 = [-3.0, 17.0, 2.0, 0.0, 0.0, 0.0], [0.0] * 6

# the sampled-data bias of the paper's law (no current estimation, no integral action) without
# sampling compensation (controller.compensate_sampling = false): h -> (|e|(300 s), max |e| for t >= 100 s)
SAMPLED_DATA_BIAS = {0.2: (0.153, 0.156), 0.1: (0.0698, 0.0698), 0.05: (0.0335, 0.0335), 0.02: (0.0131, 0.0131),
             0.01: (0.0065, 0.0065)}
PAPER = {"controller.current_estimation": False, "controller.integral_action": False}
UNCOMPENSATED = {"controller.compensate_sampling": False, **PAPER}

_runs: dict = {}


def cosim(fmu_dir, h, algorithm="gauss-seidel", stop_time=300.0, system=None, compensate=True):
    key = (str(fmu_dir), h, algorithm, stop_time, compensate)
    if system is None and key in _runs:
        return _runs[key]
    chosen = system or spiral_system(fmu_dir)
    if not compensate:
        chosen = chosen.with_parameters(UNCOMPENSATED)
    run = Master(chosen, RunSettings(step=h, stop_time=stop_time, algorithm=algorithm)).run()
    if system is None:
        _runs[key] = run
    return run


def errors(result):
    e, t = error_norm(result), result["time"]
    return e[-1], e[t >= 100 - 1e-9].max()


@pytest.mark.slow
@pytest.mark.parametrize("h", sorted(SAMPLED_DATA_BIAS, reverse=True))
def test_sampled_data_bias_gauss_seidel(fmu_dir, h):
    """Without sampling compensation the paper's law's held output costs about 0.67 h m."""
    run = cosim(fmu_dir, h, compensate=False)
    assert run.completed and run.steps == round(300 / h)
    final, max_after = errors(run.result)
    want_final, want_max = SAMPLED_DATA_BIAS[h]
    assert final == pytest.approx(want_final, rel=0.15)
    assert max_after == pytest.approx(want_max, rel=0.15)


@pytest.mark.slow
@pytest.mark.parametrize("h", sorted(SAMPLED_DATA_BIAS, reverse=True))
def test_sampled_data_bias_jacobi(fmu_dir, h):
    """Jacobi adds one step of delay through the controller. On this loop the delay partly
    offsets the zero-order-hold bias: measured -27 % at h = 0.2 s, -15 % at 0.1, -7.7 % at
    0.05, -3.2 % at 0.02, -1.6 % at 0.01 against the Gauss-Seidel figures (a relative
    difference proportional to h, not "less than 1 %"). The test asserts the
    table within 15 % where h <= 0.05 s, and for every h that the relative difference to
    Gauss-Seidel is 1.5 h (1/s) within 20 %. (All without sampling compensation.)"""
    run = cosim(fmu_dir, h, "jacobi", compensate=False)
    assert run.completed and run.steps == round(300 / h)
    final, max_after = errors(run.result)
    gs_final, _ = errors(cosim(fmu_dir, h, compensate=False).result)
    assert (gs_final - final) / gs_final == pytest.approx(1.5 * h, rel=0.2)
    if h <= 0.05:
        want_final, want_max = SAMPLED_DATA_BIAS[h]
        assert final == pytest.approx(want_final, rel=0.15)
        assert max_after == pytest.approx(want_max, rel=0.15)


def jacobi_loop(h, stop_time=300.0):
    """The Jacobi exchange written out on the pure objects: outputs are read after the step,
    so the controller's tau at t_k comes from its inputs of t_{k-1} and its filters at t_k."""
    from auv_model import rk4_integrate

    law = BacksteppingController(NOMINAL.replace(compensate_sampling=False, current_estimation=False,
                                                 integral_action=False))
    plant, spiral = AUVModel(), Spiral()
    n = round(stop_time / h)
    x = np.array(ETA0 + NU0)
    held = (x[:6], x[6:], *spiral.evaluate(0.0))  # the initialization exchange
    z = np.array(law.initial_filter_state(held[0], held[1], held[2], held[3]))
    pos, taus = [], []
    for k in range(n + 1):
        out = law.evaluate(*held, z)
        pos.append(x[:3].copy())
        taus.append(out.tau)
        if k == n:
            break
        held = (x[:6].copy(), x[6:].copy(), *spiral.evaluate(k * h))
        now = law.evaluate(*held, z)
        cmd = (now.theta_d, now.psi_d, now.u_d)
        z = law.advance_filters(z, *cmd, h)
        tau = out.tau
        x = rk4_integrate(lambda t, s: plant.derivative(s, tau), k * h, x, h, PlantSettings().max_substep)
    return np.array(pos), np.array(taus)


def test_jacobi_equals_the_jacobi_exchange_of_the_pure_objects(fmu_dir):
    r = cosim(fmu_dir, 0.1, "jacobi", compensate=False).result
    pos, tau = jacobi_loop(0.1)
    assert np.abs(np.column_stack([r[f"plant.eta.{c}"] for c in "xyz"]) - pos).max() < 1e-9
    assert np.abs(np.column_stack([r[f"controller.tau.{c}"] for c in "XMN"]) - tau).max() < 1e-7


@pytest.mark.parametrize("compensate", [True, False])
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_master_equals_the_direct_sampled_loop(fmu_dir, algorithm, compensate):
    """Both algorithms of the master are exactly the sampled-data loop of the pure objects
    (controller.closed_loop.simulate_sampled), with sampling compensation (the default
    controller) and without (the paper's law)."""
    h = 0.05 if algorithm == "gauss-seidel" else 0.1
    run = cosim(fmu_dir, h, algorithm, compensate=compensate)
    params = NOMINAL if compensate else NOMINAL.replace(compensate_sampling=False, current_estimation=False,
                                                        integral_action=False)
    loop = ClosedLoop(AUVModel(), BacksteppingController(params), Spiral())
    direct = simulate_sampled(loop, ETA0, NU0, stop_time=300.0, step=h, algorithm=algorithm,
                              plant_substep=PlantSettings().max_substep)
    r = run.result
    pos = np.column_stack([r[f"plant.eta.{c}"] for c in "xyz"])
    tau = np.column_stack([r[f"controller.tau.{c}"] for c in "XMN"])
    assert np.abs(pos - direct.eta[:, :3]).max() < 1e-9
    assert np.abs(tau - direct.tau).max() < 1e-7
    assert np.array_equal(r["time"], direct.time)


def distances_to_the_reference(fmu_dir, steps, compensate):
    ref, record, _ = run_continuous(stop_time=300.0, output_step=0.05)
    p_ref = record.eta[:, :3]
    t_ref = record.time
    dist = {}
    for h in steps:
        r = cosim(fmu_dir, h, compensate=compensate).result
        stride = round(0.2 / h)
        p = np.column_stack([r[f"plant.eta.{c}"] for c in "xyz"])[::stride]
        t = r["time"][::stride]
        q = p_ref[::4]
        assert np.allclose(t, t_ref[::4])
        dist[h] = np.linalg.norm(p - q, axis=1)[t >= 100].max()
    return dist


@pytest.mark.slow
def test_converges_to_the_reference_at_first_order_without_compensation(fmu_dir):
    dist = distances_to_the_reference(fmu_dir, (0.2, 0.1, 0.05, 0.02), compensate=False)
    assert dist[0.2] / dist[0.1] == pytest.approx(2.0, rel=0.15)
    assert dist[0.1] / dist[0.05] == pytest.approx(2.0, rel=0.1)
    assert dist[0.05] / dist[0.02] == pytest.approx(2.5, rel=0.1)


@pytest.mark.slow
def test_converges_to_the_reference_at_second_order_with_compensation(fmu_dir):
    """The fitted order of the distance to the continuous loop (t >= 100 s) is 2 below 0.1 s
    (measured 2.00, 2.00, 2.00 from 0.1 to 0.01 s), and the distance is ~1.0e-3 h^2 m."""
    steps = (0.1, 0.05, 0.02, 0.01)
    dist = distances_to_the_reference(fmu_dir, steps, compensate=True)
    order = np.polyfit(np.log(steps), np.log([dist[h] for h in steps]), 1)[0]
    assert 1.9 <= order <= 2.3
    for a, b in zip(steps, steps[1:]):
        assert dist[a] / dist[b] >= (a / b) ** 1.9
    assert dist[0.05] < 1e-5


def test_initialization_exchange_gives_the_controller_the_true_initial_state(fmu_dir):
    r = cosim(fmu_dir, 0.05).result
    assert (r["controller.e.x"][0], r["controller.e.y"][0], r["controller.e.z"][0]) == (-3.0, -3.0, 2.0)
    assert r["controller.tau.X"][0] == pytest.approx(644.17, abs=0.05)  # 680.09 without the feed-forward
    assert r["time"][0] == 0.0 and r["time"][-1] == 300.0


@pytest.fixture(scope="module")
def coupled_plant(tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("coupled")
    from auv_model import COUPLINGS

    return build_fmu("AUVPlant", out, dict(COUPLINGS))


@pytest.mark.slow
def test_replace_plant_with_another_vehicle_changes_the_result_as_the_physics_says(fmu_dir, coupled_plant):
    """A plant FMU built with the test couplings, under the diagonal controller: the result is
    the pure sampled-data loop of that plant; the couplings cost a few millimetres under the
    paper's law, and integral action (the default) takes all but about 0.1 mm of them away."""
    system = spiral_system(fmu_dir).replace_component("plant", coupled_plant)
    run = cosim(fmu_dir, 0.05, system=system)
    loop = ClosedLoop(AUVModel(CANONICAL.with_couplings()), BacksteppingController(), Spiral())
    direct = simulate_sampled(loop, ETA0, NU0, stop_time=300.0, step=0.05)
    r = run.result
    pos = np.column_stack([r[f"plant.eta.{c}"] for c in "xyz"])
    assert np.abs(pos - direct.eta[:, :3]).max() < 1e-9
    nominal_final, _ = errors(cosim(fmu_dir, 0.05).result)
    coupled_final, _ = errors(r)
    assert abs(coupled_final - nominal_final) < 3e-4
    paper = errors(cosim(fmu_dir, 0.05, system=system.with_parameters(PAPER)).result)[0]
    assert 1e-3 < abs(paper - nominal_final) < 6e-3


def test_replacement_with_another_interface_is_refused_before_the_run(fmu_dir):
    system = spiral_system(fmu_dir).replace_component("plant", fmu_dir / "SpiralReference.fmu")
    with pytest.raises(SystemCheckError) as info:
        Master(system, RunSettings(step=0.05, stop_time=1.0))
    text = str(info.value)
    for name in ("tau.X", "tau.M", "tau.N", "eta.x", "nu.r"):
        assert name in text
    assert "plant" in text


@pytest.mark.parametrize("stop, message", [(10.01, "not a whole number of steps"), (-1.0, "must be after")])
def test_bad_stop_time_is_refused(fmu_dir, stop, message):
    from cosim.errors import CosimError

    with pytest.raises(CosimError, match=message):
        Master(spiral_system(fmu_dir), RunSettings(step=0.05, stop_time=stop))


@pytest.mark.parametrize("step", [0.0, -0.1, float("nan")])
def test_non_positive_step_is_refused(step):
    from cosim.errors import CosimError

    with pytest.raises(CosimError, match="step must be a finite number > 0"):
        RunSettings(step=step)


def test_an_fmu_error_stops_the_run_keeps_the_results_and_names_fmu_and_time(fmu_dir, faulty_plant):
    system = spiral_system(fmu_dir).replace_component("plant", faulty_plant)
    with pytest.raises(SimulationError) as info:
        Master(system, RunSettings(step=0.05, stop_time=300.0)).run()
    err = info.value
    text = str(err)
    assert "plant" in text and "FaultyPlant.fmu" in text and "fmi2DoStep" in text
    assert "t = 1.0 s" in text and "injected fault" in text
    partial = err.partial
    assert not partial.completed and partial.steps == 20
    assert partial.result["time"][-1] == pytest.approx(1.0) and len(partial.result) == 21


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_compiled_loop_and_python_loop_agree_exactly(fmu_dir, algorithm):
    from cosim.engine.loop import compiled_loop_library, unavailable_reason

    assert compiled_loop_library() is not None, unavailable_reason()
    system = spiral_system(fmu_dir)
    settings = RunSettings(step=0.1, stop_time=60.0, algorithm=algorithm)
    compiled = Master(system, settings).run()
    python = Master(system, settings, compiled_loop=False).run()
    assert compiled.result.dtype == python.result.dtype
    for name in compiled.result.dtype.names:
        assert np.array_equal(compiled.result[name], python.result[name]), name
    assert compiled.steps == python.steps == 600


@pytest.mark.parametrize("compiled_loop", [True, False])
def test_streamed_results_equal_the_in_memory_ones(fmu_dir, tmp_path, compiled_loop):
    from cosim.engine.results import read_csv

    system = spiral_system(fmu_dir)
    kept = Master(system, RunSettings(step=0.1, stop_time=30.0), compiled_loop=compiled_loop).run()
    path = tmp_path / "stream.csv"
    streamed = Master(system, RunSettings(step=0.1, stop_time=30.0, stream_to=path, chunk_rows=64),
                      compiled_loop=compiled_loop).run()
    back = read_csv(path)
    assert len(back) == 301 and streamed.steps == 300
    assert streamed.results_path == path and len(streamed.result) == 0
    for name in kept.result.dtype.names:
        assert np.array_equal(back[name], kept.result[name]), name


def test_fmu_error_is_reported_the_same_by_both_loops(fmu_dir, faulty_plant):
    system = spiral_system(fmu_dir).replace_component("plant", faulty_plant)
    messages = []
    for compiled_loop in (True, False):
        with pytest.raises(SimulationError) as info:
            Master(system, RunSettings(step=0.05, stop_time=10.0), compiled_loop=compiled_loop).run()
        assert info.value.partial.steps == 20 and len(info.value.partial.result) == 21
        messages.append(str(info.value))
    assert messages[0] == messages[1]


@pytest.fixture(scope="module")
def mixed_system(tmp_path_factory):
    """A (c = 7 + t with no input dependency, y = u) and B (y = k (r - u)): A.c drives B.r and
    B.y drives A.u, so B's output is only right if A's independent output is read first."""
    from fmu_factory import build, declare

    from cosim.engine.system import Component, Connection, System

    out = tmp_path_factory.mktemp("mixed")
    a = declare(build("cosim_test_mixed.py", out / "raw"), out / "A.fmu", dependencies={"c": [], "y": ["u"]})
    b = declare(build("cosim_test_controller.py", out / "raw"), out / "B.fmu", dependencies={"y": ["r", "u"]})
    return System("mixed", (Component("a", a, {}), Component("b", b, {})),
                  (Connection("a", "c", "b", "r"), Connection("b", "y", "a", "u")))


@pytest.mark.parametrize("compiled_loop", [True, False])
def test_gauss_seidel_reads_independent_outputs_of_mixed_components_first(mixed_system, compiled_loop):
    r = Master(mixed_system, RunSettings(step=0.5, stop_time=3.0), compiled_loop=compiled_loop).run().result
    assert np.array_equal(r["a.c"], 7.0 + r["time"])
    assert np.array_equal(r["b.y"], 2.0 * r["a.c"])  # k (r - u) with k = 2, u = 0, r = a.c at the same t
    assert np.array_equal(r["a.y"], r["b.y"])


@pytest.mark.parametrize("h, compensate", [(1.0, True), (0.5, False)])
def test_a_diverging_loop_stops_with_the_controllers_message(fmu_dir, h, compensate):
    """Beyond the stable range the controller refuses the step with a message that says the
    loop diverged, from when, and that the step is likely too large; the master stops there
    and keeps the rows so far (measured: t = 6 s at h = 1 s, t = 18.5 s at h = 0.5 s without
    compensation)."""
    with pytest.raises(SimulationError) as info:
        cosim(fmu_dir, h, compensate=compensate)
    message = str(info.value)
    assert "component 'controller'" in message and "the closed loop diverged" in message
    assert "growing since t = " in message and f"the step h = {h:g} s is likely too large" in message
    partial = info.value.partial
    assert not partial.completed and 1 < partial.steps < round(300 / h)

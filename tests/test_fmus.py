"""The three pythonfmu FMUs, built by the session fixture and driven standalone through fmpy."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from auv_model import CANONICAL, AUVModel, rk4_integrate
from controller import NOMINAL, BacksteppingController, Spiral
from controller.sampling import DigitalController
from cosim.errors import FMUError
from cosim.spiral.continuous import PARAMETER_TABLES, run_continuous
from fmu_src import interface as io

from fmi_helpers import Standalone, controller_inputs

FMUS = ("AUVPlant", "BacksteppingController", "SpiralReference")
COMPONENT = {"AUVPlant": "plant", "BacksteppingController": "controller", "SpiralReference": "reference"}


def path(fmu_dir, name):
    return fmu_dir / f"{name}.fmu"


@pytest.mark.parametrize("name", FMUS)
def test_validate_fmu_reports_no_problem(fmu_dir, name):
    assert validate_fmu(str(path(fmu_dir, name))) == []


@pytest.mark.parametrize("name", FMUS)
def test_parameters_are_the_tables(fmu_dir, name):
    """Every parameter of the pure parameter sets is an FMU parameter with its default as start."""
    md = read_model_description(str(path(fmu_dir, name)))
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    table = PARAMETER_TABLES[COMPONENT[name]]
    assert set(params) == {row[0] for row in table}
    for pname, default, unit, _ in table:
        v = params[pname]
        start = v.start if v.type != "Boolean" else v.start in (True, "true")
        if isinstance(default, bool):
            assert start == default
        else:
            assert float(start) == default, pname
            if unit:
                assert v.unit == unit.replace(" ", "."), pname
        assert v.description


@pytest.mark.parametrize("version", [2, 3])
def test_model_structure_declares_feedthrough(request, version):
    fmu_dir = request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")
    plant = read_model_description(str(path(fmu_dir, "AUVPlant")))
    outputs = {u.variable.name: [d.name for d in u.dependencies] for u in plant.outputs}
    # the state outputs depend on no input; nu_r on the current input (in model exchange; conservative
    # at the communication points of co-simulation) and on the states it takes
    assert len(outputs) == 15 and all(outputs[name] == [] for name in io.ETA + io.NU)
    assert outputs["nu_r.v"] == ["eta.phi", "eta.theta", "eta.psi", "nu.v", *io.V_C]
    initial = {u.variable.name: {d.name for d in u.dependencies or ()} for u in plant.initialUnknowns}
    assert set(initial) == set(io.PLANT_OUTPUTS) | set(io.STATE_DERIVATIVES)
    assert initial["eta.x"] == {"eta0.x"} and initial["nu.w"] == {"nu0.w"}
    # nu_r = nu_1 - R^T v_c: the attitude, the body velocity and the current inputs
    assert initial["nu_r.v"] == {"eta0.phi", "eta0.theta", "eta0.psi", "nu0.v", *io.V_C}
    ref = read_model_description(str(path(fmu_dir, "SpiralReference")))
    assert all(u.dependencies == [] for u in ref.outputs)
    ctrl = read_model_description(str(path(fmu_dir, "BacksteppingController")))
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in ctrl.outputs}
    for name in io.TAU:
        assert deps[name] == list(io.CONTROLLER_INPUTS)
    assert deps["e.x"] == ["eta.x", "p_d.x"]


def test_plant_constant_thrust_reaches_analytic_surge_speed(fmu_dir):
    plant = Standalone(path(fmu_dir, "AUVPlant"), "plant")
    plant.initialize()
    plant.set({"tau.X": 66.2, "tau.M": 0.0, "tau.N": 0.0})
    h = 0.05
    for k in range(6000):
        plant.step(k * h, h)
    u = plant.get(["nu.u"])[0]
    plant.free()
    assert u == pytest.approx((-49 + math.sqrt(49**2 + 64 * 66.2)) / 32, abs=1e-6)


@pytest.fixture(scope="module")
def reference_run():
    result, record, _ = run_continuous(stop_time=300.0, output_step=0.05)
    return result, record


def _replay(fmu_dir, record, h, stride):
    """Step the plant FMU by h under the reference run's tau sampled at each step's midpoint."""
    plant = Standalone(path(fmu_dir, "AUVPlant"), "plant", {"eta0.x": -3.0, "eta0.y": 17.0, "eta0.z": 2.0})
    plant.initialize()
    model = AUVModel()
    x = np.concatenate((record.eta[0], record.nu[0]))
    fmu_states, pure_states = [plant.get(io.ETA + io.NU)], [x]
    for k, i in enumerate(range(0, len(record.time) - 1, stride)):
        tau = record.tau[i + stride // 2]
        plant.set(dict(zip(io.TAU, tau)))
        plant.step(k * h, h)
        fmu_states.append(plant.get(io.ETA + io.NU))
        x = rk4_integrate(lambda t, s: model.derivative(s, tau), k * h, x, h, h)
        pure_states.append(x)
    plant.free()
    fmu_states, pure_states = np.array(fmu_states), np.array(pure_states)
    dpos = np.linalg.norm(fmu_states[:, :3] - record.eta[::stride, :3], axis=1)
    return np.abs(fmu_states - pure_states).max(), dpos.max()


def test_plant_reproduces_the_reference_trajectory_under_recorded_tau(fmu_dir):
    """Fed the tau(t) of the continuous-time closed loop, held over each step at its midpoint
    value, the plant FMU follows that run's trajectory with the second-order accuracy the step
    allows: measured over the first 10 s, 2.7 cm at h = 0.05 s and 0.68 cm at h = 0.025 s.
    (The uncontrolled vehicle is unstable through the Munk moments, so any open-loop replay
    drifts away after some tens of seconds; the horizon is chosen before that.) The FMU equals
    the pure model stepped with the same held inputs to round-off. The forces are the paper's
    law's (the default controller's, with the command feed-forward, are smoother at the start:
    0.78 cm and 0.15 cm, not yet at the asymptotic ratio of 4)."""
    paper = {"controller.current_estimation": False, "controller.integral_action": False}
    _, record, _ = run_continuous(paper, stop_time=10.0, output_step=0.0125)
    same_05, d_05 = _replay(fmu_dir, record, 0.05, 4)
    same_025, d_025 = _replay(fmu_dir, record, 0.025, 2)
    assert same_05 < 1e-12 and same_025 < 1e-12
    assert d_05 < 0.035 and d_025 < 0.009
    assert d_05 / d_025 == pytest.approx(4.0, rel=0.12)


@pytest.mark.slow
@pytest.mark.parametrize("compensate", [False, True])
def test_controller_matches_the_pure_controller(fmu_dir, reference_run, compensate):
    """Fed a recorded plant trajectory and reference, the controller FMU's tau equals the pure
    controller driven identically: without sampling compensation the law at the inputs with the
    filters advanced over each step with its commands held; with it, the pure
    controller.sampling.DigitalController."""
    result, record = reference_run
    # with the compensation the default controller; without it the paper's law at the samples
    changes = {} if compensate else {"compensate_sampling": False, "current_estimation": False,
                                     "integral_action": False}
    ctrl = Standalone(path(fmu_dir, "BacksteppingController"), "controller", start_values=changes)
    ctrl.initialize()
    law = BacksteppingController(NOMINAL.replace(**changes), CANONICAL)
    digital = DigitalController(law)
    h = 0.05
    z = None
    worst = 0.0
    for k in range(0, 2000):
        ctrl.set(controller_inputs(record.eta[k], record.nu[k], record.p_d[k], record.p_d_dot[k], record.p_d_ddot[k]))
        tau_fmu = ctrl.get(io.TAU)
        eta, nu = record.eta[k], record.nu[k]
        if compensate:
            given = digital.output(k * h, list(eta), list(nu), list(record.p_d[k]), list(record.p_d_dot[k]),
                                   list(record.p_d_ddot[k]))
            out = given[1]
            digital.step(h, given)
        else:
            if z is None:
                z = np.array(law.initial_filter_state(eta, nu, record.p_d[k], record.p_d_dot[k]))
            out = law.evaluate(eta, nu, record.p_d[k], record.p_d_dot[k], record.p_d_ddot[k], z)
            cmd = (out.theta_d, out.psi_d, out.u_d)
            z = law.advance_filters(z, *cmd, h)
        worst = max(worst, np.abs(tau_fmu - out.tau).max())
        diag = ctrl.get(io.CONTROLLER_DIAGNOSTICS)
        ctrl.step(k * h, h)
    ctrl.free()
    assert worst < 1e-9
    assert diag[0] == pytest.approx(out.u_d, abs=1e-12)


def test_controller_output_follows_its_inputs_without_a_step(fmu_dir):
    """Direct feedthrough: a get after a set returns outputs recomputed from the new inputs."""
    ctrl = Standalone(path(fmu_dir, "BacksteppingController"), "controller")
    s = Spiral()
    p, v, a = s.evaluate(0.0)
    base = controller_inputs([-3, 17, 2, 0, 0, 0], [0] * 6, p, v, a)
    ctrl.initialize(base)
    x1 = ctrl.get(io.TAU)
    ctrl.set({"nu.u": 1.0, "nu_r.u": 1.0})  # (the velocity over ground and through the water)
    x2 = ctrl.get(io.TAU)
    ctrl.free()
    assert x1[0] == pytest.approx(644.17, abs=0.1)  # (the paper's law, without the command feed-forward: 680.09 N)
    assert x2[0] != x1[0]


def test_reference_equals_the_analytic_spiral(fmu_dir):
    ref = Standalone(path(fmu_dir, "SpiralReference"), "reference", {"radius": 25.0, "omega": 0.04})
    ref.initialize()
    spiral = Spiral(radius=25.0, omega=0.04)
    h = 0.1
    worst = 0.0
    for k in range(3001):
        t = k * h
        got = ref.get(io.REFERENCE_OUTPUTS)
        want = np.concatenate(spiral.evaluate(t))
        worst = max(worst, np.abs(got - want).max())
        ref.step(t, h)
    ref.free()
    assert worst < 1e-12


def test_start_values_set_through_the_importer_take_effect(fmu_dir):
    """Parameters set after construction are what the model is built from."""
    heavy = Standalone(path(fmu_dir, "AUVPlant"), "plant", {"X_u": -98.0, "X_uu": 0.0, "eta0.x": 5.0})
    heavy.initialize()
    assert heavy.get(["eta.x"])[0] == 5.0
    heavy.set({"tau.X": 98.0})
    for k in range(2000):
        heavy.step(k * 0.05, 0.05)
    u = heavy.get(["nu.u"])[0]
    heavy.free()
    assert u == pytest.approx(1.0, abs=1e-6)  # X = -X_u u in steady state


def test_two_instances_in_one_process_are_independent(fmu_dir):
    a = Standalone(path(fmu_dir, "AUVPlant"), "a")
    b = Standalone(path(fmu_dir, "AUVPlant"), "b", {"m": 300.0})
    a.initialize()
    b.initialize()
    a.set({"tau.X": 50.0})
    b.set({"tau.X": -20.0})
    for k in range(100):
        a.step(k * 0.05, 0.05)
        b.step(k * 0.05, 0.05)
    ua, ub = a.get(["nu.u"])[0], b.get(["nu.u"])[0]
    a.free()
    b.free()
    model_a, model_b = AUVModel(), AUVModel(CANONICAL.replace(m=300.0))
    xa = rk4_integrate(lambda t, s: model_a.derivative(s, (50.0, 0, 0)), 0, np.zeros(12), 5.0, 0.05)
    xb = rk4_integrate(lambda t, s: model_b.derivative(s, (-20.0, 0, 0)), 0, np.zeros(12), 5.0, 0.05)
    assert ua == pytest.approx(xa[6], abs=1e-12) and ub == pytest.approx(xb[6], abs=1e-12)


@pytest.mark.parametrize("name", FMUS)
def test_state_round_trip_restores_internal_state(fmu_dir, name):
    """get state -> step -> set state -> step gives identical outputs, also through
    serialization; the controller's filter states are part of the state."""
    fmu = Standalone(path(fmu_dir, name), "x", {"eta0.x": -3.0, "eta0.y": 17.0} if name == "AUVPlant" else {})
    md = fmu.inst.md
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    s = Spiral()
    feed = controller_inputs([-3, 17, 2, 0, 0.1, 0], [0.5] + [0] * 5, *s.evaluate(0))
    fmu.initialize({k: v for k, v in feed.items() if k in inputs} or {n: 10.0 for n in inputs})
    h = 0.05
    for k in range(20):
        if name == "BacksteppingController":  # moving inputs, so that the filter states move
            feed = {**feed, "eta.x": -3.0 + 0.1 * k, "eta.psi": 0.02 * k}
            fmu.set(feed)
        fmu.step(k * h, h)
    raw = fmu.inst.fmu
    state = raw.getFMUstate()
    serialized = raw.serializeFMUstate(state)
    fmu.step(20 * h, h)
    fmu.step(21 * h, h)
    first = fmu.get(outputs)
    raw.setFMUstate(state)
    fmu.step(20 * h, h)
    fmu.step(21 * h, h)
    second = fmu.get(outputs)
    state2 = raw.deSerializeFMUstate(serialized)
    raw.setFMUstate(state2)
    fmu.step(20 * h, h)
    fmu.step(21 * h, h)
    third = fmu.get(outputs)
    raw.freeFMUstate(state)
    raw.freeFMUstate(state2)
    fmu.free()
    assert np.array_equal(first, second) and np.array_equal(first, third)
    if name == "BacksteppingController":  # the filters moved, so the round trip had work to do
        assert not np.array_equal(first, fmu_zero_step_outputs(fmu_dir, feed, outputs))


def fmu_zero_step_outputs(fmu_dir, feed, outputs):
    f = Standalone(path(fmu_dir, "BacksteppingController"), "y")
    f.initialize(feed)
    out = f.get(outputs)
    f.free()
    return out


@pytest.mark.parametrize(
    "name, start, match",
    [
        ("AUVPlant", {"X_udot": 500.0}, "the mass matrix M = M_RB + M_A must be positive definite"),
        ("AUVPlant", {"Y_rdot": -20.0}, "the mass matrix must be symmetric"),
        ("AUVPlant", {"eta0.phi": 0.1, "five_dof": True}, "with five_dof = true, eta0.phi and nu0.p must be 0"),
        ("BacksteppingController", {"saturate_error": True, "e_sat": 0.0},
         "e_sat must be > 0 when saturate_error is true, got 0"),
        ("BacksteppingController", {"Z_qdot": 20.0}, "the mass matrix must be symmetric"),
    ],
)
@pytest.mark.parametrize("version", [2, 3])
def test_inconsistent_parameters_fail_initialization_with_a_named_message(request, version, name, start, match):
    """Parameters each valid but inconsistent together: known at ExitInitializationMode."""
    built = request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")
    fmu = Standalone(path(built, name), "bad", start)
    fmu.inst.enter_initialization_mode()
    with pytest.raises(FMUError) as info:
        fmu.inst.exit_initialization_mode()
    fmu.free()
    err = info.value
    assert err.function == f"fmi{version}ExitInitializationMode"
    assert err.status in (f"fmi{version}Error", f"fmi{version}Fatal")
    assert match in str(err)


@pytest.mark.parametrize("version", [2, 3])
def test_non_finite_input_gives_an_error_status_never_nan_outputs(request, version):
    built = request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")
    plant = Standalone(path(built, "AUVPlant"), "plant")
    plant.initialize()
    plant.set({"tau.X": 10.0})
    plant.step(0.0, 0.05)
    before = plant.get(io.PLANT_OUTPUTS)
    saved = getattr(plant.inst.fmu, "getFMUstate" if version == 2 else "getFMUState")()
    plant.set({"tau.X": float("nan")})
    with pytest.raises(FMUError) as info:
        plant.step(0.05, 0.05)
    assert info.value.status == f"fmi{version}Discard" and info.value.function == f"fmi{version}DoStep"
    assert "tau.X" in str(info.value) and "Traceback" in str(info.value)
    after = plant.get(io.PLANT_OUTPUTS)  # the outputs may be read after a discarded step ...
    with pytest.raises(FMUError, match="is not allowed in step failed"):  # ... but not stepped on
        plant.set({"tau.X": 10.0})
    getattr(plant.inst.fmu, "setFMUstate" if version == 2 else "setFMUState")(saved)  # a saved state steps on
    plant.set({"tau.X": 10.0})
    plant.step(0.05, 0.05)
    plant.free()
    assert np.array_equal(before, after) and np.isfinite(after).all()

    ctrl = Standalone(path(built, "BacksteppingController"), "controller")
    p, v, a = Spiral().evaluate(0.0)
    feed = controller_inputs([-3, 17, 2, 0, 0, 0], [0] * 6, p, v, a)
    ctrl.initialize(feed)
    good = ctrl.get(io.CONTROLLER_OUTPUTS)
    ctrl.set({"nu.v": float("inf")})
    bad = ctrl.get(io.CONTROLLER_OUTPUTS)
    with pytest.raises(FMUError) as info:
        ctrl.step(0.0, 0.05)
    ctrl.free()
    assert np.isfinite(bad).all() and np.array_equal(good, bad)
    assert "nu.v" in str(info.value) and info.value.status == f"fmi{version}Discard"


SUBPROCESS = textwrap.dedent(
    """
    import sys
    import numpy as np
    import scipy.integrate  # scipy loaded makes the pythonfmu exit crash most likely
    sys.path.insert(0, {tests!r})
    from fmi_helpers import Standalone, controller_inputs
    fmus = [Standalone({d!r} + '/' + n + '.fmu', n) for n in ('AUVPlant', 'BacksteppingController', 'SpiralReference')]
    for f in fmus:
        f.initialize()
    for k in range(20):
        for f in fmus:
            f.step(k * 0.05, 0.05)
    x = fmus[0].get(['eta.x'])[0]
    for f in fmus:
        f.free()
    print('ok', x)
    """
)


@pytest.mark.slow
def test_processes_that_load_the_fmus_exit_cleanly(fmu_dir):
    """The clean exit: twenty fresh processes load, simulate and free the FMUs; all exit with 0."""
    from pathlib import Path

    code = SUBPROCESS.format(tests=str(Path(__file__).parent), d=str(fmu_dir))
    codes = []
    for _ in range(20):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        codes.append(out.returncode)
        assert "ok" in out.stdout, out.stderr
    assert codes == [0] * 20


GUARD = textwrap.dedent(
    """
    import ctypes, gc, sys
    sys.path.insert(0, {tests!r})
    from cosim.engine.fmi import Fmi2Instance
    messages = []
    for i in range(6):  # refused at the set (m) or at the end of initialization (M not positive definite)
        inst = Fmi2Instance(f"bad{{i}}", {fmu!r})
        inst.instantiate()
        try:
            inst.set_start_values({{"m": -1.0}} if i % 2 else {{"X_udot": 500.0}})
            inst.setup_experiment(0.0)
            inst.enter_initialization_mode()
            inst.exit_initialization_mode()
        except Exception as exc:
            messages.append(str(exc))
        dll = inst.fmu.dll
        dll.fmi2Terminate.argtypes = dll.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
        dll.fmi2Terminate(inst._c)  # what a master that ignores the fatal status does
        dll.fmi2FreeInstance(inst._c)
        gc.collect()
        junk = [dict(a=j, b=[j] * 10) for j in range(20000)]
        gc.collect()
    print("ok", " || ".join(messages))
    """
)


def test_an_importer_that_frees_after_a_failed_initialization_does_not_crash(fmu_dir):
    """pythonfmu releases its references to the slave when an exception leaves a slave method
    and releases them again when the instance is freed. The adapters hold one extra reference
    before raising; without it this process crashed in the garbage collector 3 times in 3."""
    from pathlib import Path

    code = GUARD.format(tests=str(Path(__file__).parent), fmu=str(path(fmu_dir, "AUVPlant")))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.count("fmi2SetReal: vehicle parameter m must be > 0, got -1") == 3
    assert out.stdout.count("initialization failed: the mass matrix M = M_RB + M_A must be positive definite") == 3


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name, changed", [("AUVPlant", {"m": 300.0, "eta0.x": 4.0}),
                                           ("BacksteppingController", {"K.x": 0.3, "compensate_sampling": False}),
                                           ("SpiralReference", {"radius": 31.0})])
def test_reset_returns_an_instance_to_its_start_values(request, version, name, changed):
    """fmi2Reset/fmi3Reset: the parameters set before are back at their start values, the outputs
    have no value until initialization, and the next run equals one of a new instance."""
    folder = request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")
    md = read_model_description(str(path(folder, name)))
    starts = {v.name: v.start for v in md.modelVariables if v.name in changed}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]

    def run(fmu, values=None):
        if values:
            fmu.inst.set_start_values(values)
        fmu.inst.setup_experiment(0.0)
        fmu.initialize({n: 0.1 * (k + 1) for k, n in enumerate(inputs)})
        trace = [fmu.get(outputs)]
        for k in range(20):
            fmu.set({n: 0.1 * (k + 1) * math.sin(k + j) for j, n in enumerate(inputs)})
            fmu.step(k * 0.05, 0.05)
            trace.append(fmu.get(outputs))
        return np.array(trace)

    used = Standalone(path(folder, name), "used")
    changed_run = run(used, changed)
    used.inst.reset()
    reals = [n for n in changed if not isinstance(changed[n], bool)]
    if version == 2:  # no get before initialization mode (the FMI 2.0 state machine)
        with pytest.raises(FMUError, match="fmi2GetReal is not allowed in instantiated"):
            used.get(reals)
        used.inst.setup_experiment(0.0)
        used.inst.enter_initialization_mode()
        assert list(used.get(reals)) == [float(starts[n]) for n in reals]
        used.inst.reset()
    else:
        assert list(used.get(reals)) == [float(starts[n]) for n in reals]
        with pytest.raises(FMUError, match="no value before initialization"):
            used.get(outputs[:1])
        used.inst.reset()  # the refused get was an error: only a reset (or freeing) may follow
    after_reset = run(used)
    used.inst.reset()
    again = run(used, changed)
    used.free()
    fresh = Standalone(path(folder, name), "fresh")
    fresh_run = run(fresh)
    fresh.free()
    assert np.array_equal(after_reset, fresh_run)  # nothing of the run before the reset is left
    assert np.array_equal(again, changed_run)
    assert not np.array_equal(changed_run, fresh_run)


def test_a_process_loading_the_fmus_compiles_none_of_their_modules(fmu_dir, fmi3_dir):
    """Every module an FMU bundles comes with its hash-checked bytecode for this Python, and a
    process that instantiates the FMUs (each unpacked into a fresh folder) uses it."""
    import importlib.util
    import zipfile

    fmus = [path(folder, name) for folder in (fmu_dir, fmi3_dir) for name in FMUS]
    for fmu in fmus:
        with zipfile.ZipFile(fmu) as archive:
            names = set(archive.namelist())
            sources = [n for n in names if n.startswith("resources/") and n.endswith(".py")]
            assert len(sources) > 20
            assert not [n for n in names if n.endswith(".pyc") and "/__pycache__/" not in n]
            for source in sources:
                folder, _, file = source.rpartition("/")
                pyc = archive.read(f"{folder}/__pycache__/{file[:-3]}.{sys.implementation.cache_tag}.pyc")
                assert pyc[:4] == importlib.util.MAGIC_NUMBER and pyc[4:8] == b"\x03\0\0\0", source
                assert pyc[8:16] == importlib.util.source_hash(archive.read(source)), source
    script = textwrap.dedent("""
        import json, sys
        import importlib.machinery as machinery
        compiled = []
        real = machinery.SourceFileLoader.source_to_code
        def counting(self, data, path, *args, **kwargs):
            compiled.append(str(path))
            return real(self, data, path, *args, **kwargs)
        machinery.SourceFileLoader.source_to_code = counting
        sys.path.insert(0, sys.argv[1])
        from fmi_helpers import Standalone, controller_inputs
        for fmu in sys.argv[2:]:
            instance = Standalone(fmu)
            instance.initialize()
            instance.free()
        print(json.dumps(compiled))
    """)
    done = subprocess.run([sys.executable, "-c", script, str(Path(__file__).parent), *map(str, fmus)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    compiled = json.loads(done.stdout.strip().splitlines()[-1])
    assert not [p for p in compiled if "/resources/" in p]  # (the test's own fmi_helpers may compile)


def _live_slaves(model_name, instance_name):
    """The slave objects of the FMU class ``model_name`` for the instance ``instance_name``
    alive in this process (the native layer's loader keeps the classes of the FMUs it imported)."""
    import gc

    classes = [entry[0] for entry in sys._auv_cosim_fmu_loader_1["fmus"].values() if entry[0].__name__ == model_name]
    return [o for o in gc.get_objects() if isinstance(o, tuple(classes)) and o.instance_name == instance_name]


def test_reset_keeps_the_slave_object_and_a_failing_reset_instance_is_reported(fmu_dir):
    """fmi2Reset resets the Python slave in place (its registered variables are kept); if its
    reset_instance() raises, the layer says so as a warning and creates the slave anew."""
    md = read_model_description(str(path(fmu_dir, "SpiralReference")))
    default = float(next(v.start for v in md.modelVariables if v.name == "radius"))
    name = "reset-in-place"
    fmu = Standalone(path(fmu_dir, "SpiralReference"), name, {"radius": default + 11.0})
    fmu.initialize()
    [slave] = _live_slaves("SpiralReference", name)
    slave.marker = "the same object"
    fmu.inst.reset()
    [after] = _live_slaves("SpiralReference", name)
    fmu.inst.setup_experiment(0.0)
    fmu.inst.enter_initialization_mode()  # (FMI 2.0 allows no get before)
    assert after is slave and fmu.get(["radius"])[0] == default

    def broken():
        raise RuntimeError("injected reset failure")

    fmu.inst.set_start_values({"radius": default + 11.0})
    slave.reset_instance = broken
    fmu.inst.reset()
    [new] = [o for o in _live_slaves("SpiralReference", name) if o is not slave]  # (the test still holds the old one)
    assert not hasattr(new, "marker")
    fmu.inst.setup_experiment(0.0)
    fmu.inst.enter_initialization_mode()
    assert fmu.get(["radius"])[0] == default  # the new slave has the start value
    warnings = [text for status, text in fmu.inst.log if status == 1]  # fmi2Warning
    assert any("reset_instance()" in text and "injected reset failure" in text for text in warnings), fmu.inst.log
    del slave, after, new
    fmu.free()


@pytest.mark.parametrize("version", [2, 3])
def test_a_state_saved_while_stepping_steps_on_after_terminate_and_reset(request, version):
    """GetFMUstate while stepping, Terminate, Reset, SetFMUstate: the instance steps on from
    the saved state as it did the first time."""
    folder = request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")
    fmu = Standalone(path(folder, "AUVPlant"), "p", {"eta0.x": 2.0})
    fmu.initialize({"tau.X": 40.0, "tau.N": 3.0})
    for k in range(10):
        fmu.step(k * 0.05, 0.05)
    raw, kind = fmu.inst.fmu, "FMUstate" if version == 2 else "FMUState"
    state = getattr(raw, f"get{kind}")()
    fmu.step(0.5, 0.05)
    first = fmu.get(["eta.x", "eta.y", "nu.u", "nu.r"])
    fmu.inst.terminate()
    fmu.inst.reset()
    getattr(raw, f"set{kind}")(state)
    fmu.step(0.5, 0.05)
    again = fmu.get(["eta.x", "eta.y", "nu.u", "nu.r"])
    getattr(raw, f"free{kind}")(state)
    fmu.free()
    assert np.array_equal(first, again)

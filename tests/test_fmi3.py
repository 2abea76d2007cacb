"""FMI 3.0: the three blocks built with pythonfmu3 from the same adapters, the master on FMI 3.0
and mixed systems, and the clean exit and the caught step exceptions for the FMI 3.0 FMUs."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from controller import Spiral
from cosim.errors import FMUError
from cosim.engine.fmi import Fmi2Instance, Fmi3Instance, instance_for
from cosim.engine.master import Master, RunSettings, SimulationError
from cosim.engine.preflight import check_system
from cosim.spiral.continuous import PARAMETER_TABLES
from cosim.spiral.scenario import spiral_system
from cosim.ssp.archive import read_system
from fmu_src import interface as io

from fmi_helpers import Standalone, controller_inputs

FMUS = ("AUVPlant", "BacksteppingController", "SpiralReference")
COMPONENT = {"AUVPlant": "plant", "BacksteppingController": "controller", "SpiralReference": "reference"}


def path(folder, name):
    return folder / f"{name}.fmu"


def positions(result):
    return np.column_stack([result[f"plant.eta.{c}"] for c in "xyz"])


# ------------------------------------------------------------------------- the FMUs


@pytest.mark.parametrize("name", FMUS)
def test_fmi3_fmus_pass_fmpy_validation(fmi3_dir, name):
    assert validate_fmu(str(path(fmi3_dir, name))) == []


@pytest.mark.parametrize("name", FMUS)
def test_fmi3_model_description_mirrors_fmi2(fmu_dir, fmi3_dir, name):
    """Same variables (plus FMI 3.0's independent ``time``), causalities, units, exact starts
    from the parameter tables, and the same model identifier."""
    md2 = read_model_description(str(path(fmu_dir, name)))
    md3 = read_model_description(str(path(fmi3_dir, name)))
    assert md3.fmiVersion == "3.0" and md3.coSimulation.modelIdentifier == name == md3.modelName
    assert md3.description == md2.description
    v2 = {v.name: v for v in md2.modelVariables}
    v3 = {v.name: v for v in md3.modelVariables}
    assert v3.pop("time").causality == "independent"
    assert list(v3) == list(v2)
    for n, a in v2.items():
        b = v3[n]
        assert (b.causality, b.variability, b.unit, b.description) == (a.causality, a.variability, a.unit, a.description), n
        assert b.type == {"Real": "Float64", "Boolean": "Boolean"}[a.type], n
        if a.causality == "parameter":
            assert str(b.start).lower() == str(a.start).lower(), n
    table = PARAMETER_TABLES[COMPONENT[name]]
    for pname, default, _, _ in table:
        start = v3[pname].start
        assert (start in (True, "true")) == default if isinstance(default, bool) else float(start) == default


def test_one_adapter_serves_both_fmi_versions():
    """The slave classes of both versions are an adapter plus a binding; the scripts hold no
    logic of their own, and a slave of either version computes the same step in plain Python."""
    import fmu_src
    from fmu_src import adapters, auv_plant, auv_plant_fmi3

    for script in Path(fmu_src.__file__).parent.glob("*.py"):
        if script.stem in ("auv_plant", "backstepping_controller", "spiral_reference") or script.stem.endswith("_fmi3"):
            assert "def " not in script.read_text(), script.name
    slaves = [auv_plant.AUVPlant(instance_name="a", resources=None),
              auv_plant_fmi3.AUVPlant(instance_name="b", resources=None)]
    assert all(isinstance(s, adapters.PlantAdapter) for s in slaves)
    results = []
    for s in slaves:
        vr = s._vr
        s._set_floats([vr["eta0.x"], vr["nu0.u"]], [-3.0, 1.0])
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        s._set_floats([vr[n] for n in io.TAU], [50.0, 1.0, -2.0])
        assert s.do_step(0.0, 0.05) and s.do_step(0.05, 0.05)
        results.append(s._get_floats([vr[n] for n in io.PLANT_OUTPUTS]))
    assert results[0] == results[1]
    assert results[0][0] == pytest.approx(-3.0 + 0.1, abs=0.01)


def test_instance_factory_picks_the_class_by_fmi_version(fmu_dir, fmi3_dir):
    assert type(instance_for("p", path(fmu_dir, "AUVPlant"))) is Fmi2Instance
    assert type(instance_for("p", path(fmi3_dir, "AUVPlant"))) is Fmi3Instance


def test_fmi3_plant_standalone_equals_fmi2_plant(fmu_dir, fmi3_dir):
    runs = []
    for folder in (fmu_dir, fmi3_dir):
        plant = Standalone(path(folder, "AUVPlant"), "plant", {"eta0.x": -3.0, "m": 200.0})
        plant.initialize()
        out = [plant.get(io.PLANT_OUTPUTS)]
        for k in range(200):
            plant.set({"tau.X": 60.0 + k, "tau.M": 2.0, "tau.N": -1.0})
            plant.step(k * 0.05, 0.05)
            out.append(plant.get(io.PLANT_OUTPUTS))
        plant.free()
        runs.append(np.array(out))
    assert runs[0][0, 0] == -3.0
    assert np.array_equal(runs[0], runs[1])


def test_fmi3_controller_state_round_trip(fmi3_dir):
    """The complete FMU state with FMI 3.0: get state -> steps -> set state -> the same steps, also through
    serialization, give identical outputs; the filter states are part of the state."""
    ctrl = Standalone(path(fmi3_dir, "BacksteppingController"), "controller")
    p, v, a = Spiral().evaluate(0.0)
    feed = controller_inputs([-3, 17, 2, 0, 0.1, 0], [0.5] + [0] * 5, p, v, a)
    ctrl.initialize(feed)
    h = 0.05
    for k in range(20):
        ctrl.set({**feed, "eta.x": -3.0 + 0.1 * k, "eta.psi": 0.02 * k})
        ctrl.step(k * h, h)
    raw = ctrl.inst.fmu
    state = raw.getFMUState()
    serialized = raw.serializeFMUState(state)
    runs = []
    for restore in (None, state, raw.deserializeFMUState(serialized)):
        if restore is not None:
            raw.setFMUState(restore)
        ctrl.step(20 * h, h)
        ctrl.step(21 * h, h)
        runs.append(ctrl.get(io.CONTROLLER_OUTPUTS))
    ctrl.free()
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


@pytest.mark.parametrize("version", (2, 3))
def test_one_process_instantiates_an_fmu_again_and_again(fmu_dir, fmi3_dir, version):
    """Forty instances in turn each work: the native layer imports the FMU's modules once,
    into a table of the FMU's own, and every instance reuses it. (pythonfmu 0.7.0's binary released one reference to the slave script's module dictionary
    at every fmi2Instantiate, which fmu_src/slave.py compensates for FMUs that keep it.)"""
    folder = fmu_dir if version == 2 else fmi3_dir
    values = []
    for k in range(40):
        fmu = Standalone(path(folder, "SpiralReference"), f"r{k}", {"radius": 1.0 + k})
        fmu.initialize()
        values.append(fmu.get(["p_d.y"])[0])
        fmu.free()
    assert values == [1.0 + k for k in range(40)]  # p_d.y(0) = R


# ------------------------------------------- exceptions in a step for FMI 3.0


def test_fmi3_log_messages_keep_percent_signs(fmi3_dir):
    """FMI 3.0 log text is not a printf format: the slave does not escape '%'."""
    fmu = Standalone(path(fmi3_dir, "SpiralReference"), "ref")
    fmu.initialize()
    with pytest.raises(FMUError) as info:
        fmu.step(0.0, float("nan"))
    fmu.free()
    assert "step size must be a finite number > 0 s, got nan" in str(info.value)
    assert "%%" not in str(info.value)


# ------------------------------------------- clean process exit for FMI 3.0

SUBPROCESS = textwrap.dedent(
    """
    import sys
    import scipy.integrate  # scipy loaded makes the pythonfmu exit crash most likely
    sys.path.insert(0, {tests!r})
    from fmi_helpers import Standalone
    fmus = [Standalone({d3!r} + '/' + n + '.fmu', n) for n in ('AUVPlant', 'BacksteppingController', 'SpiralReference')]
    fmus.append(Standalone({d2!r} + '/AUVPlant.fmu', 'fmi2_plant'))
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
def test_processes_that_load_fmi3_and_fmi2_fmus_exit_cleanly(fmu_dir, fmi3_dir):
    """The clean exit with pythonfmu3 libraries (and a pythonfmu one in the same process): twenty
    fresh processes load, simulate and free the FMUs; all exit with 0."""
    code = SUBPROCESS.format(tests=str(Path(__file__).parent), d3=str(fmi3_dir), d2=str(fmu_dir))
    codes = []
    for _ in range(20):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        codes.append(out.returncode)
        assert "ok" in out.stdout, out.stderr
    assert codes == [0] * 20


VALGRIND_SCRIPT = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {tests!r})
    from fmi_helpers import Standalone
    f = Standalone({fmu!r}, 'reference')
    f.initialize()
    f.step(0.0, 0.05)
    f.free()
    print('ran')
    """
)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_no_use_after_free_at_exit_of_a_python_host(fmi3_dir, tmp_path):
    """pythonfmu3's library destructor read freed memory in ``finalizePythonInterpreter``
    during ``_dl_fini`` (six invalid reads at exit); the project's native layer never
    finalizes Python, and valgrind reports no invalid access in a Python host either."""
    log = tmp_path / "valgrind.txt"
    code = VALGRIND_SCRIPT.format(tests=str(Path(__file__).parent), fmu=str(path(fmi3_dir, "SpiralReference")))
    suppressions = Path(__file__).parent / "hosts" / "valgrind.supp"  # one report inside ld.so
    proc = subprocess.run(["valgrind", "--undef-value-errors=no", f"--suppressions={suppressions}",
                           f"--log-file={log}", sys.executable, "-c", code],
                          env={**os.environ, "PYTHONMALLOC": "malloc"}, capture_output=True, text=True, timeout=600)
    assert (proc.returncode, proc.stdout.strip()) == (0, "ran"), proc.stderr
    report = log.read_text()
    assert "ERROR SUMMARY" in report
    assert re.findall(r"Invalid (?:read|write|free)[^\n]*", report) == [], report[-6000:]


# ------------------------------------------------------------------------- the master

_runs: dict = {}


def cosim(system, key, h=0.05, algorithm="gauss-seidel"):
    if (key, h, algorithm) not in _runs:
        _runs[key, h, algorithm] = Master(system, RunSettings(step=h, stop_time=300.0, algorithm=algorithm)).run()
    return _runs[key, h, algorithm]


@pytest.mark.slow
@pytest.mark.parametrize("h, algorithm", [(0.05, "gauss-seidel"), (0.1, "jacobi")])
def test_spiral_with_fmi3_fmus_matches_the_fmi2_run(fmu_dir, fmi3_dir, h, algorithm):
    """Measured: identical to the last bit in both algorithms (the same Python runs behind
    both FMI versions); asserted to 1e-9 m."""
    fmi2 = cosim(spiral_system(fmu_dir), "fmi2", h, algorithm)
    fmi3 = cosim(spiral_system(fmi3_dir), "fmi3", h, algorithm)
    assert fmi2.completed and fmi3.completed and fmi3.steps == round(300 / h)
    assert fmi3.columns == fmi2.columns
    assert np.abs(positions(fmi3.result) - positions(fmi2.result)).max() < 1e-9
    assert np.abs(fmi3.result["controller.tau.X"] - fmi2.result["controller.tau.X"]).max() < 1e-7


def test_mixed_system_fmi3_controller_fmi2_plant_gives_the_same_result(fmu_dir, fmi3_dir):
    mixed = spiral_system(fmu_dir).replace_component("controller", path(fmi3_dir, "BacksteppingController"))
    versions = {c.name: read_model_description(str(mixed.source_path(c.name))).fmiVersion for c in mixed.components}
    assert versions == {"plant": "2.0", "controller": "3.0", "reference": "2.0", "current": "2.0"}
    # one interpreter serves both kinds of FMU: they must ship identical packages
    assert check_system(mixed, validate_fmus=True) == []
    run = cosim(mixed, "mixed")
    fmi2 = cosim(spiral_system(fmu_dir), "fmi2")
    assert run.completed
    assert np.abs(positions(run.result) - positions(fmi2.result)).max() < 1e-9


def test_mixed_system_fmi3_plant_and_reference_fmi2_controller(fmu_dir, fmi3_dir):
    mixed = spiral_system(fmi3_dir).replace_component("controller", path(fmu_dir, "BacksteppingController"))
    run = Master(mixed, RunSettings(step=0.05, stop_time=20.0)).run()
    fmi2 = cosim(spiral_system(fmu_dir), "fmi2")
    n = len(run.result)
    assert np.abs(positions(run.result) - positions(fmi2.result)[:n]).max() < 1e-9


def test_fmi3_spiral_ssp_references_the_fmi3_fmus(fmi3_dir):
    system = read_system(fmi3_dir / "spiral.ssp")
    for c in system.components:
        assert read_model_description(str(system.source_path(c.name))).fmiVersion == "3.0"
    run = Master(system, RunSettings(step=0.05, stop_time=1.0)).run()
    assert run.result["plant.eta.x"][0] == -3.0 and run.result["plant.eta.y"][0] == 17.0
    assert run.result["controller.e.x"][0] == -3.0


def test_fmi3_failure_at_initialization_is_reported_like_fmi2(fmi3_dir):
    system = spiral_system(fmi3_dir).with_parameters({"plant.X_udot": 500.0})  # M not positive definite
    with pytest.raises(SimulationError) as info:
        Master(system, RunSettings(step=0.05, stop_time=1.0)).run()
    text = str(info.value)
    assert "component 'plant' (AUVPlant.fmu)" in text and "fmi3ExitInitializationMode" in text
    assert "the mass matrix M = M_RB + M_A must be positive definite" in text
    assert info.value.partial.steps == 0


def test_mixed_system_failure_mid_run_keeps_results(fmi3_dir, faulty_plant):
    """An FMI 2.0 plant that fails at t = 1 s among FMI 3.0 components: the run stops, names
    FMU, function and time, keeps what it recorded and frees the FMI 3.0 instances."""
    system = spiral_system(fmi3_dir).replace_component("plant", faulty_plant)
    with pytest.raises(SimulationError) as info:
        Master(system, RunSettings(step=0.05, stop_time=10.0)).run()
    text = str(info.value)
    assert "FaultyPlant.fmu" in text and "fmi2DoStep" in text and "t = 1.0 s" in text
    assert info.value.partial.steps == 20 and len(info.value.partial.result) == 21
    again = Master(spiral_system(fmi3_dir), RunSettings(step=0.05, stop_time=1.0)).run()
    assert again.completed


def test_a_start_time_pythonfmu3_cannot_honour_is_refused_before_the_run(fmu_dir, fmi3_dir):
    from cosim.errors import SystemCheckError

    system = spiral_system(fmu_dir).replace_component("reference", fmi3_dir / "SpiralReference.fmu")
    with pytest.raises(SystemCheckError, match="component 'reference': start time 10.0 s"):
        Master(system, RunSettings(step=0.05, stop_time=20.0, start_time=10.0))
    assert Master(spiral_system(fmu_dir), RunSettings(step=0.05, stop_time=20.0, start_time=10.0)).n == 200

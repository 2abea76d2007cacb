"""The project's artefacts in third-party masters, and the native C plant in place of the Python one.

Everything here runs the 300-s spiral at h = 0.05 s (6000 communication steps) on built
artefacts: ``spiral.ssp`` as ``auv-cosim build`` writes it, and the same system with
``AUVPlantC.fmu`` as ``plant``. libcosim and ecos run in isolated worker processes
(:mod:`cosim.interop.runners`), the project's master and the standalone FMU runs in one process of
their own (:func:`project_runs`); no FMU is loaded into pytest's process by a test that
involves a third-party tool. The ``auv-cosim`` command is called through ``cosim.cli.commands.main``,
as ``tests/test_cli.py`` does.

How the tools' rows line up with the project's (``cosim/interop/runners.py`` has the semantics; the
checks below make each alignment explicit):

* Row ``k`` is communication point ``t_k = k*h`` in all three; row 0 is the state after
  initialization. libcosim's time is integer nanoseconds, so its ``time`` is ``k*h`` to
  round-off. ecos's time is a running float sum ``t += h``; it drifts from ``k*h`` (by
  3.4e-11 s at 300 s) and is also the ``currentCommunicationPoint`` it passes, so the
  reference FMU evaluates p_d at the drifted time. Rows are matched by index, not by time
  stamp, and that drift is all that separates ecos's trajectory from the others.
* Plant outputs (no feedthrough): the state after the step to ``t_k`` in all three.
* The plant's inputs ``tau``: libcosim reports at row ``k`` the value used over
  ``[t_{k-1}, t_k]``, ecos the value that will be used over ``[t_k, t_{k+1}]``. The project's
  master records only outputs; its ``controller.tau`` at row ``k`` is what the plant receives
  over ``[t_k, t_{k+1}]``: libcosim's row ``k+1``, ecos's row ``k``.
* The controller's ``tau`` outputs (direct feedthrough): libcosim reports the value its
  consumers receive, as the project's master does; ecos reports them re-evaluated after the
  next inputs are set, which is not what the plant receives, so they are not compared.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import interop_setup as setup
import numpy as np
import pytest

from cosim.cli.commands import main
from cosim.interop.runners import run_ecos, run_libcosim
from cosim.engine.results import read_csv
from cosim.spiral.scenario import spiral_system
from cosim.ssp.archive import write_ssp
from fmu_src.interface import ETA, NU, TAU, V_C
from cosim.build.native_plant import build_native_plant, native_compiler_available

# slow: the third-party masters' runs and the native builds
pytestmark = pytest.mark.slow

STEP = 0.05
STOP = 300.0
STEPS = 6000
ROWS = STEPS + 1
POSITION = tuple(f"plant.{n}" for n in ETA[:3])
PLANT_OUTPUTS = tuple(f"plant.{n}" for n in ETA + NU)
PLANT_INPUTS = tuple(f"plant.{n}" for n in TAU)
CONTROLLER_TAU = tuple(f"controller.{n}" for n in TAU)
P_D = ("reference.p_d.x", "reference.p_d.y", "reference.p_d.z")
RECORD = PLANT_OUTPUTS + PLANT_INPUTS + CONTROLLER_TAU + P_D
CURRENT = tuple(f"plant.{n}" for n in V_C)
#: The agreement the issue asks for, in position (m).
POSITION_TOL = 1e-6
#: Standalone AUVPlantC against AUVPlant under the same tau(t), in position (m).
STANDALONE_TOL = 1e-9
REPO = Path(__file__).resolve().parent.parent
TESTS = Path(__file__).resolve().parent


def python_env() -> dict[str, str]:
    """This environment with the repository and the tests folder first on PYTHONPATH."""
    paths = [str(REPO), str(TESTS)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return dict(os.environ, PYTHONPATH=os.pathsep.join(paths))


def max_difference(a: np.ndarray, b: np.ndarray, names) -> float:
    return max(float(np.abs(a[n] - b[n]).max()) for n in names)


def final_error(result: np.ndarray) -> float:
    """|e| at the last row: plant position minus the reference at the same row."""
    return float(np.sqrt(sum((result[p][-1] - result[d][-1]) ** 2 for p, d in zip(POSITION, P_D))))


def assert_every_point_agrees(tool: np.ndarray, ours: np.ndarray, label: str) -> None:
    """The plant's position at every communication point, row by row, to POSITION_TOL."""
    assert len(tool) == len(ours) == ROWS, label
    for name in POSITION:
        np.testing.assert_allclose(tool[name], ours[name], rtol=0, atol=POSITION_TOL, err_msg=f"{label}: {name}")


# ---------------------------------------------------------------------- artefacts and runs


@pytest.fixture(scope="module")
def libcosim_runtime():
    return setup.require(setup.ensure_libcosim_runtime)


@pytest.fixture(scope="module")
def ecos_runtime():
    return setup.require(setup.ensure_ecos_runtime)


@pytest.fixture(scope="module")
def native_plant(tmp_path_factory) -> Path:
    if not native_compiler_available():
        pytest.skip("no C compiler (gcc) on the PATH: AUVPlantC.fmu cannot be built")
    return build_native_plant(tmp_path_factory.mktemp("native-plant"))


@pytest.fixture(scope="module")
def native_ssp(fmu_dir, native_plant, tmp_path_factory) -> Path:
    """The spiral system with AUVPlantC.fmu as ``plant``, packed like spiral.ssp."""
    system = spiral_system(fmu_dir).replace_component("plant", native_plant)
    return write_ssp(system, tmp_path_factory.mktemp("native-ssp") / "spiral_native.ssp")


#: The run in a current that every master runs from the same file: 0.5 m/s toward the east.
IN_CURRENT = {"current.speed": 0.5, "current.direction": 1.5707963267948966}


@pytest.fixture(scope="module")
def current_ssp(fmu_dir, tmp_path_factory) -> Path:
    """The spiral system in a current of 0.5 m/s toward the east, packed like spiral.ssp."""
    system = spiral_system(fmu_dir).with_parameters(IN_CURRENT)
    return write_ssp(system, tmp_path_factory.mktemp("current-ssp") / "spiral_current.ssp")


#: The project's side, in a process of its own: the master on each SSP file with both
#: algorithms, then each plant FMU alone under the tau that the Gauss-Seidel run with the
#: pythonfmu plant gave it (row k of controller.tau is the plant's input over [t_k, t_k+1]).
#: Arguments: step, stop time, output file, then (plant, SSP file, plant FMU) triples.
PROJECT_RUNS = textwrap.dedent("""
    import sys
    import numpy as np
    from fmi_helpers import Standalone
    from cosim.engine.master import RunSettings, run_system
    from cosim.spiral.scenario import NOMINAL_BINDINGS
    from cosim.ssp.archive import read_ssp
    from fmu_src.interface import ETA, NU, TAU

    step, stop, out = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    plants = [sys.argv[i:i + 3] for i in range(4, len(sys.argv), 3)]
    runs = {}
    for plant, ssp, _ in plants:
        for algorithm in ("jacobi", "gauss-seidel"):
            settings = RunSettings(step=step, stop_time=stop, algorithm=algorithm)
            runs[f"{algorithm.replace('-', '_')}_{plant}"] = run_system(read_ssp(ssp), settings).result
    recorded = runs["gauss_seidel_python"]
    tau = np.column_stack([recorded[f"controller.{n}"] for n in TAU])[:-1]
    x0 = {k.removeprefix("plant."): v for k, v in NOMINAL_BINDINGS.items() if k.startswith("plant.")}
    for plant, _, fmu in plants:
        instance = Standalone(fmu, "plant", start_values=x0)
        try:
            instance.initialize()
            states = [instance.get(ETA + NU)]
            for k, row in enumerate(tau):
                instance.set(dict(zip(TAU, row)))
                instance.step(k * step, step)
                states.append(instance.get(ETA + NU))
        finally:
            instance.free()
        runs[f"standalone_{plant}"] = np.array(states)
    np.savez(out, tau=tau, **runs)
""")


@pytest.fixture(scope="module")
def project_runs(request, fmu_dir, spiral_ssp, tmp_path_factory) -> dict[str, np.ndarray]:
    """``{jacobi,gauss_seidel}_{python,current,native}``: master results (``current``: the
    pythonfmu plant in :data:`IN_CURRENT`); ``standalone_{python,current,native}``:
    (ROWS, 12) plant states; ``tau``: the (STEPS, 3) inputs of the standalone runs. The
    ``native`` ones only where AUVPlantC.fmu can be built (its tests need ``native_plant``)."""
    out = tmp_path_factory.mktemp("project-runs") / "runs.npz"
    args = [STEP, STOP, out, "python", spiral_ssp, fmu_dir / "AUVPlant.fmu",
            "current", request.getfixturevalue("current_ssp"), fmu_dir / "AUVPlant.fmu"]
    if native_compiler_available():
        args += ["native", request.getfixturevalue("native_ssp"), request.getfixturevalue("native_plant")]
    proc = subprocess.run([sys.executable, "-c", PROJECT_RUNS, *map(str, args)], capture_output=True,
                          text=True, timeout=600, env=python_env(), check=False)
    assert out.exists(), proc.stderr[-3000:]
    with np.load(out) as data:
        return {name: data[name] for name in data.files}


@pytest.fixture(scope="module")
def libcosim_python(libcosim_runtime, spiral_ssp):
    return run_libcosim(spiral_ssp, STEP, STOP, RECORD)


@pytest.fixture(scope="module")
def ecos_python(ecos_runtime, spiral_ssp):
    # ecos applies the ParameterSet named at initialization: run_ecos passes the SSD's only
    # one, "initialValues"; run_ecos's check that every binding was applied guards that
    return run_ecos(spiral_ssp, STEP, STOP, RECORD)


@pytest.fixture(scope="module")
def libcosim_current(libcosim_runtime, current_ssp):
    return run_libcosim(current_ssp, STEP, STOP, RECORD + CURRENT)


@pytest.fixture(scope="module")
def ecos_current(ecos_runtime, current_ssp):
    return run_ecos(current_ssp, STEP, STOP, RECORD + CURRENT)


@pytest.fixture(scope="module")
def libcosim_native(libcosim_runtime, native_ssp):
    return run_libcosim(native_ssp, STEP, STOP, RECORD)


@pytest.fixture(scope="module")
def ecos_native(ecos_runtime, native_ssp):
    return run_ecos(native_ssp, STEP, STOP, RECORD)


# ---------------------------------------------------------------------- spiral.ssp unchanged


def test_spiral_ssp_in_libcosim_agrees_with_the_jacobi_master_at_every_point(libcosim_python, project_runs):
    lc, ours = libcosim_python, project_runs["jacobi_python"]
    k = np.arange(ROWS)
    # time: integer nanoseconds, so k*h to round-off, as the master's tick count
    np.testing.assert_allclose(lc["time"], k * STEP, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours["time"], k * STEP, rtol=0, atol=1e-12)
    assert_every_point_agrees(lc, ours, "libcosim")
    # the controller's output as its consumers receive it: the same convention as ours
    for name in CONTROLLER_TAU:
        np.testing.assert_allclose(lc[name], ours[name], rtol=1e-9, atol=1e-9, err_msg=name)
    # the plant's input at row k+1 is the one used over [t_k, t_k+1]; at row 0 the one that
    # initialization propagated, which is also used over [t_0, t_1]
    for inp, out in zip(PLANT_INPUTS, CONTROLLER_TAU):
        used = np.concatenate((ours[out][:1], ours[out][:-1]))
        np.testing.assert_allclose(lc[inp], used, rtol=1e-9, atol=1e-9, err_msg=inp)
    # both are Jacobi: the Gauss-Seidel trajectory is 0.09 mm away, far beyond the tolerance
    assert max_difference(project_runs["gauss_seidel_python"], ours, POSITION) > 1e-5
    assert final_error(lc) == pytest.approx(final_error(ours), abs=POSITION_TOL)
    # the controller detects the step of input delay and compensates it: 2.6e-6 m at h = 0.05 s (the paper's law 9.3e-5 m)
    assert final_error(lc) == pytest.approx(2.62e-6, rel=0.02)  # Jacobi, the default controller


def test_spiral_ssp_in_ecos_agrees_with_the_jacobi_master_at_every_point(ecos_python, project_runs):
    ec, ours = ecos_python, project_runs["jacobi_python"]
    k = np.arange(ROWS)
    # time: ecos's running sum t += h drifts from k*h; rows are aligned by index
    drift = np.abs(ec["time"] - k * STEP)
    assert drift.max() <= 1e-9 and drift[-1] > 0.0
    assert_every_point_agrees(ec, ours, "ecos")
    # the reference is evaluated at ecos's drifted time: p_d differs by that drift times |p_d'|
    assert max_difference(ec, ours, P_D) <= 1e-9
    # the plant's input at row k is the one used over [t_k, t_k+1], what our row k records
    for inp, out in zip(PLANT_INPUTS, CONTROLLER_TAU):
        np.testing.assert_allclose(ec[inp], ours[out], rtol=1e-9, atol=1e-9, err_msg=inp)
    # its controller.tau is re-evaluated from the next inputs: not the value the plant receives
    # (6.7e-3 N apart at the end with sampling compensation, which the controller holds to the
    # output read before the inputs changed)
    assert np.abs(ec["controller.tau.X"] - ec["plant.tau.X"]).max() > 1e-3
    assert final_error(ec) == pytest.approx(final_error(ours), abs=POSITION_TOL)


@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
def test_the_same_file_in_a_current_runs_in_both_tools_as_in_the_jacobi_master(tool, request, project_runs):
    """The system in 0.5 m/s toward the east, from one SSP file: the current component's
    bindings reach the tool's OceanCurrent, the plant receives the current (its v_c inputs),
    and the track is the project's Jacobi master's at every point; the default controller
    holds it within 5 mm after 100 s where the paper's law is a metre off."""
    result, ours = request.getfixturevalue(f"{tool}_current"), project_runs["jacobi_current"]
    assert_every_point_agrees(result, ours, f"{tool} in a current")
    np.testing.assert_allclose(result["plant.v_c.y"], 0.5, rtol=0, atol=1e-15)
    assert np.abs(result["plant.v_c.x"]).max() < 1e-15
    e = np.sqrt(sum((result[p] - result[d]) ** 2 for p, d in zip(POSITION, P_D)))
    late = e[np.arange(ROWS) * STEP >= 100.0].max()
    assert 2e-5 < late < 1e-4  # measured 37 um (the Gauss-Seidel master: 59 um; 4.3 mm without the feed-forward)
    assert final_error(result) == pytest.approx(final_error(ours), abs=POSITION_TOL)


# ---------------------------------------------------------------------- the native C plant in the loop


def test_controller_drives_the_native_plant_in_libcosim_as_in_the_master(libcosim_native, libcosim_python,
                                                                         project_runs):
    lc, ours = libcosim_native, project_runs["jacobi_native"]
    assert_every_point_agrees(lc, ours, "libcosim, AUVPlantC")
    for name in CONTROLLER_TAU:
        np.testing.assert_allclose(lc[name], ours[name], rtol=1e-9, atol=1e-9, err_msg=name)
    # the same result as with the pythonfmu plant, in libcosim and in the master
    assert max_difference(lc, libcosim_python, PLANT_OUTPUTS) <= 1e-9
    assert max_difference(ours, project_runs["jacobi_python"], PLANT_OUTPUTS) <= 1e-9


def test_controller_drives_the_native_plant_in_ecos_as_in_the_master(ecos_native, ecos_python, project_runs):
    assert_every_point_agrees(ecos_native, project_runs["jacobi_native"], "ecos, AUVPlantC")
    assert max_difference(ecos_native, ecos_python, PLANT_OUTPUTS) <= 1e-9


def test_gauss_seidel_master_with_the_native_plant_equals_the_pythonfmu_plant(native_plant, project_runs):
    native, python = project_runs["gauss_seidel_native"], project_runs["gauss_seidel_python"]
    assert len(native) == len(python) == ROWS
    for name in PLANT_OUTPUTS + CONTROLLER_TAU:
        np.testing.assert_allclose(native[name], python[name], rtol=0, atol=1e-9, err_msg=name)
    assert final_error(native) == pytest.approx(2.59e-6, rel=0.05)  # compensated sampled-data bias, h = 0.05 s


def test_native_plant_alone_matches_the_pythonfmu_plant_under_the_same_tau(native_plant, project_runs):
    """AUVPlantC.fmu and AUVPlant.fmu, each alone, fed the tau(t) of the spiral co-simulation."""
    native, python = project_runs["standalone_native"], project_runs["standalone_python"]
    tau = project_runs["tau"]
    assert tau.shape == (STEPS, 3) and native.shape == python.shape == (ROWS, 12)
    # the tau is right: the pythonfmu plant alone retraces its own co-simulated trajectory
    loop = project_runs["gauss_seidel_python"]
    assert np.abs(python - np.column_stack([loop[n] for n in PLANT_OUTPUTS])).max() <= 1e-12
    assert np.abs(native[:, :3] - python[:, :3]).max() <= STANDALONE_TOL  # position [m]
    assert np.abs(native[:, 3:] - python[:, 3:]).max() <= STANDALONE_TOL  # angles, velocities
    # not a trivial input: the full thrust range and a 20-m spiral
    assert np.ptp(tau[:, 0]) > 500.0 and np.abs(python[:, 0]).max() > 19.0


# ---------------------------------------------------------------------- the command line


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_run_with_the_native_plant_gives_the_pythonfmu_plants_final_error(spiral_ssp, native_plant, tmp_path,
                                                                          capsys):
    common = ["run", "--system", spiral_ssp, "--no-plot"]
    code, _, err = run_cli([*common, "--out", tmp_path / "python"], capsys)
    assert code == 0, err
    code, out, err = run_cli([*common, "--replace", f"plant={native_plant}", "--out", tmp_path / "native"], capsys)
    assert code == 0, err
    assert "6000 steps of 0.05 s (gauss-seidel)" in out
    python, native = (json.loads((tmp_path / p / "summary.json").read_text()) for p in ("python", "native"))
    assert native["final_error_m"] == pytest.approx(python["final_error_m"], abs=1e-6)
    assert native["final_error_m"] == pytest.approx(2.59e-6, rel=0.05)
    rows = {p: read_csv(tmp_path / p / "results.csv", PLANT_OUTPUTS) for p in ("python", "native")}
    assert len(rows["native"]) == ROWS
    assert max_difference(rows["native"], rows["python"], PLANT_OUTPUTS) <= 1e-9


@pytest.mark.skipif(not native_compiler_available(), reason="no C compiler (gcc) on the PATH")
def test_build_writes_the_native_plant(tmp_path, capsys):
    out = tmp_path / "fmus"
    code, stdout, err = run_cli(["build", "--out", out], capsys)
    assert code == 0, err
    assert f"wrote {out / 'AUVPlantC.fmu'}" in stdout and "not built" not in stdout
    for name in ("AUVPlant.fmu", "BacksteppingController.fmu", "SpiralReference.fmu", "spiral.ssp",
                 "AUVPlantC.fmu"):
        assert (out / name).is_file(), name
    code, stdout, err = run_cli(["validate", out / "AUVPlantC.fmu"], capsys)
    assert (code, stdout.strip()) == (0, f"{out / 'AUVPlantC.fmu'}: valid"), err


def test_build_without_a_compiler_says_why_and_builds_the_rest(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent")
    out = tmp_path / "fmus"
    code, stdout, err = run_cli(["build", "--out", out], capsys)
    assert code == 0, err
    assert "AUVPlantC.fmu not built: no C compiler found: '/nonexistent' (CC) is not on the PATH" in stdout
    # the Python FMUs keep pythonfmu's binary, and the build says so once (FMI 2.0 set)
    assert err.count("the project's native FMI layer is not built (no C compiler found") == 1, err
    assert not (out / "AUVPlantC.fmu").exists()
    for name in ("AUVPlant.fmu", "BacksteppingController.fmu", "SpiralReference.fmu", "spiral.ssp"):
        assert f"wrote {out / name}" in stdout and (out / name).is_file(), name


@pytest.mark.parametrize("plant", ["AUVPlant", "AUVPlantC"])
def test_an_invalid_plant_parameter_fails_the_run_naming_it(plant, spiral_ssp, request, tmp_path, capsys):
    """``--param plant.m=-1``: the FMU refuses it with an error status and a logged message,
    which the master passes on: the C plant at initialization with fmi2Error, the Python plant
    in the fmi2SetReal that sets it (the native layer turns its exception into fmi2Error)."""
    replace = ["--replace", f"plant={request.getfixturevalue('native_plant')}"] if plant == "AUVPlantC" else []
    code, _, err = run_cli(["run", "--system", spiral_ssp, *replace, "--param", "plant.m=-1",
                            "--stop-time", "1", "--no-plot", "--out", tmp_path], capsys)
    assert code != 0
    if plant == "AUVPlantC":
        assert "component 'plant' (AUVPlantC.fmu): fmi2ExitInitializationMode returned fmi2Error at t = 0.0 s" in err
    else:
        assert "component 'plant' (AUVPlant.fmu): fmi2SetReal returned fmi2Error" in err
    assert "vehicle parameter m must be > 0, got -1" in err

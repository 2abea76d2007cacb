"""The Python FMUs in hosts that are not this project's Python: minimal C importers for FMI 2.0
and FMI 3.0 co-simulation (tests/hosts/fmi2_host.c, fmi3_host.c) and a fresh virtualenv
that holds FMPy alone (no scipy, no numpy of the project's, not this project).

What is checked:

* each FMU loads, runs, unloads and exits cleanly in the C hosts, 20 runs in a row, also
  through load/unload cycles in one process, with no environment set for it (and a foreign
  PYTHONHOME/PYTHONPATH that must not matter); valgrind sees no invalid access;
* each FMU runs the code it bundles whatever else the process loaded: the FMI 2.0 and 3.0
  plant, two plants whose code differs by a marker constant, a foreign pythonfmu FMU with
  its own ``controller`` and ``auv_model`` modules, a host that imported the project's own
  packages, in every order;
* an FMU whose Python code needs a module that is not there fails to instantiate, and the
  host's logger is told the module, the interpreter and the fix.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from itertools import permutations
from pathlib import Path

import pytest
from lxml import etree

import fmu_factory
from controller.reference import Spiral, reference_table
from cosim.build import compiler, native_layer
from cosim.build.native_layer import install_layer

HOSTS = Path(__file__).parent / "hosts"
FOREIGN = Path(__file__).parent / "fmus" / "foreign"
MODELS = ("AUVPlant", "BacksteppingController", "SpiralReference")
STEPS = 200  # of 0.05 s
RUNS = 20

# slow: the C hosts and the unpacked FMUs they load take about 25 s to make
pytestmark = [pytest.mark.skipif(not compiler.compiler_available(), reason="no C compiler (gcc) on the PATH"),
              pytest.mark.slow]


# ----------------------------------------------------------------------------- helpers


@pytest.fixture(scope="session")
def c_hosts() -> dict[int, Path]:
    """FMI version -> the compiled C host program."""
    headers = compiler.fmi_headers()
    return {
        v: compiler.compile_executable(
            f"fmi{v}_host", [HOSTS / f"fmi{v}_host.c"], flags=["-Wall", "-Wextra", "-Werror"],
            include_dirs=[headers, HOSTS], libraries=["-ldl"],
            depends=[*sorted(headers.glob(f"fmi{v}*.h")), HOSTS / "file_uri.h", HOSTS / "host_args.h"])
        for v in (2, 3)
    }


def host_env(**extra: str) -> dict[str, str]:
    """The test's environment without anything Python-related: a host sets nothing for the FMUs."""
    drop = ("PYTHONPATH", "PYTHONHOME", "PYTHONEXECUTABLE", "LD_PRELOAD", "VIRTUAL_ENV", "AUV_COSIM_LIBPYTHON")
    return {k: v for k, v in os.environ.items() if k not in drop} | extra


@dataclass(frozen=True)
class Unpacked:
    version: int
    library: Path
    resources: Path
    token: str
    refs: dict[str, int]


def unpack(fmu: Path, dest: Path) -> Unpacked:
    shutil.rmtree(dest, ignore_errors=True)
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(dest)
    root = etree.parse(str(dest / "modelDescription.xml")).getroot()
    version = 3 if root.get("fmiVersion").startswith("3") else 2
    identifier = root.find("CoSimulation").get("modelIdentifier")
    folder = "linux64" if version == 2 else "x86_64-linux"
    refs = {v.get("name"): int(v.get("valueReference")) for v in root.find("ModelVariables")
            if isinstance(v.tag, str)}
    token = root.get("guid") if version == 2 else root.get("instantiationToken")
    return Unpacked(version, dest / "binaries" / folder / f"{identifier}.so", dest / "resources", token, refs)


def run_host(hosts, fmu: Unpacked, names, *, cycles=1, steps=STEPS, env=None, wrapper=(), start=None):
    sets = [f"{fmu.refs[n]}={v!r}" for n, v in (start or {}).items()]  # set in initialization mode
    argv = [*wrapper, str(hosts[fmu.version]), str(fmu.library), str(fmu.resources), fmu.token, str(cycles),
            str(steps), *sets, *(str(fmu.refs[n]) for n in names)]
    return subprocess.run(argv, capture_output=True, text=True, env=env or host_env(), timeout=600)


def printed_values(stdout: str) -> list[list[float]]:
    """One list of values per cycle from the host's "t=... vrN=value ..." lines."""
    return [[float(x) for x in re.findall(r"vr\d+=(\S+)", line)] for line in stdout.splitlines()
            if line.startswith("t=")]


#: outputs printed per FMU (FMI 2.0 and 3.0 share the names)
OUTPUTS = {
    "AUVPlant": ["eta.x", "eta.z", "nu.u"],
    "BacksteppingController": ["tau.X", "tau.M", "tau.N"],
    "SpiralReference": ["p_d.x", "p_d.y", "p_d.z"],
}


def fmu_path(folder: Path, model: str) -> Path:
    return folder / f"{model}.fmu"


@pytest.fixture(scope="session")
def unpacked(fmu_dir, fmi3_dir, tmp_path_factory):
    """(version, model) -> the FMU unpacked once for the C hosts."""
    root = tmp_path_factory.mktemp("unpacked")
    return {(v, m): unpack(fmu_path(folder, m), root / f"{m}{v}")
            for v, folder in ((2, fmu_dir), (3, fmi3_dir)) for m in MODELS}


def _spiral_at(t: float) -> list[float]:
    spiral = Spiral(**{name: default for name, default, _, _ in reference_table()})
    p, _, _ = spiral.evaluate(t)
    return list(p)


# ------------------------------------------------------------------------- C hosts


@pytest.mark.parametrize("version", (2, 3))
def test_the_fmus_ship_the_layer_and_no_sources_of_pythonfmus_binary(fmu_dir, fmi3_dir, version):
    """The Linux binary of each FMU is the layer (pythonfmu3 puts the C++ sources of its own
    binary into sources/, which an importer that builds from sources would compile instead)."""
    for model in MODELS:
        fmu = fmu_path(fmu_dir if version == 2 else fmi3_dir, model)
        with zipfile.ZipFile(fmu) as archive:
            names = archive.namelist()
            library = archive.read(f"binaries/{'linux64' if version == 2 else 'x86_64-linux'}/{model}.so")
        assert [n for n in names if n.startswith("sources/")] == [], fmu
        assert library == native_layer.compile_layer(version).read_bytes()


def test_building_with_a_python_without_shared_libpython_warns(fmu_dir, tmp_path, monkeypatch):
    """A Python built without --enable-shared (no libpython to record; simulated here): the
    layer is installed, with a warning naming the FMU, what hosts without Python lose and the fix."""
    fmu = tmp_path / "AUVPlant.fmu"
    shutil.copy(fmu_path(fmu_dir, "AUVPlant"), fmu)
    monkeypatch.setattr(native_layer, "_libpython", lambda: "")
    with pytest.warns(native_layer.NoLibpythonWarning, match=r"AUVPlant\.fmu: the Python building it .* has no "
                      r"shared libpython .* a host without Python cannot start Python for it \(fix: "):
        assert install_layer(fmu)
    with zipfile.ZipFile(fmu) as archive:
        assert archive.read("resources/auv_cosim_python.txt").decode().startswith("library=\n")


@pytest.mark.slow
@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize("model", MODELS)
def test_c_host_runs_each_fmu_twenty_times_and_exits_cleanly(c_hosts, unpacked, version, model):
    """load, instantiate, initialize, 200 steps, terminate, free, dlclose, exit: 20 runs, each
    exit status 0 (no signal). A foreign PYTHONHOME and PYTHONPATH in the host's environment
    do not matter (the layer starts Python isolated from them)."""
    fmu = unpacked[version, model]
    env = host_env(PYTHONHOME="/nonexistent/python-home", PYTHONPATH="/nonexistent/python-path")
    statuses, outputs = [], []
    for _ in range(RUNS):
        proc = run_host(c_hosts, fmu, OUTPUTS[model], env=env)
        statuses.append(proc.returncode)
        outputs.append(printed_values(proc.stdout))
        assert proc.returncode == 0, proc.stderr[-3000:]
    assert statuses == [0] * RUNS
    values = outputs[0][0]
    assert len(values) == 3 and all(math.isfinite(x) for x in values)
    assert all(o == outputs[0] for o in outputs)  # every run computes the same
    if model == "SpiralReference":  # the FMU's output at t = 10 s is the reference's formula
        assert values == pytest.approx(_spiral_at(STEPS * 0.05), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("version", (2, 3))
def test_c_host_loads_and_unloads_each_fmu_three_times_in_one_process(c_hosts, unpacked, version):
    """The whole cycle three times in one process (dlopen ... dlclose, dlopen again): every
    cycle works and computes the same, and the process exits with status 0."""
    for model in MODELS:
        proc = run_host(c_hosts, unpacked[version, model], OUTPUTS[model], cycles=3)
        assert proc.returncode == 0, proc.stderr[-3000:]
        cycles = printed_values(proc.stdout)
        assert len(cycles) == 3 and cycles[0] == cycles[1] == cycles[2]


@pytest.fixture(scope="session")
def threads_host() -> Path:
    """tests/hosts/fmi2_threads_host.c compiled: two FMUs instantiated at once by two threads."""
    headers = compiler.fmi_headers()
    return compiler.compile_executable(
        "fmi2_threads_host", [HOSTS / "fmi2_threads_host.c"], flags=["-Wall", "-Wextra", "-Werror"],
        include_dirs=[headers, HOSTS], libraries=["-ldl", "-lpthread"],
        depends=[*sorted(headers.glob("fmi2*.h")), HOSTS / "file_uri.h"])


def run_threads_host(host: Path, first: Unpacked, second: Unpacked) -> subprocess.CompletedProcess:
    argv = [str(host), str(first.library), str(first.resources), first.token,
            str(second.library), str(second.resources), second.token]
    return subprocess.run(argv, capture_output=True, text=True, env=host_env(), timeout=600)


def test_two_threads_instantiating_two_fmus_at_once_start_python_once(threads_host, unpacked):
    """A host without Python whose two threads instantiate two different FMUs at the same
    moment (a barrier): the two libraries (each with its own statics) start Python once, both
    instances run, and the process exits with status 0, 10 runs in a row."""
    plant, reference = unpacked[2, "AUVPlant"], unpacked[2, "SpiralReference"]
    for _ in range(10):
        proc = run_threads_host(threads_host, plant, reference)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert sorted(line.split()[0] for line in proc.stdout.splitlines()) == ["thread0", "thread1"]


def test_two_threads_instantiating_one_fmu_at_once_both_run(threads_host, unpacked):
    """Two instances of one FMU instantiated at the same moment by two threads: its modules
    are imported once (the loads do not interleave on sys.modules) and both compute the same."""
    plant = unpacked[2, "AUVPlant"]
    for _ in range(5):
        proc = run_threads_host(threads_host, plant, plant)
        assert proc.returncode == 0, proc.stderr[-3000:]
        values = sorted(proc.stdout.splitlines())
        assert len(values) == 2 and values[0].split()[1] == values[1].split()[1]


DEBIAN_LIBPYTHON = Path(f"/usr/lib/x86_64-linux-gnu/libpython{sys.version_info.major}.{sys.version_info.minor}.so.1.0")


@pytest.mark.skipif(not DEBIAN_LIBPYTHON.is_file(), reason=f"{DEBIAN_LIBPYTHON} is not installed")
@pytest.mark.parametrize("version", (2, 3))
def test_c_host_runs_the_fmus_with_a_debian_libpython_named_by_the_variable(c_hosts, unpacked, version):
    """AUV_COSIM_LIBPYTHON names Debian's libpython, whose prefix (/usr) is not two folders
    above it (/usr/lib/x86_64-linux-gnu): the layer finds the prefix by its lib/python3.X/os.py,
    and the FMUs compute what they compute with the recorded Python."""
    for model in ("AUVPlant", "SpiralReference"):
        fmu = unpacked[version, model]
        expected = run_host(c_hosts, fmu, OUTPUTS[model], steps=20)
        proc = run_host(c_hosts, fmu, OUTPUTS[model], steps=20, env=host_env(AUV_COSIM_LIBPYTHON=str(DEBIAN_LIBPYTHON)))
        assert expected.returncode == 0 and proc.returncode == 0, proc.stderr[-3000:]
        assert printed_values(proc.stdout) == printed_values(expected.stdout)


def test_a_failed_start_of_python_is_remembered_and_reported_to_every_instantiation(threads_host, unpacked, tmp_path):
    """A libpython whose installation is broken (its prefix has a lib/python3.X/os.py but no
    standard library): the first instantiation reports why Python could not be initialized,
    and a second one (another thread, at once) gets the same cause; Python's initialization
    is not tried twice in the process (that would fail otherwise, or crash)."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    prefix = tmp_path / "broken"
    (prefix / "lib" / f"python{version}").mkdir(parents=True)
    (prefix / "lib" / f"python{version}" / "os.py").write_text("")
    library = prefix / "lib" / f"libpython{version}.so.1.0"
    shutil.copy(native_layer._libpython(), library)
    plant = unpacked[2, "AUVPlant"]
    argv = [str(threads_host), *[str(x) for x in (plant.library, plant.resources, plant.token)] * 2]
    proc = subprocess.run(argv, capture_output=True, text=True, env=host_env(AUV_COSIM_LIBPYTHON=str(library)),
                          timeout=300)
    assert proc.returncode == 3, proc.stderr[-3000:]  # NULL from fmi2Instantiate, no crash
    causes = sorted(line.split(": ", 1)[1] for line in proc.stderr.splitlines() if line.startswith("[4 logStatusFatal]"))
    assert len(causes) == 2 and causes[0] == causes[1], proc.stderr[-3000:]
    assert f"Python ({library}) could not be initialized: " in causes[0]


@pytest.mark.parametrize("version", (2, 3))
def test_c_host_is_told_that_the_resource_location_is_wrong(c_hosts, unpacked, version, tmp_path):
    """A resource location that is not the FMU's resources folder: the instantiation fails
    with a message naming the file it could not read, why, and what to check (not "no Python")."""
    fmu = unpacked[version, "AUVPlant"]
    wrong = tmp_path / "not-the-resources"
    proc = run_host(c_hosts, Unpacked(fmu.version, fmu.library, wrong, fmu.token, fmu.refs), ["eta.x"])
    assert proc.returncode == 3, proc.stderr[-3000:]
    assert f"cannot read {wrong}/auv_cosim_python.txt: No such file or directory (is the resource location right?)" \
        in proc.stderr
    assert "no Python found" not in proc.stderr


@pytest.mark.parametrize("version", (2, 3))
def test_c_host_runs_an_fmu_unpacked_into_a_folder_with_percent_and_space(c_hosts, unpacked, version, tmp_path):
    """The FMU unpacked into "dir%41 x%" (FMI 2.0: the percent-encoded URI file://.../dir%2541%20x%25,
    FMI 3.0: the plain path): the layer finds that folder and computes what it computes elsewhere."""
    fmu = unpacked[version, "SpiralReference"]
    folder = tmp_path / "dir%41 x%"
    shutil.copytree(fmu.resources.parent, folder)
    here = Unpacked(version, folder / fmu.library.relative_to(fmu.resources.parent), folder / "resources", fmu.token,
                    fmu.refs)
    proc = run_host(c_hosts, here, OUTPUTS["SpiralReference"], steps=20)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert printed_values(proc.stdout)[0] == pytest.approx(_spiral_at(20 * 0.05), rel=1e-12, abs=1e-12)


def test_c_host_gets_an_error_for_a_step_before_initialization_or_after_terminate(c_hosts, unpacked):
    """fmi2DoStep right after fmi2Instantiate and after fmi2Terminate (out of FMI's order)
    returns fmi2Error with a message naming the call and the order, and the run in between
    is not disturbed."""
    proc = run_host(c_hosts, unpacked[2, "AUVPlant"], OUTPUTS["AUVPlant"], cycles="order", steps=5)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "DoStep before initialization: error" in proc.stdout
    assert "DoStep after Terminate: error" in proc.stdout
    assert "fmi2DoStep is not allowed in instantiated (allowed in: step complete)" in proc.stderr
    assert "fmi2DoStep is not allowed in terminated (allowed in: step complete)" in proc.stderr
    assert len(printed_values(proc.stdout)) == 1


@pytest.mark.parametrize(("model", "start"), [("AUVPlant", {"m": 300.0, "eta0.x": 4.0, "tau.X": 50.0}),
                                            ("BacksteppingController", {"K.x": 0.3, "eta.x": 1.0, "p_d.y": 20.0}),
                                            ("SpiralReference", {"radius": 31.0})])
def test_c_host_reset_returns_an_instance_to_its_start_values(c_hosts, unpacked, model, start):
    """fmi2Reset in a host without Python: a run after the reset without the sets equals a new
    instance's run without them, and one with the sets again equals the first run."""
    fmu = unpacked[2, model]
    proc = run_host(c_hosts, fmu, OUTPUTS[model], cycles="reset", steps=20, start=start)
    assert proc.returncode == 0, proc.stderr[-3000:]
    first, without, again = printed_values(proc.stdout)
    fresh = run_host(c_hosts, fmu, OUTPUTS[model], steps=20)
    assert fresh.returncode == 0, fresh.stderr[-3000:]
    assert without == printed_values(fresh.stdout)[0]
    assert again == first and first != without


@pytest.mark.parametrize(("allocator", "pymalloc"), [(None, True), ("malloc", False), ("malloc_debug", False)])
def test_c_host_python_allocator_is_chosen_by_auv_cosim_pythonmalloc(c_hosts, tmp_path, allocator, pymalloc):
    """The Python a C host gets uses its own allocator (pymalloc: blocks counted by
    sys.getallocatedblocks) unless AUV_COSIM_PYTHONMALLOC selects malloc's (PYTHONMALLOC is
    ignored, the configuration being isolated)."""
    fmu = unpack(fmu_factory.build("cosim_test_allocator.py", tmp_path / "build"), tmp_path / "fmu")
    env = host_env(PYTHONMALLOC="malloc", **({"AUV_COSIM_PYTHONMALLOC": allocator} if allocator else {}))
    proc = run_host(c_hosts, fmu, ["blocks"], steps=1, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    [[blocks]] = printed_values(proc.stdout)
    assert (blocks > 1000) if pymalloc else (blocks == 0)


def test_c_host_is_told_that_auv_cosim_pythonmalloc_is_wrong(c_hosts, unpacked):
    proc = run_host(c_hosts, unpacked[2, "SpiralReference"], OUTPUTS["SpiralReference"],
                    env=host_env(AUV_COSIM_PYTHONMALLOC="pymalloc"))
    assert proc.returncode == 3, proc.stderr[-3000:]
    assert "AUV_COSIM_PYTHONMALLOC=pymalloc: expected 'malloc' or 'malloc_debug'" in proc.stderr


@pytest.fixture(scope="session")
def numpy_probe(tmp_path_factory) -> Path:
    """A test FMU whose Python code imports numpy and scipy (extension modules with their own
    libraries: with pythonfmu's binary, which finalizes Python, a C host aborted at exit)."""
    import interop_setup

    return interop_setup.build_test_fmus(tmp_path_factory.mktemp("probe"))["InteropProbe"]


@pytest.mark.slow
def test_c_host_runs_an_fmu_that_imports_numpy_and_scipy_twenty_times(c_hosts, numpy_probe, tmp_path):
    fmu = unpack(numpy_probe, tmp_path / "probe")
    for _ in range(RUNS):
        proc = run_host(c_hosts, fmu, ["y"], cycles=2, steps=20, start={"a": 9.0})
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert printed_values(proc.stdout) == [[3.0], [3.0]]  # y = sqrt(a), twice


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
@pytest.mark.parametrize("version", (2, 3))
def test_valgrind_sees_no_invalid_access(c_hosts, unpacked, version):
    """Two load/unload cycles of the plant under valgrind, Python's allocator off through
    AUV_COSIM_PYTHONMALLOC=malloc, so that valgrind sees every Python block: no invalid read,
    write or free, exit status 0. ``tests/hosts/valgrind.supp`` suppresses one report inside
    the dynamic loader (ld.so). Uses of uninitialised values are not checked: CPython 3.11's
    ``int.from_bytes`` multiplies a digit it never wrote by a size of 0 (``medium_value``), which
    memcheck reports as undefined wherever the resulting small int goes."""
    proc = run_host(c_hosts, unpacked[version, "AUVPlant"], OUTPUTS["AUVPlant"], cycles=2, steps=20,
                    env=host_env(AUV_COSIM_PYTHONMALLOC="malloc"),
                    wrapper=("valgrind", "--error-exitcode=99", "--undef-value-errors=no",
                             f"--suppressions={HOSTS / 'valgrind.supp'}"))
    invalid = re.findall(r"Invalid (?:read|write|free)[^\n]*", proc.stderr)
    assert invalid == [], proc.stderr[-6000:]
    assert "ERROR SUMMARY: 0 errors" in proc.stderr
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(printed_values(proc.stdout)) == 2


@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize(("model", "name", "value"), [
    ("SpiralReference", "radius", -1.0), ("BacksteppingController", "k_theta", -1.0),
    ("BacksteppingController", "omega_f", 0.0), ("AUVPlant", "m", -5.0)])
def test_c_host_logger_receives_the_cause_of_a_refused_parameter(c_hosts, unpacked, version, model, name, value):
    """An invalid parameter set in initialization mode: the set or ExitInitializationMode
    returns an error (no crash), and the host's logger gets the exception's cause naming the
    parameter, with status and category."""
    proc = run_host(c_hosts, unpacked[version, model], OUTPUTS[model], start={name: value})
    assert proc.returncode == 4, proc.stderr  # an FMI function returned an error status
    refused = re.search(r"_host: (\w+)\(c.*\) returned error", proc.stderr)
    assert refused and refused.group(1) in ("SetReal", "SetFloat64", "ExitInitializationMode"), proc.stderr
    causes = [line for line in proc.stderr.splitlines()
              if line.startswith("[error logStatusError]") and " failed: " in line and "Error: " in line]
    assert len(causes) == 1 and name in causes[0], proc.stderr
    assert "the logger was called with the GIL held" not in proc.stderr  # sent after the GIL's release


def test_c_host_logger_gets_a_message_with_printf_conversions_as_text(c_hosts, tmp_path):
    """A slave logs "100%s %n 1%% done" (pythonfmu's FMI 2.0 convention: '%%' is a '%'): the
    host's logger is called with the text as an argument, not as its format, so the host does
    not crash and shows "100%s %n 1% done" for every step."""
    fmu = unpack(fmu_factory.build("cosim_test_percent.py", tmp_path / "build"), tmp_path / "fmu")
    proc = run_host(c_hosts, fmu, ["y"], steps=3)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert printed_values(proc.stdout) == [[3.0]]
    logged = [line for line in proc.stderr.splitlines() if line.startswith("[warning logStatusWarning]")]
    assert logged == [f"[warning logStatusWarning] instance: 100%s %n {k}% done" for k in (1, 2, 3)], proc.stderr
    assert "the logger was called with the GIL held" not in proc.stderr


# --------------------------------------------------------------- a missing module


MISSING = "auv_cosim_missing_dependency"


@pytest.fixture(scope="session")
def needs_missing_module(tmp_path_factory) -> Path:
    """A test FMU whose slave module imports a module that exists nowhere."""
    out = tmp_path_factory.mktemp("missing")
    fmu = fmu_factory.build("cosim_test_source.py", out)
    with zipfile.ZipFile(fmu) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    script = "resources/cosim_test_source.py"
    members[script] = f"import {MISSING}  # a dependency the host does not have\n".encode() + members[script]
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    assert install_layer(fmu)  # the digest of the changed code
    return fmu


def _assert_names_module_interpreter_and_fix(text: str) -> None:
    assert f"No module named '{MISSING}'" in text
    assert f"Python {sys.version.split()[0]} with prefix" in text  # the interpreter found
    assert f"fix: install '{MISSING}' into that Python" in text


def test_c_host_is_told_which_module_is_missing(c_hosts, needs_missing_module, tmp_path):
    fmu = unpack(needs_missing_module, tmp_path / "fmu")
    proc = run_host(c_hosts, fmu, ["y"])
    assert proc.returncode == 3, proc.stderr  # fmi2Instantiate returned NULL; no crash
    assert "fmi2Instantiate returned NULL" in proc.stderr
    _assert_names_module_interpreter_and_fix(proc.stderr)
    assert "[error logStatusError]" in proc.stderr  # with status and category


@pytest.mark.slow
def test_fmpy_is_told_which_module_is_missing(fmpy_venv, needs_missing_module, tmp_path):
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps([{"fmu": str(needs_missing_module), "outputs": ["y"]}]))
    proc = subprocess.run([str(fmpy_venv), str(HOSTS / "run_fmus.py"), str(plan)], capture_output=True, text=True,
                          env=host_env(), timeout=300, cwd=tmp_path)
    assert proc.returncode == 1 and "Failed to instantiate" in proc.stderr  # FMPy's exception, no crash
    _assert_names_module_interpreter_and_fix(proc.stdout)  # printed by FMPy's logger callback


@pytest.mark.slow
def test_fmpy_threads_instantiating_one_fmu_at_once_both_run(fmpy_venv, unpacked):
    """FMPy in a Python program: two threads instantiate one FMU at the same moment (the
    Python of the process, loads of the FMU's modules racing on sys.modules): both run."""
    for model in ("AUVPlant", "BacksteppingController"):
        for _ in range(5):
            proc = subprocess.run([str(fmpy_venv), str(HOSTS / "fmpy_threads.py"), str(unpacked[2, model].resources.parent)],
                                  capture_output=True, text=True, env=host_env(), timeout=300)
            assert proc.returncode == 0, proc.stderr[-3000:]
            assert json.loads(proc.stdout.strip().splitlines()[-1]) == {"0": "ok", "1": "ok"}


def test_fmpy_reloading_an_fmu_from_fresh_folders_imports_its_modules_once(fmpy_venv, fmu_dir):
    """fmpy.simulate_fmu 30 times (a fresh folder, a fresh copy of the library each run): the
    FMU's Python code is imported once per process (the layer's table is the process's, keyed
    by the code digest), so the module objects of the process do not grow with the runs."""
    proc = subprocess.run([str(fmpy_venv), str(HOSTS / "fmpy_reload.py"), str(fmu_path(fmu_dir, "AUVPlant")), "30"],
                          capture_output=True, text=True, env=host_env(), timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen["rows"] == 6  # every run simulated 0 ... 0.25 s
    assert seen["first"]["loads"] == seen["last"]["loads"] == 1
    imported = seen["first"]["fmu_modules"][0]
    assert imported >= 10  # one import of the FMU's code is many modules (fmu_src, auv_model, pythonfmu, ...)
    assert seen["last"]["fmu_modules"] == [imported]
    # 29 more runs would have added 29 * imported module objects
    assert seen["last"]["module_objects"] - seen["first"]["module_objects"] < imported / 2


# ------------------------------------------------------------------ collisions


def _fmpy_venv(base: str | Path, root: Path) -> Path:
    """The python of a fresh virtualenv of the Python ``base`` with FMPy alone (FMPy's own
    dependencies, no scipy, not this project); FMPy at the version this environment has."""
    import fmpy

    subprocess.run([str(base), "-m", "venv", str(root)], check=True, env=host_env(), timeout=600)
    python = root / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                    f"fmpy=={fmpy.__version__}"], check=True, env=host_env(), timeout=900)
    probe = subprocess.run([str(python), "-c", "import importlib.util as u; print([m for m in "
                            "('scipy', 'fmu_src', 'auv_model', 'controller', 'pythonfmu') if u.find_spec(m)])"],
                           capture_output=True, text=True, env=host_env(), check=True, cwd=root)
    assert probe.stdout.strip() == "[]"  # none of these is importable in it
    return python


@pytest.fixture(scope="session")
def fmpy_venv(tmp_path_factory) -> Path:
    """The python of a fresh virtualenv of this Python with FMPy alone."""
    return _fmpy_venv(sys.executable, tmp_path_factory.mktemp("fmpy_venv"))


def run_plan(python: Path, plan: list[dict], tmp_path: Path, code: str | None = None, env=None) -> list[dict]:
    """Run the FMUs of ``plan`` side by side in one process (tests/hosts/run_fmus.py)."""
    plan_file = tmp_path / f"plan{len(list(tmp_path.glob('plan*.json')))}.json"
    plan_file.write_text(json.dumps(plan))
    argv = [str(python), str(HOSTS / "run_fmus.py"), str(plan_file)] if code is None else \
        [str(python), "-c", code, str(HOSTS), str(plan_file)]
    proc = subprocess.run(argv, capture_output=True, text=True, env=env or host_env(), timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


PLANT_START = {"tau.X": 66.2, "tau.N": 1.5}
PLANT_OUT = ["eta.x", "eta.y", "nu.u", "nu.r"]


def _marked_plant(plant: Path, out: Path, marker: float) -> Path:
    """A copy of the plant FMU whose bundled code adds ``marker`` to the output eta.x."""
    with zipfile.ZipFile(plant) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    members["resources/fmu_src/adapters.py"] += (
        f"\n\n_MARKER = {marker!r}  # this build's marker constant\n"
        "_publish_unmarked = PlantAdapter._publish\n\n\n"
        "def _publish_marked(self):\n"
        "    _publish_unmarked(self)\n"
        "    self._values[self._out.start] = self.state[0] + _MARKER\n\n\n"
        "PlantAdapter._publish = _publish_marked\n"
    ).encode()
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    assert install_layer(out)
    return out


@pytest.fixture(scope="session")
def collision_fmus(fmu_dir, fmi3_dir, tmp_path_factory) -> dict[str, dict]:
    """Plan items by name: the FMI 2.0 and 3.0 plant, two marked plants, the controller and a
    foreign FMU with its own ``controller`` and ``auv_model``."""
    root = tmp_path_factory.mktemp("collisions")
    foreign_out = root / "foreign"
    build = ("import sys; sys.path.insert(0, sys.argv[1]); import fmu_factory; "
             "print(fmu_factory.build(sys.argv[2], sys.argv[3], [sys.argv[4], sys.argv[5]]))")
    # built in a process of its own: pythonfmu's builder imports the script, whose
    # `import controller` must find the foreign module, not this project's package
    proc = subprocess.run([sys.executable, "-c", build, str(Path(__file__).parent / "fmus"),
                           str(FOREIGN / "foreign_gain.py"), str(foreign_out), str(FOREIGN / "controller.py"),
                           str(FOREIGN / "auv_model")], capture_output=True, text=True, check=True, cwd=root)
    foreign = Path(proc.stdout.strip().splitlines()[-1])
    plant2 = fmu_path(fmu_dir, "AUVPlant")
    return {
        "plant2": {"fmu": str(plant2), "start": PLANT_START, "outputs": PLANT_OUT},
        "plant3": {"fmu": str(fmu_path(fmi3_dir, "AUVPlant")), "start": PLANT_START, "outputs": PLANT_OUT},
        "marked1000": {"fmu": str(_marked_plant(plant2, root / "m1000" / "AUVPlant.fmu", 1000.0)),
                       "start": PLANT_START, "outputs": PLANT_OUT},
        "marked2000": {"fmu": str(_marked_plant(plant2, root / "m2000" / "AUVPlant.fmu", 2000.0)),
                       "start": PLANT_START, "outputs": PLANT_OUT},
        "controller": {"fmu": str(fmu_path(fmu_dir, "BacksteppingController")),
                       "start": {"eta.x": 1.0, "p_d.x": 3.0, "p_d.y": 2.0}, "outputs": ["tau.X", "tau.N", "u_d"]},
        "foreign": {"fmu": str(foreign), "start": {"u": 3.0}, "outputs": ["y", "marker"]},
    }


@pytest.fixture(scope="session")
def alone(fmpy_venv, collision_fmus, tmp_path_factory) -> dict[str, dict]:
    """The outputs of each FMU run alone in a process of its own."""
    tmp = tmp_path_factory.mktemp("alone")
    return {name: run_plan(fmpy_venv, [item], tmp)[0] for name, item in collision_fmus.items()}


@pytest.mark.slow
def test_the_fmus_run_alone_in_a_python_without_scipy_or_the_project(alone):
    assert alone["plant2"] == alone["plant3"]  # FMI 2.0 and FMI 3.0: the same model
    assert alone["plant2"]["nu.u"] > 0.25 and alone["plant2"]["nu.r"] > 0.0  # the thrust moved it (1 s)
    # each marked build's output shows its own marker constant (and nothing else changed)
    for marker in (1000.0, 2000.0):
        marked = alone[f"marked{marker:.0f}"]
        assert marked["eta.x"] == alone["plant2"]["eta.x"] + marker
        assert {k: v for k, v in marked.items() if k != "eta.x"} == \
               {k: v for k, v in alone["plant2"].items() if k != "eta.x"}
    assert alone["foreign"] == {"y": 21.0, "marker": 4242.0}  # its own controller.GAIN, auv_model.MARKER


COMBINATIONS = {
    "fmi2-and-fmi3-plant": ("plant2", "plant3"),
    "two-marked-plants": ("marked1000", "marked2000", "plant2"),
    "foreign-and-project-controller": ("foreign", "controller", "plant2"),
}


@pytest.mark.parametrize("order", [order for combo in COMBINATIONS.values() for order in permutations(combo)],
                         ids=lambda order: "-then-".join(order))
def test_fmus_side_by_side_each_run_their_own_code(fmpy_venv, collision_fmus, alone, order, tmp_path):
    """FMUs that bundle modules of the same names, loaded, instantiated and stepped together in
    one process in this order: each computes exactly what it computes alone (the markers show
    whose code runs) and none breaks another."""
    results = run_plan(fmpy_venv, [collision_fmus[name] for name in order], tmp_path)
    assert dict(zip(order, results)) == {name: alone[name] for name in order}


def test_a_host_that_imported_the_project_gets_the_fmus_own_code(collision_fmus, alone, tmp_path):
    """This project's Python, which has imported auv_model, controller and fmu_src (and a
    changed copy of the plant adapter): the FMUs run their bundled code, and the host's modules
    are the same objects afterwards."""
    code = (
        "import sys, runpy\n"
        "import auv_model, controller, fmu_src.adapters, fmu_src.slave\n"
        "fmu_src.adapters.PlantAdapter._publish = lambda self: None  # the host's copy differs\n"
        "before = {n: id(m) for n, m in sys.modules.items() if n.split('.')[0] in ('auv_model', 'controller', 'fmu_src')}\n"
        "sys.argv = [sys.argv[1] + '/run_fmus.py', sys.argv[2]]\n"
        "runpy.run_path(sys.argv[0], run_name='__main__')\n"
        "after = {n: id(m) for n, m in sys.modules.items() if n.split('.')[0] in ('auv_model', 'controller', 'fmu_src')}\n"
        "assert before == after, sorted(set(before.items()) ^ set(after.items()))\n"
    )
    env = host_env(PYTHONPATH=str(Path(__file__).parent.parent))
    for order in (("plant2", "controller", "plant3"), ("plant3", "foreign", "marked1000")):
        results = run_plan(Path(sys.executable), [collision_fmus[n] for n in order], tmp_path, code=code, env=env)
        assert dict(zip(order, results)) == {name: alone[name] for name in order}


def _other_pythons() -> dict[str, Path]:
    """Python 3 interpreters of other minor versions than this one on the machine (pyenv's, or
    python3.X on PATH), by version."""
    mine = f"{sys.version_info.major}.{sys.version_info.minor}"
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    found = [shutil.which(f"python3.{m}") for m in range(8, 16)]
    found += [str(p) for p in sorted(pyenv.glob("3.*/bin/python3"))]
    out: dict[str, Path] = {}
    for candidate in filter(None, found):
        done = subprocess.run([candidate, "-c", "import sys; print(f'{sys.version_info[0]}.{sys.version_info[1]}')"],
                              capture_output=True, text=True, timeout=60)
        version = done.stdout.strip()
        if done.returncode == 0 and version and version != mine:
            out.setdefault(version, Path(candidate))
    return out


INSTANTIATE_IN_THIS_PYTHON = """
import ctypes, pathlib, sys
library, resources, token = sys.argv[1:4]
LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                       ctypes.c_char_p)
messages = []
@LOG
def logger(env, name, status, category, fmt, text):
    messages.append(f"{status} {(text or b'').decode()}")
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOG), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p), ("finished", ctypes.c_void_p),
                ("env", ctypes.c_void_p)]
callbacks = Callbacks(logger, None, None, None, None)
lib = ctypes.CDLL(library)
lib.fmi2Instantiate.restype = ctypes.c_void_p
c = lib.fmi2Instantiate(b"x", 1, token.encode(), pathlib.Path(resources).as_uri().encode(), ctypes.byref(callbacks), 0, 0)
print("instance" if c else "NULL")
print("\\n".join(messages))
"""


def _minor(version: str) -> int:
    return int(version.split(".")[1])


@pytest.mark.slow
def test_an_fmu_in_a_python_older_than_3_11_is_refused_with_the_versions_named(unpacked):
    """A process whose Python is older than 3.11 (it lacks C-API functions the layer uses) gets
    NULL from fmi2Instantiate and one fatal message naming both versions and the fix; it does
    not crash. Every such minor version on the machine."""
    older = {v: p for v, p in _other_pythons().items() if _minor(v) < 11}
    if not older:
        pytest.skip("no Python older than 3.11 on this machine (pyenv or python3.X on PATH)")
    fmu = unpacked[2, "SpiralReference"]
    mine = f"{sys.version_info.major}.{sys.version_info.minor}"
    for version, python in older.items():
        done = subprocess.run([str(python), "-c", INSTANTIATE_IN_THIS_PYTHON, str(fmu.library), str(fmu.resources),
                               fmu.token], capture_output=True, text=True, timeout=120, env=host_env())
        assert done.returncode == 0, (version, done.stderr[-3000:])
        lines = done.stdout.splitlines()
        assert lines[0] == "NULL", version
        assert any(line.startswith("4 ") and f"built for Python {mine}, but" in line and f"Python {version}." in line
                   and "needs Python 3.11 or later" in line and "rebuild it" in line for line in lines[1:]), \
            (version, done.stdout)


@pytest.mark.slow
def test_an_fmu_instantiates_in_a_python_of_every_later_minor_version(unpacked):
    """A process of any other Python from 3.11 on gets an instance (the FMU's modules are
    compiled from the sources it ships beside the bytecode of the Python it was built with)."""
    later = {v: p for v, p in _other_pythons().items() if _minor(v) >= 11}
    if not later:
        pytest.skip("no Python of another minor version >= 3.11 on this machine (pyenv or python3.X on PATH)")
    fmu = unpacked[2, "SpiralReference"]
    for version, python in later.items():
        done = subprocess.run([str(python), "-c", INSTANTIATE_IN_THIS_PYTHON, str(fmu.library), str(fmu.resources),
                               fmu.token], capture_output=True, text=True, timeout=120, env=host_env())
        assert done.returncode == 0, (version, done.stderr[-3000:])
        assert done.stdout.splitlines() == ["instance", ""], (version, done.stdout)


@pytest.fixture(scope="session")
def other_fmpy_venvs(tmp_path_factory) -> dict[str, Path]:
    """Version -> a virtualenv with FMPy alone of every other Python from 3.11 on of the machine."""
    return {version: _fmpy_venv(python, tmp_path_factory.mktemp(f"fmpy_venv_{version}"))
            for version, python in _other_pythons().items() if _minor(version) >= 11}


def _fmpy_spiral(python: Path, folder: Path) -> dict:
    """tests/hosts/fmpy_spiral.py in ``python``: the FMUs of ``folder`` alone and in the spiral, 300 s."""
    done = subprocess.run([str(python), str(HOSTS / "fmpy_spiral.py"), str(folder), "6000"], capture_output=True,
                          text=True, timeout=900, env=host_env(), cwd=folder)
    assert done.returncode == 0, (python, done.stderr[-3000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_the_python_fmus_run_the_spiral_in_fmpy_under_every_other_python(other_fmpy_venvs, fmu_dir, fmi3_dir):
    """FMPy in a Python of another minor version (3.12, 3.13: a plain venv with FMPy alone) runs
    every Python FMU of the FMI 2.0 and the FMI 3.0 build alone and the three in the spiral, and
    gets this Python's results to the last bit."""
    if not other_fmpy_venvs:
        pytest.skip("no other Python from 3.11 on on this machine (pyenv or python3.X on PATH)")
    for folder in (fmu_dir, fmi3_dir):
        mine = _fmpy_spiral(Path(sys.executable), folder)
        assert mine.pop("python") == sys.version.split()[0]
        assert 2e-6 < mine["final_error"] < 4e-6  # 2.6e-6 m: the default controller at h = 0.05 s
        assert len(mine["samples"]) == 301 and mine["samples"][-1][3] > 60.0  # the spiral's thrust at 300 s
        for version, python in other_fmpy_venvs.items():
            theirs = _fmpy_spiral(python, folder)
            assert theirs.pop("python").startswith(f"{version}.")
            assert theirs == mine, (version, folder)

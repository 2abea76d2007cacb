"""libcosim and ecos on pythonfmu FMUs: set-up, exact step semantics, SSP bindings, hosts.

The system (``interop_setup.CHAIN_*``): ``source`` (y = b + a*t, a = 2, b = 1 bound in the
SSP) feeds ``gain`` (y = k*u, k = 3, direct feedthrough) and ``integ2``; ``gain`` feeds
``integ``. With h = 0.25 s every value is a dyadic rational, so the results are compared
for exact equality with the hand calculation below.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import interop_setup as setup
import numpy as np
import pytest

from cosim.interop.runners import InteropError, run_ecos, run_libcosim

H = 0.25
STEPS = 12  # the ecos command line needs at least 10 steps (it divides by steps // 10)
STOP = H * STEPS
RECORD = ("source.y", "source.a", "gain.k", "gain.u", "gain.y", "integ.u", "integ.x",
          "integ2.u", "integ2.x")
A, B, K = 2.0, 1.0, 3.0
REPO = Path(__file__).resolve().parent.parent


def python_env() -> dict[str, str]:
    """This environment, with the repository first on PYTHONPATH (for ``import cosim``)."""
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))


@pytest.fixture(scope="session")
def libcosim_runtime():
    return setup.require(setup.ensure_libcosim_runtime)


@pytest.fixture(scope="session")
def ecos_runtime():
    return setup.require(setup.ensure_ecos_runtime)


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return setup.build_test_fmus(tmp_path_factory.mktemp("interop-fmus"))


@pytest.fixture(scope="session")
def chain(tmp_path_factory, fmus):
    """The chain system, by parameter-binding form (and ``proxy`` for proxyfmu sources)."""
    folder = tmp_path_factory.mktemp("interop-ssp")
    return {
        "inline": setup.write_chain_ssp(folder / "chain_inline.ssp", fmus, binding="inline"),
        "external": setup.write_chain_ssp(folder / "chain_external.ssp", fmus, binding="external"),
        "proxy": setup.write_chain_ssp(folder / "chain_proxy.ssp", fmus, proxy=True),
    }


def source_output(k: np.ndarray) -> np.ndarray:
    return B + A * (k * H)


def expected(tool: str) -> dict[str, np.ndarray]:
    """What each tool reports at t_k = k*h (row k), by hand.

    Both are Jacobi: over [t_k, t_{k+1}] an input holds its producer's output at t_k. The
    gain's output that reaches ``integ`` is evaluated right after the gain's own step, i.e.
    from the gain input of the step just finished, so ``integ`` integrates k*y(t_{k-1}):
    one step of delay per connection plus one per feedthrough block. Initialization
    propagates start values along the chain (every "max(., 0)" below).
    """
    k = np.arange(STEPS + 1)
    y = source_output(k)
    y_prev = source_output(np.maximum(k - 1, 0))
    integ_input = K * y_prev  # what integ uses over [t_k, t_{k+1}]
    integ_x = H * np.concatenate(([0.0], np.cumsum(integ_input)[:-1]))
    integ2_x = H * np.concatenate(([0.0], np.cumsum(y)[:-1]))
    common = {"time": k * H, "source.y": y, "source.a": np.full(k.shape, A),
              "gain.k": np.full(k.shape, K), "integ.x": integ_x, "integ2.x": integ2_x}
    if tool == "libcosim":  # values read right after each FMU's step: inputs of that step
        gain_u = y_prev
        return common | {"gain.u": gain_u, "gain.y": K * gain_u,
                         "integ.u": K * source_output(np.maximum(k - 2, 0)),
                         "integ2.u": y_prev}
    # ecos: read again after the new inputs are set: inputs of the next step
    return common | {"gain.u": y, "gain.y": K * y, "integ.u": integ_input, "integ2.u": y}


def assert_exact(result: np.ndarray, want: dict[str, np.ndarray]) -> None:
    assert result.dtype.names == ("time",) + RECORD
    for name, values in want.items():
        np.testing.assert_array_equal(result[name], values, err_msg=name)


# ---------------------------------------------------------------------- set-up helpers


def test_libcosim_runtime_is_pinned_and_set_up(libcosim_runtime):
    assert libcosim_runtime.version == setup.LIBCOSIMPY_VERSION
    assert libcosim_runtime.actions == ()  # the tests check, the set-up step installs


def test_ecos_runtime_is_pinned_and_set_up(ecos_runtime):
    assert ecos_runtime.actions == ()
    assert ecos_runtime.version == setup.ECOSPY_VERSION
    for program in (ecos_runtime.ecos, ecos_runtime.proxyfmu):
        assert os.access(program, os.X_OK), program
    assert setup.check_debian_library(setup.TBB_LIBRARY, setup.TBB_PACKAGE) == ()
    assert setup.missing_debian_packages() == []


def test_ensure_executable_restores_the_bit_the_wheel_drops(ecos_runtime, tmp_path):
    copy = tmp_path / "proxyfmu"
    shutil.copyfile(ecos_runtime.proxyfmu, copy)  # copyfile: no mode, like the wheel
    copy.chmod(0o644)
    with pytest.raises(setup.MissingSetup) as missing:
        setup.ensure_executable([copy], install=False)
    assert missing.value.command == f"chmod +x {copy}"
    assert setup.ensure_executable([copy]) == (f"chmod +x {copy}",)
    assert setup.ensure_executable([copy], install=False) == ()
    out = subprocess.run([str(copy), "-v"], capture_output=True, text=True, check=True).stdout
    assert out.strip() == f"v{setup.ECOSPY_VERSION}"


def test_setup_reports_what_cannot_be_done(tmp_path):
    with pytest.raises(setup.RuntimeSetupError, match="missing"):
        setup.ensure_executable([tmp_path / "absent"])


def test_a_test_lacking_a_system_package_skips_with_the_command_to_run():
    """What a fixture does on a machine without libtbb12, shown on a library no machine has."""
    def runtime(install):
        setup.check_debian_library("libauv-cosim-absent.so.7", "libauvcosimabsent7")

    with pytest.raises(pytest.skip.Exception) as skipped:
        setup.require(runtime)
    assert str(skipped.value) == (
        "libauv-cosim-absent.so.7 (Debian package libauvcosimabsent7) is not installed: run "
        ".ci/setup (or by hand: install Debian's package libauvcosimabsent7 as root)")


def test_a_broken_runtime_fails_instead_of_skipping():
    def runtime(install):
        raise setup.RuntimeSetupError("ecos's native library does not load: bad ELF")

    with pytest.raises(setup.RuntimeSetupError, match="bad ELF"):
        setup.require(runtime)


def test_the_set_up_step_reports_a_machine_that_is_set_up():
    """``--check``: the test changes nothing, also on a machine that is not set up."""
    proc = subprocess.run([str(REPO / ".ci" / "setup"), "--check"], capture_output=True,
                          text=True, timeout=900, env=dict(os.environ, PYTHON=sys.executable))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("auv-cosim test set-up:") and lines[0].endswith("(checking only)")
    assert f"  libcosim: {setup.LIBCOSIMPY_VERSION} ready, nothing to do" in lines
    assert f"  ecos: {setup.ECOSPY_VERSION} ready, nothing to do" in lines


# ---------------------------------------------------------------------- step semantics


@pytest.mark.parametrize("binding", ["inline", "external"])
def test_libcosim_is_jacobi_with_values_read_right_after_each_step(libcosim_runtime, chain,
                                                                   binding):
    result = run_libcosim(chain[binding], H, STOP, RECORD)
    assert_exact(result, expected("libcosim"))
    # first rows written out: the gain's output lags its input by a step, integ by two
    assert list(result["gain.y"][:4]) == [3.0, 3.0, 4.5, 6.0]
    assert list(result["integ.x"][:5]) == [0.0, 0.75, 1.5, 2.625, 4.125]


@pytest.mark.parametrize("binding", ["inline", "external"])
def test_ecos_is_jacobi_with_values_read_after_inputs_are_set(ecos_runtime, chain, binding):
    result = run_ecos(chain[binding], H, STOP, RECORD)
    assert_exact(result, expected("ecos"))
    # the gain's reported output is up to date, yet integ still receives the lagging value
    assert list(result["gain.y"][:4]) == [3.0, 4.5, 6.0, 7.5]
    assert list(result["integ.u"][:4]) == [3.0, 3.0, 4.5, 6.0]
    assert list(result["integ.x"][:5]) == [0.0, 0.75, 1.5, 2.625, 4.125]


def test_both_tools_integrate_the_same_trajectory_but_report_inputs_differently(
        libcosim_runtime, ecos_runtime, chain):
    lc = run_libcosim(chain["inline"], H, STOP, RECORD)
    ec = run_ecos(chain["inline"], H, STOP, RECORD)
    for name in ("time", "source.y", "integ.x", "integ2.x"):
        np.testing.assert_array_equal(lc[name], ec[name], err_msg=name)
    # what each reports for an input at t_k is the other's value at t_{k+1}
    np.testing.assert_array_equal(lc["gain.u"][1:], ec["gain.u"][:-1])
    np.testing.assert_array_equal(lc["integ.u"][1:], ec["integ.u"][:-1])
    # not Gauss-Seidel: that would feed integ K*y(t_k), giving x(2h) = 1.875, not 1.5
    assert lc["integ.x"][2] == ec["integ.x"][2] == 1.5


def test_default_record_is_every_output_in_document_order(libcosim_runtime, ecos_runtime,
                                                          chain):
    names = ("time", "source.y", "gain.y", "integ.x", "integ2.x")
    assert run_libcosim(chain["inline"], H, 1.0).dtype.names == names
    assert run_ecos(chain["inline"], H, 1.0).dtype.names == names


def test_in_process_runs_match(libcosim_runtime, ecos_runtime, chain, tmp_path):
    """isolated=False, in a process of its own so that pytest's process loads no FMU."""
    out = tmp_path / "in_process.npz"
    code = textwrap.dedent(f"""
        import numpy as np
        from cosim.interop.runners import run_ecos, run_libcosim
        ssp, record = {str(chain["inline"])!r}, {list(RECORD)!r}
        lc = run_libcosim(ssp, {H}, {STOP}, record, isolated=False)
        ec = run_ecos(ssp, {H}, {STOP}, record, isolated=False)
        np.savez({str(out)!r}, lc=lc, ec=ec)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env=python_env(), check=False)
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as data:
        assert_exact(data["lc"], expected("libcosim"))
        assert_exact(data["ec"], expected("ecos"))


@pytest.mark.slow
def test_project_master_in_jacobi_mode_matches_both_tools_on_the_spiral(
        libcosim_runtime, ecos_runtime, spiral_ssp, tmp_path):
    """At every communication point: the plant in all three; the controller with libcosim.

    The project's master runs in a process of its own, like the tools (no FMU is loaded into
    pytest's process by this file).
    """
    step, stop = 0.05, 20.0
    plant = [f"plant.{n}" for n in ("eta.x", "eta.y", "eta.z", "eta.psi", "nu.u")]
    controller = ["controller.tau.X", "controller.tau.M", "controller.tau.N"]
    out = tmp_path / "master.npy"
    code = textwrap.dedent(f"""
        import numpy as np
        from cosim.engine.master import RunSettings, run_system
        from cosim.ssp.archive import read_ssp
        settings = RunSettings(step={step}, stop_time={stop}, algorithm="jacobi")
        np.save({str(out)!r}, run_system(read_ssp({str(spiral_ssp)!r}), settings).result)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, env=python_env(), check=False)
    assert out.exists(), proc.stderr
    ours = np.load(out)
    lc = run_libcosim(spiral_ssp, step, stop, plant + controller)
    ec = run_ecos(spiral_ssp, step, stop, plant + controller)
    assert len(ours) == len(lc) == len(ec) == round(stop / step) + 1
    np.testing.assert_allclose(lc["time"], ours["time"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ec["time"], ours["time"], rtol=0, atol=1e-12)
    for name in plant:
        np.testing.assert_allclose(lc[name], ours[name], rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(ec[name], ours[name], rtol=0, atol=1e-9, err_msg=name)
    for name in controller:  # ecos reports these re-evaluated from the next step's inputs
        np.testing.assert_allclose(lc[name], ours[name], rtol=1e-9, atol=1e-9, err_msg=name)
    # (6.7e-3 N apart with the sampling compensation, which holds the output read before the
    # inputs changed; 1 N and more without it)
    assert np.max(np.abs(ec["controller.tau.X"] - ours["controller.tau.X"])) > 1e-3


# ---------------------------------------------------------------------- SSP bindings


def test_ecos_applies_one_named_parameter_set_libcosim_each_components_first(
        libcosim_runtime, ecos_runtime, fmus, tmp_path):
    names = ("first", "second")
    source, gain = (dataclasses.replace(c, parameter_set=name)
                    for c, name in zip(setup.CHAIN_COMPONENTS[:2], names, strict=True))
    ssp = setup.write_ssp(tmp_path / "two_sets.ssp", [source, gain], (), fmus)
    record = ["source.a", "gain.k"]
    lc = run_libcosim(ssp, H, 1.0, record)
    assert (lc["source.a"][0], lc["gain.k"][0]) == (A, K)
    with pytest.raises(InteropError, match="several ParameterSets .*pass parameter_set"):
        run_ecos(ssp, H, 1.0, record)
    ec = run_ecos(ssp, H, 1.0, record, parameter_set="first")
    assert (ec["source.a"][0], ec["gain.k"][0]) == (A, 1.0)  # gain keeps its start value
    with pytest.raises(InteropError, match="no ParameterSet named 'third'"):
        run_ecos(ssp, H, 1.0, record, parameter_set="third")


def test_a_binding_libcosim_ignores_is_reported(libcosim_runtime, ecos_runtime, fmus,
                                                tmp_path):
    """libcosim only logs a warning for a binding to an output; run_libcosim raises."""
    integ = setup.Component("integ", "InteropIntegrator", (("u", "input"), ("x", "output")),
                            {"x": 5.0})
    ssp = setup.write_ssp(tmp_path / "bound_output.ssp", [integ], (), fmus)
    with pytest.raises(InteropError, match=r"libcosim did not apply .*integ\.x = 5\.0"):
        run_libcosim(ssp, H, 1.0, ["integ.x"])
    assert run_ecos(ssp, H, 1.0, ["integ.x"])["integ.x"][0] == 5.0  # ecos sets it anyway


def test_bad_requests_name_the_problem(libcosim_runtime, chain):
    with pytest.raises(InteropError, match="component 'gain' has no variable 'z'; it has k, u, y"):
        run_libcosim(chain["inline"], H, 1.0, ["gain.z"])
    with pytest.raises(InteropError, match="not component.variable"):
        run_libcosim(chain["inline"], H, 1.0, ["nobody.y"])
    with pytest.raises(InteropError, match="whole number of steps"):
        run_libcosim(chain["inline"], 0.3, 1.0)
    with pytest.raises(InteropError, match="no such SSP file"):
        run_libcosim(chain["inline"].with_name("absent.ssp"), H, 1.0)


# ---------------------------------------------------------------------- non-Python hosts


def test_ecos_proxyfmu_processes_run_the_pythonfmu_fmus_with_no_environment_set(ecos_runtime, chain):
    """ecos's proxyfmu programs (not Python) load the FMUs; the native layer starts Python."""
    assert "LD_PRELOAD" not in os.environ and "PYTHONEXECUTABLE" not in os.environ
    assert_exact(run_ecos(chain["proxy"], H, STOP, RECORD), expected("ecos"))


def read_ecos_csv(path: Path) -> dict[str, np.ndarray]:
    """ecos's CSV: 'iterations, time, comp::var[REAL], ...', values with 6 decimals."""
    header = path.read_text().splitlines()[0].split(", ")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    names = [h.replace("::", ".").removesuffix("[REAL]") for h in header]
    return {name: data[:, i] for i, name in enumerate(names)}


def run_ecos_cli(ecos_runtime, target: Path, cwd: Path, env: dict[str, str],
                 *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(ecos_runtime.ecos), "simulate", "--path", str(target), "--stepSize", str(H),
         "--stopTime", str(STOP), "--logLevel", "warn", *extra],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=300, check=False)


def host_env() -> dict[str, str]:
    """This environment without anything set for Python: a non-Python host needs nothing."""
    drop = ("LD_PRELOAD", "PYTHONEXECUTABLE", "PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")
    return {k: v for k, v in os.environ.items() if k not in drop}


def test_ecos_command_line_runs_the_ssp_with_no_environment_set(ecos_runtime, chain, tmp_path):
    proc = run_ecos_cli(ecos_runtime, chain["inline"], tmp_path, host_env(),
                        "--parameterSet", "parameters")
    assert proc.returncode == 0, proc.stderr
    csv = read_ecos_csv(tmp_path / "chain_inline.csv")
    want = expected("ecos")
    for name in RECORD:
        np.testing.assert_allclose(csv[name], want[name], rtol=0, atol=5e-7, err_msg=name)
    np.testing.assert_array_equal(csv["iterations"], np.arange(STEPS + 1))


def test_non_python_host_embeds_this_interpreter_with_numpy_and_scipy(ecos_runtime, fmus,
                                                                      tmp_path):
    facts = tmp_path / "probe.json"
    env = host_env() | {"INTEROP_PROBE_OUT": str(facts)}
    proc = run_ecos_cli(ecos_runtime, fmus["InteropProbe"], tmp_path, env)
    assert proc.returncode == 0, proc.stderr
    probe = json.loads(facts.read_text())
    assert probe["executable"] == sys.executable
    assert probe["prefix"] == sys.prefix
    assert probe["numpy"] == np.__file__
    csv = read_ecos_csv(tmp_path / "InteropProbe.csv")
    assert set(csv["instance.y"]) == {2.0}


# ---------------------------------------------------------------------- process exit

@pytest.fixture(scope="session")
def probe_ssp(tmp_path_factory, fmus):
    """The chain plus a probe FMU that imports numpy and scipy (y = sqrt(9) = 3)."""
    probe = setup.Component("probe", "InteropProbe", (("a", "parameter"), ("y", "output")),
                            {"a": 9.0})
    return setup.write_ssp(tmp_path_factory.mktemp("interop-probe") / "probe.ssp",
                           [probe, *setup.CHAIN_COMPONENTS], setup.CHAIN_CONNECTIONS, fmus)


def in_process_script(ssp: Path) -> str:
    """Python code that runs both tools in its own process."""
    final_x = float(expected("ecos")["integ.x"][-1])
    return textwrap.dedent(f"""
        import scipy.integrate
        import cosim.interop.runners as interop
        for run in (interop.run_libcosim, interop.run_ecos):
            result = run({str(ssp)!r}, {H}, {STOP}, ["probe.y", "integ.x"], isolated=False)
            assert result["probe.y"][-1] == 3.0 and result["integ.x"][-1] == {final_x!r}
        print("ran")
    """)


@pytest.mark.slow
def test_a_process_that_ran_both_tools_in_process_exits_cleanly(libcosim_runtime, ecos_runtime,
                                                                probe_ssp):
    """No crash at exit (docs/fmi-notes.md): the exit status after in-process runs."""
    for _ in range(3):
        proc = subprocess.run([sys.executable, "-c", in_process_script(probe_ssp)],
                              capture_output=True, text=True, timeout=300, env=python_env(),
                              check=False)
        assert (proc.returncode, proc.stdout.strip()) == (0, "ran"), proc.stderr

"""What the redesign of the cosim package promises beyond its old behaviour: the version, the
loop a run used and why, CC with arguments, the SSP schema on read, the parameter sets the
reader keeps, the stop-time check of the cross-check replay, the interfaces read once."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

from cosim.engine import interfaces
from cosim.engine.fmi import State
from cosim.engine.master import Master, RunSettings
from cosim.errors import CosimError, SSPError
from cosim.spiral.crosscheck import CrossCheckSettings, replay
from cosim.ssp.archive import read_model, read_system, write_ssp


def _cli(args, env_extra, tmp_path):
    env = {**os.environ, **env_extra}
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=600)


def test_version_is_the_installed_distribution():
    done = subprocess.run([sys.executable, "-m", "cosim.cli", "--version"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == f"auv-cosim {metadata.version('auv-cosim')}"


def test_a_run_without_the_compiled_loop_says_why_once_and_records_it(spiral_ssp, tmp_path):
    done = _cli(["run", "--system", spiral_ssp, "--stop-time", 1, "--no-plot", "--out", tmp_path / "out"],
                {"AUV_COSIM_PYTHON_LOOP": "1"}, tmp_path)
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if "compiled stepping loop is not used" in line]
    assert warnings == ["auv-cosim: warning: the compiled stepping loop is not used (AUV_COSIM_PYTHON_LOOP is "
                        "set); running the Python loop (same results, slower)"]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["loop"] == "python"


def test_cc_with_arguments_builds_the_compiled_loop(spiral_ssp, tmp_path):
    done = _cli(["run", "--system", spiral_ssp, "--stop-time", 1, "--no-plot", "--out", tmp_path / "out"],
                {"CC": "gcc -g", "AUV_COSIM_CACHE": str(tmp_path / "cache")}, tmp_path)
    assert done.returncode == 0, done.stderr
    assert "not used" not in done.stderr
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["loop"] == "compiled"
    assert [p.name.startswith("master_loop-") for p in (tmp_path / "cache" / "native").glob("*.so")] == [True]


def _ssd_folder(spiral_ssp: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "ssp"
    with zipfile.ZipFile(spiral_ssp) as archive:
        archive.extractall(folder)
    return folder


def test_the_reader_validates_the_ssd_against_the_ssp_1_0_schema(spiral_ssp, tmp_path):
    folder = _ssd_folder(spiral_ssp, tmp_path)
    ssd = folder / "SystemStructure.ssd"
    text = ssd.read_text()
    start, end = text.index("<ssd:Connections>"), text.index("</ssd:Connections>") + len("</ssd:Connections>")
    ssd.write_text(text[:start] + "<ssd:Connections/>" + text[end:])  # schema: one Connection at least
    with pytest.raises(SSPError, match=r"(?s)not valid against the SSP 1\.0 schema .*line \d+: .*Connections.: Missing child"):
        read_system(folder)


def test_the_model_keeps_each_components_named_parameter_sets(spiral_ssp, tmp_path):
    bound = read_system(spiral_ssp).with_parameters({"plant.m": 200.0, "controller.K.x": 0.3})
    model = read_model(write_ssp(bound, tmp_path / "bound.ssp"))
    sets = {name: [(s.name, dict(s.values)) for s in found] for name, found in model.parameter_sets.items()}
    assert sets["plant"] == [("initialValues", dict(bound.component("plant").parameters))]
    assert sets["controller"] == [("initialValues", dict(bound.component("controller").parameters))]
    assert model.system == bound and model.proxied == frozenset()


def test_the_cross_check_replay_refuses_a_stop_time_off_the_grid(fmu_dir):
    with pytest.raises(CosimError, match="not a whole number of steps of 0.05 s"):
        replay(fmu_dir / "SpiralReference.fmu", None, ["p_d.x"], CrossCheckSettings(stop_time=1.01))


def test_a_run_reads_each_model_description_once(spiral_ssp, monkeypatch):
    reads = []
    real = interfaces.read_model_description

    def counting(path, *args, **kwargs):
        reads.append(Path(path).name)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(interfaces, "read_model_description", counting)
    system = read_system(spiral_ssp).with_interfaces()
    run = Master(system.with_parameters({"plant.m": 200.0}), RunSettings(step=0.05, stop_time=1.0)).run()
    assert run.completed and sorted(reads) == sorted(c.fmu_name for c in system.components)


def test_one_lifecycle_state_owned_by_the_instance(spiral_ssp):
    from cosim.engine.fmi import instance_for

    system = read_system(spiral_ssp)
    inst = instance_for("reference", system.source_path("reference"))
    assert inst.state is State.NEW
    inst.instantiate()
    assert inst.state is State.LIVE
    inst.setup_experiment(0.0)  # (FMI allows Terminate only once initialized)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    assert inst.terminate() and inst.state is State.TERMINATED
    inst.reset()
    assert inst.state is State.LIVE
    inst.free()
    assert inst.state is State.FREED
    inst.free()  # freeing twice calls nothing
    assert inst.state is State.FREED


def test_the_system_proposes_its_step_and_the_settings_take_it(spiral_ssp, tmp_path):
    from cosim.engine.system import System

    system = read_system(spiral_ssp)
    assert (system.step, system.stop_time) == (0.05, 300.0)
    again = read_system(write_ssp(system.with_parameters({"plant.m": 200.0}), tmp_path / "again.ssp"))
    assert again.step == 0.05
    master = Master(system, RunSettings(stop_time=1.0))
    assert (master.settings.step, master.n) == (0.05, 20)
    bare = System("bare", system.components, system.connections, base_dir=system.base_dir)
    with pytest.raises(CosimError, match=r"system 'bare': no step \(RunSettings\(step=\.\.\.\); .* and no stop_time"):
        Master(bare, RunSettings())


def test_the_run_service_plans_the_recording_before_it_builds_the_master_once(spiral_ssp, tmp_path, monkeypatch):
    from cosim import runs
    from cosim.engine import master

    built = []
    real = master.Master.__init__

    def counting(self, *args, **kwargs):
        built.append(1)
        real(self, *args, **kwargs)

    monkeypatch.setattr(master.Master, "__init__", counting)
    monkeypatch.setenv("AUV_COSIM_MAX_MEMORY_MB", "0.001")
    outcome = runs.simulate(read_system(spiral_ssp), RunSettings(stop_time=2.0), out=tmp_path)
    assert built == [1] and outcome.streamed and outcome.status == "completed" and outcome.tracking
    assert outcome.run.result.shape == (0,) and outcome.run.time_reached == 2.0
    assert outcome.summary["time_reached_s"] == 2.0 and outcome.summary["steps"] == 40
    from cosim.engine.results import read_csv

    assert len(read_csv(outcome.results_path)) == 41


def test_the_compiled_loop_takes_its_codes_from_python():
    from cosim.engine import loop

    header = loop.codes_header()
    assert all(f"#define {name} {value}\n" in header for name, value in loop.CODES.items())
    source = loop.SOURCE.read_text(encoding="utf-8")
    assert f'#include "{loop.CODES_HEADER}"' in source
    assert "enum {" not in source and "#define TERMINATED" not in source


def test_one_rule_says_which_fmi_versions_run(spiral_ssp):
    from fmpy import read_model_description

    from cosim.engine.fmi import instance_for, unsupported_version
    from cosim.errors import FMUError
    from cosim.studies.pool import InstancePool

    path = read_system(spiral_ssp).source_path("reference")
    md = read_model_description(str(path))
    assert unsupported_version(md) is None
    md.fmiVersion = "1.0"
    reason = unsupported_version(md)
    assert reason == "FMI 1.0 FMUs are not supported (FMI 2.0 and 3.0 are)"
    for factory in (instance_for, InstancePool()):
        with pytest.raises(FMUError, match=r"FMI 1\.0 FMUs are not supported"):
            factory("reference", path, md)

"""FMI cross-check folders: layout, meaningful inputs, and FMPy reproducing every reference
(and rejecting a perturbed one) with the same check code."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.util import read_ref_opt_file

from controller import Spiral
from cosim.spiral.build import BUILT_MODELS
from cosim.cli.commands import main
from cosim.spiral.crosscheck import MAX_CSV_BYTES, CrossCheckSettings, check_cross_check
from cosim.engine.results import read_csv, write_csv
from fmu_src import interface as io

# slow: the cross-check folders of both FMI versions take seconds to write
pytestmark = pytest.mark.slow

MODELS = ("AUVPlant", "BacksteppingController", "SpiralReference", "OceanCurrent")  # the spiral system's
VERSIONS = (2, 3)


def folder_of(cross_check_dirs, version, model):
    return cross_check_dirs[version] / model


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_folder_has_the_cross_check_layout(cross_check_dirs, version, model):
    folder = folder_of(cross_check_dirs, version, model)
    md = read_model_description(str(folder / f"{model}.fmu"))
    assert md.fmiVersion == f"{version}.0"
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    expected = {f"{model}.fmu", f"{model}_ref.csv", f"{model}_ref.opt", "ReadMe.md"}
    if inputs:
        expected.add(f"{model}_in.csv")
    assert {p.name for p in folder.iterdir()} == expected
    opts = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    settings = CrossCheckSettings()
    assert (opts["StartTime"], opts["StopTime"], opts["StepSize"], opts["RelTol"]) == (
        settings.start_time, settings.stop_time, settings.step, settings.rel_tol)
    for csv in folder.glob("*.csv"):
        assert csv.stat().st_size < MAX_CSV_BYTES, csv.name
        assert csv.read_text().splitlines()[0].startswith('"time",')
    ref = read_csv(folder / f"{model}_ref.csv")
    assert ref["time"][0] == 0.0 and ref["time"][-1] == 60.0 and len(ref) == 1201
    assert set(ref.dtype.names[1:]) <= set(outputs)
    if inputs:
        assert list(read_csv(folder / f"{model}_in.csv").dtype.names[1:]) == inputs
    readme = (folder / "ReadMe.md").read_text()
    assert "How the reference was produced" in readme and "doStep" in readme


def test_inputs_are_the_signals_of_the_spiral_cosimulation(cross_check_dirs):
    base = cross_check_dirs[2]
    plant_in = read_csv(base / "AUVPlant" / "AUVPlant_in.csv")
    ctrl_in = read_csv(base / "BacksteppingController" / "BacksteppingController_in.csv")
    plant_ref = read_csv(base / "AUVPlant" / "AUVPlant_ref.csv")
    # the plant gets the controller's tau: 644 N at t0 from the initial error (-3, -3, 2) m
    assert plant_in["tau.X"][0] == pytest.approx(644.17, abs=0.05)  # 680.09 without the feed-forward
    assert np.abs(plant_in["tau.X"]).max() > 100 and np.ptp(plant_in["tau.N"]) > 10
    # the controller gets the plant state (the plant's reference) and the analytic spiral
    for name in ("eta.x", "eta.psi", "nu.u"):
        assert np.array_equal(ctrl_in[name], plant_ref[name])
    p, v, a = np.array([np.concatenate(Spiral().evaluate(t)) for t in ctrl_in["time"]]).T.reshape(3, 3, -1)
    assert np.abs(np.column_stack([ctrl_in[n] for n in io.P_D]) - p.T).max() < 1e-12
    assert (ctrl_in["eta.x"][0], ctrl_in["eta.y"][0], ctrl_in["eta.z"][0]) == (-3.0, 17.0, 2.0)
    # the tracking error shrinks over the minute: the inputs are a closed-loop run
    e = np.hypot(ctrl_in["eta.x"] - ctrl_in["p_d.x"], ctrl_in["eta.y"] - ctrl_in["p_d.y"])
    assert e[0] > 4 and e[-1] < 0.2


def test_fmi3_folders_hold_the_same_signals_as_fmi2(cross_check_dirs):
    for model in MODELS:
        for name in (f"{model}_ref.csv", f"{model}_in.csv"):
            a, b = (cross_check_dirs[v] / model / name for v in VERSIONS)
            if a.exists():
                assert a.read_text() == b.read_text(), name


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_reproduces_the_reference(cross_check_dirs, version, model):
    """fmpy.simulate_fmu on _in.csv with the _ref.opt settings: every sample inside FMPy's band
    (fmpy.util.validate_result 0 %), fmpy.cross_check.validate_result without a problem, and
    in fact equal to the reference to round-off (FMPy's step sizes differ from h in the last bits)."""
    report = check_cross_check(folder_of(cross_check_dirs, version, model))
    assert report.problems == []
    assert report.passed and report.rel_out == 0.0
    assert report.max_abs_difference is not None and report.max_abs_difference < 1e-9


def _perturb(folder, tmp_path, variable, fraction):
    """A copy of the folder whose reference has ``variable`` offset by ``fraction`` of its range."""
    copy = tmp_path / folder.name
    shutil.copytree(folder, copy)
    ref_path = copy / f"{folder.name}_ref.csv"
    ref = read_csv(ref_path)
    ref[variable] = ref[variable] + fraction * np.ptp(ref[variable])
    write_csv(ref, ref_path)
    return copy


@pytest.mark.parametrize("model, variable", [
    ("AUVPlant", "eta.z"), ("BacksteppingController", "tau.M"), ("SpiralReference", "p_d_dot.x"),
])
def test_a_perturbed_reference_is_rejected(cross_check_dirs, tmp_path, model, variable):
    copy = _perturb(folder_of(cross_check_dirs, 2, model), tmp_path, variable, 0.3)
    report = check_cross_check(copy)
    assert not report.passed
    assert report.rel_out > 0.1
    assert any(f'"{variable}"' in p for p in report.problems)


def test_a_slightly_perturbed_fmi3_reference_is_rejected(cross_check_dirs, tmp_path):
    """An offset of a quarter of FMPy's band width (10 % of the range) moves part of the
    samples out of the band: rejected by the score, although the repository check allows
    up to 10 % outliers."""
    copy = _perturb(folder_of(cross_check_dirs, 3, "AUVPlant"), tmp_path, "nu.u", 0.11)
    report = check_cross_check(copy)
    assert not report.passed and 0 < report.rel_out


def test_missing_input_file_is_reported(cross_check_dirs, tmp_path):
    copy = tmp_path / "AUVPlant"
    shutil.copytree(folder_of(cross_check_dirs, 2, "AUVPlant"), copy)
    (copy / "AUVPlant_in.csv").unlink()
    assert any("AUVPlant_in.csv" in p for p in check_cross_check(copy).problems)


def test_build_and_validate_commands(tmp_path, capsys):
    """``auv-cosim build --fmi 3 --cross-check`` writes both FMU sets and their cross-check
    folders; ``auv-cosim validate`` passes a cross-check folder and fails a perturbed one."""
    out = tmp_path / "fmus"
    assert main(["build", "--out", str(out), "--fmi", "3", "--cross-check", "--no-native"]) == 0
    for base in (out, out / "fmi3"):
        assert {p.name for p in base.glob("*.fmu")} == {f"{m}.fmu" for m in BUILT_MODELS}
        assert (base / "spiral.ssp").is_file()
        assert {p.name for p in (base / "cross-check").iterdir()} == set(MODELS)
    assert read_model_description(str(out / "fmi3" / "AUVPlant.fmu")).fmiVersion == "3.0"
    capsys.readouterr()
    folder = out / "fmi3" / "cross-check" / "BacksteppingController"
    assert main(["validate", str(folder)]) == 0
    # it says what it measured: none of FMPy's samples outside the band, and the largest difference
    said = capsys.readouterr().out.strip()
    assert said.startswith(f"{folder}: valid (0.0 % of FMPy's samples outside the reference's band")
    assert float(said.split("largest |FMPy - reference| ")[1].split()[0]) < 1e-9, said
    bad = _perturb(out / "cross-check" / "SpiralReference", tmp_path / "bad", "p_d.y", 0.3)
    assert main(["validate", str(bad)]) == 1
    assert "outside" in capsys.readouterr().out
    # the parent of cross-check folders: what a cross-check folder is, and the ones it holds
    assert main(["validate", str(out / "cross-check")]) == 1
    said = capsys.readouterr().out
    assert "a cross-check folder <ModelName>/ holds <ModelName>.fmu, <ModelName>_ref.csv and" in said
    assert "it holds the cross-check folders AUVPlant/, BacksteppingController/, OceanCurrent/, SpiralReference/" \
        in said

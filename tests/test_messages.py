"""Inputs that used to end in a traceback or a poor message: each gives one clear line naming
the cause and what is expected (corrupt FMUs, escaping sources and ``--out`` files are in
tests/test_hostile.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.engine.results import read_csv


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str, command: str = "run") -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"auv-cosim {command}: error: ") and "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("step, rows, size", [("1e-9", "300000000001 rows", "TB"), ("1e-6", "300000001 rows", "")])
def test_a_step_too_small_for_the_disk_is_refused_with_the_figures(spiral_ssp, tmp_path, capsys, monkeypatch,
                                                                    step, rows, size):
    if step == "1e-6":  # make the 1e-6 run too large for any disk, whatever this machine's free space
        monkeypatch.setattr("cosim.engine.results.CSV_BYTES_PER_VALUE", 10**9)
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--step", step, "--out", tmp_path / "o"], capsys)
    assert code == 1
    line = one_error_line(err)
    assert f"--step {float(step):g} s to 300 s would record {rows} of " in line
    assert size in line and "in memory" in line and "of CSV" in line and "free in" in line
    assert "choose a larger --step or a shorter --stop-time" in line
    assert not (tmp_path / "o" / "results.csv").exists()


def test_a_run_too_large_for_memory_streams_to_disk_with_the_same_results(spiral_ssp, tmp_path, capsys,
                                                                          monkeypatch):
    args = ["run", "--system", spiral_ssp, "--stop-time", "120", "--no-plot"]
    assert run_cli([*args, "--out", tmp_path / "memory"], capsys)[0] == 0
    monkeypatch.setenv("AUV_COSIM_MAX_MEMORY_MB", "0.5")  # 2401 rows of 41 values: 0.79 MB
    code, out, err = run_cli([*args, "--out", tmp_path / "streamed"], capsys)
    assert code == 0, err
    assert f"streaming the results to {tmp_path / 'streamed' / 'results.csv'} as the run goes: 2401 rows" in err
    a, b = read_csv(tmp_path / "memory" / "results.csv"), read_csv(tmp_path / "streamed" / "results.csv")
    assert a.dtype == b.dtype and np.array_equal(a.view(np.float64), b.view(np.float64))
    s_a = json.loads((tmp_path / "memory" / "summary.json").read_text())
    s_b = json.loads((tmp_path / "streamed" / "summary.json").read_text())
    for key in ("final_error_m", "max_error_after_100s_m", "settle_time_10cm_s", "time_reached_s", "steps"):
        assert s_a[key] == s_b[key], key
    assert s_b["rms_error_after_100s_m"] == pytest.approx(s_a["rms_error_after_100s_m"], rel=1e-12)
    assert "\r" not in err  # no progress display when stderr is not a terminal


def test_a_step_longer_than_the_run_proposes_only_valid_stop_times(spiral_ssp, tmp_path, capsys):
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--step", "400", "--out", tmp_path], capsys)
    line = one_error_line(err)
    assert code == 1 and "choose a stop time of 400 s or a step of at most 300 s" in line
    assert "stop time of 0 " not in line


@pytest.mark.parametrize("value", ["inf", "nan", "-5", "0"])
def test_reference_refuses_a_stop_time_that_is_not_a_finite_positive_number(tmp_path, capsys, value):
    code, _, err = run_cli(["reference", "--stop-time", value, "--out", tmp_path], capsys)
    line = one_error_line(err, "reference")
    assert code == 1 and f"--stop-time {float(value)!r}: the stop time must be a finite number > 0 s" in line
    assert "t = nan" not in line


def test_a_diverging_gain_fails_in_one_line_with_the_log_in_the_summary(spiral_ssp, tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--stop-time", "5", "--param", "controller.K.x=1e12",
                            "--out", out], capsys)
    assert code == 1
    line = one_error_line(err)
    assert "component '" in line and "returned fmi2" in line and "at t = " in line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"].splitlines()[0] in line
    assert summary["final_error_m"] is None and summary["time_reached_s"] < 5.0  # no number from a partial run
    assert read_csv(out / "results.csv")["time"][-1] == summary["time_reached_s"]


def test_a_run_shorter_than_100_s_says_the_steady_state_does_not_apply(spiral_ssp, tmp_path, capsys):
    code, out, err = run_cli(["run", "--system", spiral_ssp, "--stop-time", "20", "--out", tmp_path, "--no-plot"],
                             capsys)
    assert code == 0, err
    assert "max error after 100 s        n/a: the run is shorter than 100 s" in out
    assert "never" not in out.split("max error after 100 s")[1].splitlines()[0]


def test_the_summary_records_how_the_run_was_made(spiral_ssp, fmu_dir, tmp_path, capsys):
    import hashlib

    out = tmp_path / "o"
    args = ["run", "--system", spiral_ssp, "--stop-time", "2", "--step", "0.1", "--algorithm", "jacobi",
            "--param", "reference.radius=25", "--param", "plant.m=183", "--replace",
            f"controller={fmu_dir / 'BacksteppingController.fmu'}", "--out", out]
    code, _, err = run_cli(args, capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    p = summary["provenance"]
    assert summary["status"] == "completed" and summary["time_reached_s"] == 2.0
    assert p["argv"] == ["auv-cosim", *map(str, args)]
    assert p["system"]["sha256"] == hashlib.sha256(spiral_ssp.read_bytes()).hexdigest()
    assert p["parameters"] == {"reference.radius": 25.0, "plant.m": 183.0}
    controller = fmu_dir / "BacksteppingController.fmu"
    assert p["replacements"]["controller"]["sha256"] == hashlib.sha256(controller.read_bytes()).hexdigest()
    assert (p["algorithm"], p["step_s"], p["stop_time_s"]) == ("jacobi", 0.1, 2.0)
    assert set(p["versions"]) >= {"auv-cosim", "fmpy", "pythonfmu", "pythonfmu3", "python"}
    assert p["versions"]["fmpy"] and p["platform"]["system"]
    assert p["started"] <= p["ended"]


def test_figure_titles_name_the_parameters_that_differ_from_the_defaults():
    from cosim.cli.commands import _changed, _title

    changed = _changed({"reference.radius": 25.0, "plant.m": 183.0}, {"reference.radius": 20.0, "plant.m": 183})
    assert changed == {"reference.radius": 25.0}  # plant.m = 183 is the default
    assert _title("co-simulation, h = 0.05 s, jacobi", changed, {"plant": "/x/AUVPlantC.fmu"}) == \
        "co-simulation, h = 0.05 s, jacobi; reference.radius = 25, plant = AUVPlantC.fmu"
    assert _title("continuous-time reference", {}) == "continuous-time reference"

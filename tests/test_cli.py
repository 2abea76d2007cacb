"""The auv-cosim command as a user runs it: files written, exit status and messages."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.cli.commands import main
from cosim.engine.results import read_csv
from cosim.spiral.scenario import spiral_system
from cosim.ssp.archive import read_system
from cosim.spiral.summary import RECORD_KEYS


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.slow
def test_plain_run_builds_the_fmus_on_demand(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("AUV_COSIM_CACHE", str(tmp_path / "cache"))
    code, out, err = run_cli(["run", "--stop-time", "2", "--out", tmp_path / "r", "--no-plot"], capsys)
    assert code == 0, err
    assert "building the FMUs" in err
    built = list((tmp_path / "cache").rglob("spiral.ssp"))
    assert len(built) == 1 and (built[0].parent / "AUVPlant.fmu").is_file()
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert list(summary) == list(RECORD_KEYS) and summary["steps"] == 40
    code, out, err = run_cli(["run", "--stop-time", "1", "--out", tmp_path / "r2", "--no-plot"], capsys)
    assert code == 0 and "building" not in err  # the cache is reused


@pytest.mark.slow
def test_run_writes_results_summary_and_figures(spiral_ssp, tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = run_cli(["run", "--system", spiral_ssp, "--stop-time", "120", "--out", out], capsys)
    assert code == 0, err
    for name in ("results.csv", "summary.json", "trajectory.png", "errors.png", "controls.png"):
        assert (out / name).stat().st_size > 0
    result = read_csv(out / "results.csv")
    assert result.dtype.names[0] == "time" and "plant.eta.x" in result.dtype.names
    assert "controller.tau.X" in result.dtype.names and "reference.p_d.x" in result.dtype.names
    assert len(result) == 2401 and result["time"][-1] == 120.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algorithm"] == "gauss-seidel" and summary["step_s"] == 0.05
    assert summary["final_error_m"] < 1e-5  # sampling compensation: 3.9e-6 m at 120 s
    assert summary["settle_time_10cm_s"] == pytest.approx(20.6, abs=0.5)
    assert "final error" in stdout


def test_run_without_sampling_compensation_has_the_sampled_data_bias(spiral_ssp, tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = run_cli(["run", "--system", spiral_ssp, "--stop-time", "120", "--out", out, "--no-plot",
                                 "--param", "controller.compensate_sampling=false",
                                 "--param", "controller.current_estimation=false",
                                 "--param", "controller.integral_action=false"], capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["final_error_m"] == pytest.approx(0.0335, rel=0.05)
    assert summary["settle_time_10cm_s"] == pytest.approx(23.0, abs=1.0)


@pytest.mark.slow
def test_reference_command_matches_scenario_A(tmp_path, capsys):
    out = tmp_path / "ref"
    code, stdout, err = run_cli(["reference", "--out", out, "--no-plot"], capsys)
    assert code == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["algorithm"] == "reference" and list(s) == list(RECORD_KEYS)
    assert s["final_error_m"] < 1e-6 and s["max_error_after_100s_m"] < 1e-6
    assert s["settle_time_10cm_s"] == pytest.approx(20.15, abs=0.5)  # docs/control.md, scenario A
    assert s["settle_time_1cm_s"] == pytest.approx(31.7, abs=0.5)
    assert s["peak_abs_tau"]["X"] == pytest.approx(644, rel=0.02)
    assert s["mean_tau_after_100s"]["X"] == pytest.approx(66.2, abs=1.5)
    assert s["wall_time_s"] < 60


def test_a_parameter_name_means_the_same_in_run_and_reference(spiral_ssp, tmp_path, capsys):
    params = ["--param", "reference.radius=30", "--param", "plant.eta0.y=27", "--param", "controller.K.x=0.3"]
    assert run_cli(["run", "--system", spiral_ssp, "--stop-time", "60", "--out", tmp_path / "c", "--no-plot", *params],
                   capsys)[0] == 0
    assert run_cli(["reference", "--stop-time", "60", "--out", tmp_path / "r", "--no-plot", *params], capsys)[0] == 0
    c, r = read_csv(tmp_path / "c" / "results.csv"), read_csv(tmp_path / "r" / "results.csv")
    assert np.abs(c["reference.p_d.x"]).max() == pytest.approx(30.0, rel=1e-3)
    assert np.abs(r["reference.p_d.x"]).max() == pytest.approx(30.0, rel=1e-3)
    assert c["plant.eta.y"][0] == r["plant.eta.y"][0] == 27.0
    # the sampled-data run tracks the continuous one to the bias of the zero-order hold
    d = np.hypot(c["plant.eta.x"] - r["plant.eta.x"], c["plant.eta.y"] - r["plant.eta.y"])
    assert d[c["time"] >= 40].max() < 0.1


@pytest.mark.parametrize("command", ["run", "reference"])
def test_unknown_parameter_lists_the_valid_names(spiral_ssp, tmp_path, capsys, command):
    extra = ["--system", spiral_ssp] if command == "run" else []
    code, _, err = run_cli([command, *extra, "--param", "controller.K.q=1", "--out", tmp_path], capsys)
    assert code == 1
    assert "controller.K.q" in err and "valid names" in err and "controller.K.x" in err and "controller.k_q" in err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--step", "0"], "step must be a finite number > 0"),
        (["--step", "-0.05"], "step must be a finite number > 0"),
        (["--stop-time", "10.01"], "not a whole number of steps"),
        (["--param", "plant.m=heavy"], "expected a number"),
        (["--replace", "plant=/no/such.fmu"], "not found"),
    ],
)
def test_bad_run_input_gets_a_clear_error(spiral_ssp, tmp_path, capsys, args, message):
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--out", tmp_path, *args], capsys)
    assert code == 1 and message in err
    assert not (tmp_path / "results.csv").exists()


def test_malformed_and_truncated_ssp_files_are_refused(spiral_ssp, tmp_path, capsys):
    garbage = tmp_path / "garbage.ssp"
    garbage.write_bytes(b"this is not a zip archive")
    code, _, err = run_cli(["run", "--system", garbage, "--out", tmp_path / "o"], capsys)
    assert code == 1 and "garbage.ssp" in err
    truncated = tmp_path / "truncated.ssp"
    data = spiral_ssp.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    code, _, err = run_cli(["run", "--system", truncated, "--out", tmp_path / "o"], capsys)
    assert code == 1 and "truncated.ssp" in err
    code, out, _ = run_cli(["validate", truncated], capsys)
    assert code == 1 and "problem" in out


def test_an_fmu_failing_at_one_second_fails_the_run_and_keeps_the_rows(spiral_ssp, faulty_plant, tmp_path, capsys):
    out = tmp_path / "fail"
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--replace", f"plant={faulty_plant}", "--out", out], capsys)
    assert code != 0
    assert "plant" in err and "FaultyPlant.fmu" in err and "t = 1.0 s" in err and "fmi2DoStep" in err
    result = read_csv(out / "results.csv")
    assert len(result) == 21 and result["time"][-1] == 1.0
    assert (out / "summary.json").is_file()


def test_replacement_with_another_interface_is_refused(spiral_ssp, fmu_dir, tmp_path, capsys):
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--replace", f"plant={fmu_dir / 'SpiralReference.fmu'}",
                            "--out", tmp_path], capsys)
    assert code == 1 and "tau.X" in err and "eta.x" in err


def test_shipped_spiral_ssp_is_valid_and_reads_back_as_the_spiral_system(spiral_ssp, fmu_dir, capsys):
    code, out, _ = run_cli(["validate", spiral_ssp, fmu_dir / "AUVPlant.fmu"], capsys)
    assert code == 0 and out.count("valid") == 2
    assert read_system(spiral_ssp) == spiral_system(fmu_dir)


@pytest.mark.slow
def test_build_command_writes_the_fmus_and_the_system(tmp_path, capsys):
    code, out, err = run_cli(["build", "--out", tmp_path, "--no-native"], capsys)
    assert code == 0, err
    for name in ("AUVPlant.fmu", "BacksteppingController.fmu", "SpiralReference.fmu", "spiral.ssp"):
        assert (tmp_path / name).is_file()


def test_run_of_a_system_without_the_tracking_columns_writes_its_results(tmp_path, capsys):
    """Any SSP runs: results.csv is written; the tracking summary and figures are left out, said so."""
    from fmu_factory import build, declare

    from cosim.ssp.archive import write_ssp
    from cosim.engine.system import Component, Connection, System

    a = declare(build("cosim_test_mixed.py", tmp_path / "raw"), tmp_path / "A.fmu", dependencies={"c": [], "y": ["u"]})
    b = declare(build("cosim_test_controller.py", tmp_path / "raw"), tmp_path / "B.fmu", dependencies={"y": ["r", "u"]})
    ssp = write_ssp(System("pair", (Component("a", a, {}), Component("b", b, {})),
                           (Connection("a", "c", "b", "r"), Connection("b", "y", "a", "u"))), tmp_path / "pair.ssp")
    code, out, err = run_cli(["run", "--system", ssp, "--stop-time", "2", "--step", "0.5", "--out", tmp_path / "o"],
                             capsys)
    assert code == 0, err
    result = read_csv(tmp_path / "o" / "results.csv")
    assert len(result) == 5 and np.array_equal(result["b.y"], 2 * result["a.c"])
    assert "no metrics or figures: the system has no plant.eta.x" in out
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["time_reached_s"] == 2.0 and summary["steps"] == 4
    assert summary["final_error_m"] is None and summary["provenance"]["step_s"] == 0.5
    assert not list((tmp_path / "o").glob("*.png"))


@pytest.mark.slow
def test_a_build_time_initial_state_is_not_overridden_by_the_system(tmp_path, capsys):
    code, _, err = run_cli(["build", "--out", tmp_path / "b", "--no-native", "--param", "plant.eta0.x=5"], capsys)
    assert code == 0, err
    code, _, err = run_cli(["run", "--system", tmp_path / "b" / "spiral.ssp", "--stop-time", "1", "--out",
                            tmp_path / "r", "--no-plot"], capsys)
    assert code == 0, err
    assert read_csv(tmp_path / "r" / "results.csv")["plant.eta.x"][0] == 5.0


def test_build_refuses_a_default_its_fmu_refuses_with_the_message_run_gives(tmp_path, spiral_ssp, capsys):
    out = tmp_path / "fmus"
    assert main(["build", "--out", str(out), "--no-native", "--param", "reference.radius=-1"]) == 1
    built = capsys.readouterr().err
    assert "SpiralReference: reference parameter radius must be >= 0 m, got -1.0" in built
    assert not out.exists() or not any(out.iterdir())  # nothing was built
    assert main(["run", "--system", str(spiral_ssp), "--param", "reference.radius=-1", "--out", str(tmp_path / "r"),
                 "--no-plot"]) == 1
    assert "reference parameter radius must be >= 0 m, got -1.0" in capsys.readouterr().err


@pytest.mark.slow
def test_figures_are_drawn_beside_the_run_as_they_would_be_in_it(spiral_ssp, tmp_path, capsys):
    """The figures the forked drawer writes are those of plot_all in the command's process,
    byte for byte; --no-plot forks nothing and draws nothing."""
    from cosim.spiral.drawing import FigureDrawer
    from cosim.spiral.figures import FIGURE_FILES

    out = tmp_path / "run"
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--stop-time", "120", "--out", out], capsys)
    assert code == 0, err
    result = read_csv(out / "results.csv")
    for fork in (True, False):
        with FigureDrawer(fork=fork) as drawer:
            assert drawer.forked == fork or not fork
            drawer.draw(result, tmp_path / f"fork-{fork}", title="co-simulation, h = 0.05 s, gauss-seidel")
            paths = drawer.wait()
        assert [p.name for p in paths] == list(FIGURE_FILES)
    for name in FIGURE_FILES:
        assert (tmp_path / "fork-True" / name).read_bytes() == (tmp_path / "fork-False" / name).read_bytes()
        assert (out / name).read_bytes() == (tmp_path / "fork-True" / name).read_bytes()
    bare = tmp_path / "bare"
    assert run_cli(["run", "--system", spiral_ssp, "--stop-time", "120", "--out", bare, "--no-plot"], capsys)[0] == 0
    assert not list(bare.glob("*.png"))


def test_a_stopped_drawer_writes_no_more_figures_and_says_which_it_wrote(spiral_ssp, tmp_path, capsys):
    from cosim.spiral.drawing import FigureDrawer

    out = tmp_path / "run"
    assert run_cli(["run", "--system", spiral_ssp, "--stop-time", "120", "--out", out, "--no-plot"], capsys)[0] == 0
    result = read_csv(out / "results.csv")
    with FigureDrawer() as drawer:
        if not drawer.forked:
            pytest.skip("this process runs other threads: the figures are drawn in it, not forked")
        drawer.draw(result, tmp_path / "stopped")
        drawn = drawer.wait(stop=lambda: True)  # stopped at once
    written = sorted(p.name for p in (tmp_path / "stopped").glob("*"))
    assert written == sorted(p.name for p in drawn)  # no temporary file left, none unreported
    assert len(drawn) < 3

"""``auv-cosim study sampling``: the error against the controller's step, compensation off and on."""

from __future__ import annotations

import contextlib
import io

import pyarrow.parquet as pq
import pytest

from cosim.cli.commands import main


def study(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def sampling_study(fmu_dir, tmp_path_factory):
    """The study of the paper's law (no current estimation, no integral action: integral action
    would take the sampled-data bias of the uncompensated law for a disturbance and reject it)."""
    from cosim.spiral.scenario import spiral_system
    from cosim.ssp.archive import write_ssp

    folder = tmp_path_factory.mktemp("study") / "sampling"
    paper = spiral_system(fmu_dir).with_parameters({"controller.current_estimation": False,
                                                    "controller.integral_action": False})
    system = write_ssp(paper, folder.parent / "paper.ssp")
    args = ["study", "sampling", "--system", system, "--steps", "0.1,0.5", "--stop-time", "120",
            "--workers", "2", "--no-progress", "--out", folder]
    code, out, err = study(args)
    assert code == 0, err
    return folder, args, out


@pytest.mark.slow
def test_table_figure_and_printed_summary(sampling_study):
    folder, _, out = sampling_study
    rows = pq.read_table(folder / "sampling.parquet").to_pylist()
    assert [(r["step_s"], r["compensate_sampling"], r["algorithm"]) for r in rows] == [
        (None, None, "reference"), (0.1, False, "gauss-seidel"), (0.1, True, "gauss-seidel"),
        (0.5, False, "gauss-seidel"), (0.5, True, "gauss-seidel")]
    by = {(r["step_s"], r["compensate_sampling"]): r for r in rows}
    reference = rows[0]
    assert reference["status"] == "ok" and reference["final_error_m"] < 1e-5
    assert by[0.1, False]["final_error_m"] == pytest.approx(0.0696, rel=0.05)  # 0.67 h m
    assert by[0.1, True]["final_error_m"] < 1e-4  # measured 1.6e-5 m at 300 s
    assert by[0.5, True]["status"] == "ok" and by[0.5, True]["max_error_after_100s_m"] < 1e-2
    diverged = by[0.5, False]
    assert diverged["status"] == "failed"  # (its errors are those of the rows before the divergence)
    assert "the closed loop diverged" in diverged["error"] and "h = 0.5 s is likely too large" in diverged["error"]
    assert (folder / "sampling.png").stat().st_size > 10_000
    assert "continuous design: final" in out and "diverged" in out
    # the table names the controller setting the system binds (here the paper's law), then the steps
    heading, table = (folder / "summary.txt").read_text().split("\n", 1)
    assert heading == "controller: paper = the paper's law (no current estimation, no integral action)"
    assert table.lstrip().startswith("h   off: final") and heading in out


def test_a_rerun_recomputes_nothing(sampling_study):
    folder, args, _ = sampling_study
    code, out, err = study(args)
    assert code == 0, err
    assert "5 of 5 cases finished, 5 of them before this run" in out


def test_bad_steps_are_refused(spiral_ssp, tmp_path):
    code, _, err = study(["study", "sampling", "--system", spiral_ssp, "--steps", "0.1,0.07", "--out", tmp_path / "s"])
    assert code != 0 and "step 0.07 s" in err and "not a whole number of steps" in err
    code, _, err = study(["study", "sampling", "--system", spiral_ssp, "--steps", "0.1,x", "--out", tmp_path / "s"])
    assert code != 0 and "--steps '0.1,x': expected comma-separated numbers" in err


def test_the_figure_names_the_controller_and_labels_the_steps_in_decimals(tmp_path, monkeypatch):
    from cosim.studies.steps import step_figure

    figures = []
    monkeypatch.setattr("cosim.spiral.figures.save_figure", lambda figure, path: figures.append(figure) or path)
    rows = [{"step_s": h, "compensate_sampling": on, "status": "ok", "final_error_m": (0.67 if not on else 1e-3) * h,
             "max_error_after_100s_m": None, "error": None} for h in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5)
            for on in (False, True)]
    step_figure(rows, tmp_path / "sampling.png", "gauss-seidel", "controller: default = the controller's defaults")
    (figure,) = figures
    ax = figure.axes[0]
    figure.canvas.draw()
    assert ax.get_title().endswith("\ncontroller: default = the controller's defaults")
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0.01", "0.02", "0.05", "0.1", "0.2", "0.5"]
    assert not any(t.get_text() for t in ax.get_xticklabels(minor=True))
    assert ax.get_xscale() == ax.get_yscale() == "log"

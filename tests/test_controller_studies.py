"""The studies with both controller settings: the current study, and the Monte Carlo study's
draws of the damping and the added masses (the hull symmetry) side by side.

The studies run through ``auv-cosim study ...`` in this process, on the spiral system the
session fixture built; their runs are short (120 s, the error measured after 100 s).
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim.cli.commands import main
from cosim.errors import CosimError
from cosim.studies.controllers import CONTROLLER, parse_controllers, setting_of, system_setting, with_controllers
from cosim.studies.cases import Case
from cosim.studies.current import GaussMarkov, current_cases
from cosim.studies.montecarlo import SYMMETRIC_PAIRS, UNCERTAIN_PARAMETERS, Uncertainty, montecarlo_cases
from cosim.ssp.archive import read_system

NOMINAL = {**{f"plant.{p}": float(i + 1) for i, p in enumerate(UNCERTAIN_PARAMETERS)},
           "plant.eta0.x": -3.0, "plant.eta0.y": 17.0, "plant.eta0.z": 2.0, "plant.eta0.psi": 0.0}


def study(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


# -- the settings ---------------------------------------------------------------------------

def test_controller_settings_by_name_and_their_cases():
    assert parse_controllers("default, paper") == ("default", "paper")
    with pytest.raises(CosimError, match=r"unknown setting 'papers'; choose one or more of default \(current"):
        parse_controllers("default,papers")
    with pytest.raises(CosimError, match="named more than once"):
        parse_controllers("paper,paper")
    with pytest.raises(CosimError, match="unknown setting nothing"):
        parse_controllers(" , ")
    cases = with_controllers([Case({"plant.m": 190.0}, labels={"sample": 3})], ("default", "paper"))
    assert [dict(c.values) for c in cases] == [
        {"plant.m": 190.0, "controller.current_estimation": True, "controller.integral_action": True},
        {"plant.m": 190.0, "controller.current_estimation": False, "controller.integral_action": False}]
    assert [dict(c.labels) for c in cases] == [{"sample": 3, CONTROLLER: "default"}, {"sample": 3, CONTROLLER: "paper"}]
    assert setting_of({"controller.current_estimation": True, "controller.integral_action": False}) == "estimation"
    assert setting_of({}) is None


def test_the_system_says_which_setting_it_runs(spiral_ssp):
    system = read_system(spiral_ssp)
    assert system_setting(system).startswith("controller: default = current estimation and integral action")
    paper = system.with_parameters({"controller.current_estimation": False, "controller.integral_action": False})
    assert system_setting(paper).startswith("controller: paper = the paper's law")


def test_the_current_study_cases():
    """Still water once; each speed in each direction, then its Gauss-Markov seeds 1..N; the
    continuous-time run beside each with ``reference``; all with each setting."""
    cases = current_cases([0.5, 0.0], [90.0, 0.0], GaussMarkov(seeds=2), ("default", "paper"), reference=True)
    points = {(c.labels["speed_m_s"], c.labels["direction_deg"], c.labels["seed"], c.algorithm, c.labels[CONTROLLER])
              for c in cases}
    assert len(cases) == len(points) == (1 + 2 * 3) * 2 * 2
    seeded = next(c for c in cases if c.labels["seed"] == 2)
    assert seeded.values["current.seed"] == 2 and seeded.values["current.speed_sigma"] == 0.1
    assert seeded.values["current.time_constant"] == 300.0
    east = next(c for c in cases if c.labels["direction_deg"] == 90.0)
    assert east.values["current.direction"] == pytest.approx(math.pi / 2)
    with pytest.raises(CosimError, match="--speeds: expected finite numbers >= 0, got -0.5"):
        current_cases([-0.5], [0.0], GaussMarkov(), ("default",))
    with pytest.raises(CosimError, match="--seeds: expected a whole number >= 0"):
        GaussMarkov(seeds=-1)
    with pytest.raises(CosimError, match="--time-constant: expected a finite number > 0"):
        GaussMarkov(time_constant=0.0)


# -- the current study ----------------------------------------------------------------------

@pytest.mark.slow
def test_the_current_study_puts_the_two_settings_side_by_side(spiral_ssp, tmp_path, monkeypatch):
    """0.5 m/s toward the east: the default controller within 1 cm after 100 s (measured 0.055
    mm in 120 s), the paper's law near a metre off (measured 1.0 m), with the continuous-time
    loop beside each within 10 % or, at the default's level, 30 um (measured 0.075 mm); still
    water once per setting; the figure's error axis is
    logarithmic, and the table and the figure name the settings."""
    folder = tmp_path / "current"
    drawn = []
    import cosim.spiral.figures

    monkeypatch.setattr(cosim.spiral.figures, "save_figure",
                        lambda figure, path: drawn.append(figure) or Path(path))
    code, out, err = study(["study", "current", "--system", spiral_ssp, "--speeds", "0,0.5", "--directions", "90",
                            "--reference", "--stop-time", "120", "--workers", "2", "--no-progress", "--out", folder])
    assert code == 0, err
    with open(folder / "current.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and {r["status"] for r in rows} == {"ok"}
    error = {(r[CONTROLLER], float(r["speed_m_s"]), r["algorithm"]): float(r["max_error_after_100s_m"]) for r in rows}
    assert error[("default", 0.5, "gauss-seidel")] < 1e-2 and error[("paper", 0.5, "gauss-seidel")] > 0.5
    for setting in ("default", "paper"):
        assert error[(setting, 0.5, "gauss-seidel")] == pytest.approx(error[(setting, 0.5, "reference")], rel=0.1,
                                                                      abs=3e-5)
        assert error[(setting, 0.0, "gauss-seidel")] < 1e-5
    assert "controllers: default = current estimation and integral action" in out and "paper / default" in out
    (figure,) = drawn
    (axis,) = figure.axes
    assert axis.get_yscale() == "log" and axis.get_xlabel() == "current speed [m/s]"
    assert "paper = the paper's law" in figure.get_suptitle().replace("\n", " ")
    cases = pq.read_table(folder / "cases.parquet").to_pylist()
    assert {c["controller.integral_action"] for c in cases} == {True, False}


def test_a_bad_controller_name_leaves_no_folder(spiral_ssp, tmp_path):
    code, _, err = study(["study", "current", "--system", spiral_ssp, "--controllers", "default,nonsense",
                          "--out", tmp_path / "x"])
    assert code == 1 and "--controllers: unknown setting 'nonsense'" in err and not (tmp_path / "x").exists()


# -- the Monte Carlo study's draws ----------------------------------------------------------

def test_a_symmetric_hull_draws_its_pairs_with_one_factor():
    """Damping +-30 %, added masses +-20 %, the rest nominal: each within its spread; with the
    symmetric hull (the default) Y_vdot = Z_wdot, M_qdot = N_rdot and I_y = I_z in every draw
    (their nominal values are equal), drawn apart they differ; sample k is the same draw of the
    other parameters either way."""
    spread = Uncertainty(0.0, 0.0, 0.0, damping_spread=0.3, added_mass_spread=0.2)
    symmetric = montecarlo_cases({**NOMINAL, "plant.Z_wdot": 6.0, "plant.N_rdot": 8.0}, 40, 5, spread)
    apart = montecarlo_cases({**NOMINAL, "plant.Z_wdot": 6.0, "plant.N_rdot": 8.0}, 40, 5,
                             Uncertainty(0.0, 0.0, 0.0, damping_spread=0.3, added_mass_spread=0.2,
                                         symmetric_hull=False))
    for case, other in zip(symmetric, apart):
        v, w = case.values, other.values
        assert set(v) == {f"plant.{p}" for p in ("X_udot", "Y_vdot", "Z_wdot", "M_qdot", "N_rdot", "X_u", "Y_v", "Z_w",
                                                 "M_q", "N_r", "X_uu", "Y_vv", "Z_ww", "M_qq", "N_rr")}
        assert v["plant.Z_wdot"] / 6.0 == pytest.approx(v["plant.Y_vdot"] / NOMINAL["plant.Y_vdot"])
        assert v["plant.N_rdot"] / 8.0 == pytest.approx(v["plant.M_qdot"] / NOMINAL["plant.M_qdot"])
        assert all(abs(v[f"plant.{p}"] / NOMINAL[f"plant.{p}"] - 1) <= 0.3 for p in ("X_u", "N_rr"))
        assert abs(v["plant.X_udot"] / NOMINAL["plant.X_udot"] - 1) <= 0.2
        assert v["plant.X_u"] == w["plant.X_u"] and v["plant.Y_vdot"] == w["plant.Y_vdot"]
    assert any(c.values["plant.Z_wdot"] / 6.0 != c.values["plant.Y_vdot"] / NOMINAL["plant.Y_vdot"] for c in apart)
    inertias = montecarlo_cases(NOMINAL, 5, 5, Uncertainty(0.0, 0.0, 0.1))
    assert all(c.values["plant.I_z"] / NOMINAL["plant.I_z"] == pytest.approx(c.values["plant.I_y"] / NOMINAL["plant.I_y"])
               for c in inertias)
    assert dict(SYMMETRIC_PAIRS) == {"I_y": "I_z", "Y_vdot": "Z_wdot", "M_qdot": "N_rdot"}
    with pytest.raises(CosimError, match="damping spread 1.2: expected below 1"):
        Uncertainty(damping_spread=1.2)


@pytest.mark.slow
def test_the_monte_carlo_study_reports_both_settings_side_by_side(spiral_ssp, tmp_path):
    """Three drawn vehicles (damping +-30 %, added masses +-20 %, symmetric hull), 120 s: the
    default controller's worst max error after 100 s below 1 mm, the paper's law's median above
    1 cm (measured 0.26 mm and 0.2 m at 300 s); one table row per setting and metric."""
    folder = tmp_path / "mc"
    code, out, err = study(["study", "montecarlo", "--system", spiral_ssp, "--samples", "3", "--position-spread", "0",
                            "--heading-spread", "0", "--parameter-spread", "0", "--damping-spread", "0.3",
                            "--added-mass-spread", "0.2", "--stop-time", "120", "--workers", "2", "--no-progress",
                            "--no-plot", "--out", folder])
    assert code == 0, err
    with open(folder / "montecarlo.csv", newline="") as f:
        rows = {(r[CONTROLLER], r["metric"]): r for r in csv.DictReader(f)}
    assert float(rows[("default", "max_error_after_100s_m")]["max"]) < 1.0  # mm
    assert float(rows[("paper", "max_error_after_100s_m")]["p50"]) > 10.0
    assert int(rows[("paper", "max_error_after_100s_m")]["cases"]) == 3
    assert "side by side:" in out and "default: p95" in out and "paper: max" in out
    assert "symmetric hull (Y_vdot = Z_wdot, M_qdot = N_rdot, I_y = I_z drawn as pairs)" in out
    assert "damping ±30 %, added masses ±20 %" in out

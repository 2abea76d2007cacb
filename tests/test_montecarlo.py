"""The Monte Carlo study: seeded draws of start pose and plant parameters, percentiles, figure."""

from __future__ import annotations

import csv
import math

import pytest

from cosim.errors import CosimError
from cosim.studies.montecarlo import (
    POSE,
    SAMPLE,
    UNCERTAIN_PARAMETERS,
    Uncertainty,
    montecarlo_cases,
    percentile_table,
)
from test_sweep import sweep, table

NOMINAL = {"plant.eta0.x": -3.0, "plant.eta0.y": 17.0, "plant.eta0.z": 2.0, "plant.eta0.psi": 0.0,
           **{f"plant.{p}": -100.0 - i for i, p in enumerate(UNCERTAIN_PARAMETERS)}}


def test_draws_are_seeded_bounded_and_a_larger_count_keeps_the_first_samples():
    spread = Uncertainty(position_spread_m=2.0, heading_spread_deg=10.0, parameter_spread=0.1)
    cases = montecarlo_cases(NOMINAL, 50, 3, spread)
    assert [dict(c.values) for c in cases] == [dict(c.values) for c in montecarlo_cases(NOMINAL, 50, 3, spread)]
    assert [dict(c.values) for c in cases] != [dict(c.values) for c in montecarlo_cases(NOMINAL, 50, 4, spread)]
    assert [dict(c.values) for c in montecarlo_cases(NOMINAL, 80, 3, spread)[:50]] == [dict(c.values) for c in cases]
    assert [c.labels[SAMPLE] for c in cases] == list(range(50))
    for c in cases:
        v = c.values
        assert all(abs(v[n] - NOMINAL[n]) <= 2.0 for n, kind in POSE if kind == "position")
        assert abs(v["plant.eta0.psi"]) <= math.radians(10.0)
        assert all(0.9 <= v[f"plant.{p}"] / NOMINAL[f"plant.{p}"] <= 1.1 for p in UNCERTAIN_PARAMETERS)
        assert not any(n.startswith("controller.") for n in v)  # the controller keeps the nominal model
    xs = [c.values["plant.eta0.x"] for c in cases]
    assert max(xs) - min(xs) > 3.0  # spread over the range, not a constant
    only_pose = montecarlo_cases(NOMINAL, 5, 3, Uncertainty(parameter_spread=0.0, heading_spread_deg=0.0))
    assert set(only_pose[0].values) == {"plant.eta0.x", "plant.eta0.y", "plant.eta0.z"}
    with pytest.raises(CosimError, match="parameter spread"):
        Uncertainty(parameter_spread=1.0)
    with pytest.raises(CosimError, match="position spread m: expected a finite number >= 0"):
        Uncertainty(position_spread_m=-1.0)


def test_percentiles_count_a_case_that_never_settles_as_never():
    rows = [{"status": "ok", "final_error_m": 0.001 * k, "settle_time_10cm_s": None if k >= 18 else float(k)}
            for k in range(1, 21)] + [{"status": "failed", "final_error_m": None}]
    by = {r["metric"]: r for r in percentile_table(rows)}
    final = by["final_error_m"]
    assert final["cases"] == 20 and final["unit"] == "mm"
    assert final["min"] == pytest.approx(1.0) and final["max"] == pytest.approx(20.0)
    assert final["p50"] == pytest.approx(10.0) and final["p95"] == pytest.approx(19.0)
    settle = by["settle_time_10cm_s"]
    assert settle["never"] == 3 and settle["p50"] == 10.0 and math.isinf(settle["p95"]) and settle["mean"] is None
    assert by["max_error_after_100s_m"]["cases"] == 0 and by["max_error_after_100s_m"]["p50"] is None


@pytest.mark.slow
def test_a_study_of_short_runs_writes_percentiles_and_the_distribution_figure_and_grows(spiral_ssp, tmp_path):
    folder = tmp_path / "mc"
    args = ["study", "montecarlo", "--system", spiral_ssp, "--samples", "6", "--seed", "2", "--stop-time", "40",
            "--workers", "2", "--no-progress", "--controllers", "default", "--out", folder]
    code, out, err = sweep(args)
    assert code == 0, err
    rows = table(folder)
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows) and sorted(r[SAMPLE] for r in rows) == list(range(6))
    assert len({r["plant.m"] for r in rows}) == 6 and all(164.7 <= r["plant.m"] <= 201.3 for r in rows)
    with open(folder / "montecarlo.csv", newline="") as f:
        stats = {r["metric"]: r for r in csv.DictReader(f)}
    final = stats["final_error_m"]
    assert final["unit"] == "mm" and int(final["cases"]) == 6
    errors = sorted(1e3 * r["final_error_m"] for r in rows)
    assert float(final["min"]) == pytest.approx(errors[0]) and float(final["max"]) == pytest.approx(errors[-1])
    assert float(final["p50"]) == pytest.approx(errors[2])  # the 3rd of 6 (an order statistic)
    settle = stats["settle_time_10cm_s"]
    assert 10.0 < float(settle["p50"]) < 40.0 and int(settle["never"]) == 0
    assert (folder / "montecarlo.png").stat().st_size > 20_000
    assert "final |e|" in out and "p95" in out and "settled below 10 cm at" in out

    code, out, err = sweep([*args[:5], "8", *args[6:], "--no-plot"])
    assert code == 0, err
    assert "8 of 8 cases finished, 6 of them before this run" in out

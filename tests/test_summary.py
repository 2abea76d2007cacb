"""Summary metrics on synthetic results whose error and force curves are known in closed form."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim.engine.results import MissingColumnsError, from_arrays
from cosim.spiral.summary import (
    POSITION_COLUMNS,
    REFERENCE_COLUMNS,
    SUMMARY_KEYS,
    TAU_COLUMNS,
    error_norm,
    position_error,
    read_summary,
    settle_time,
    summarize,
    write_summary,
)

H = 0.05
STOP = 300.0
E0 = 4.69  # |e(0)| of the nominal scenario, m
RATE = 0.2  # decay rate of |e|, 1/s (the position gain K)
DIRECTION = np.array([2.0, -2.0, 1.0]) / 3.0  # unit vector of e


def spiral_result(error_of_t, *, stop: float = STOP, h: float = H) -> np.ndarray:
    """Nominal helix reference, plant = reference + |e|(t) * DIRECTION, and known forces.

    X = 66 + 614 exp(-1.5 t) (peak 680 N at t = 0), M = 2.6 cos(2 pi t / 50) (peak 2.6 N m),
    N = 1 - 196 exp(-t) (peak |N| = 195 N m at t = 0).
    """
    n = int(round(stop / h))
    t = np.arange(n + 1) * h
    p_d = np.column_stack([20.0 * np.sin(0.05 * t), 20.0 * np.cos(0.05 * t), 0.1 * t])
    p = p_d + np.outer(error_of_t(t), DIRECTION)
    columns = {name: p[:, i] for i, name in enumerate(POSITION_COLUMNS)}
    columns |= {name: p_d[:, i] for i, name in enumerate(REFERENCE_COLUMNS)}
    columns |= dict(zip(TAU_COLUMNS, (
        66.0 + 614.0 * np.exp(-1.5 * t),
        2.6 * np.cos(2.0 * np.pi * t / 50.0),
        1.0 - 196.0 * np.exp(-t),
    )))
    return from_arrays(t, columns)


def nominal(t: np.ndarray) -> np.ndarray:
    return E0 * np.exp(-RATE * t)


def run_summary(result: np.ndarray, **overrides) -> dict:
    arguments = dict(stop_time=STOP, step=H, algorithm="gauss-seidel", wall_time_s=12.5, steps=6000)
    arguments.update(overrides)
    return summarize(result, **arguments)


def test_error_norm_recovers_the_constructed_error():
    result = spiral_result(nominal, stop=50.0)
    t = result["time"]
    np.testing.assert_allclose(error_norm(result), nominal(t), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(position_error(result), np.outer(nominal(t), DIRECTION), rtol=0, atol=1e-13)


def test_summary_of_an_exponential_error():
    result = spiral_result(nominal)
    summary = run_summary(result)
    assert tuple(summary) == SUMMARY_KEYS

    # |e| = 4.69 exp(-0.2 t) crosses 10 cm at ln(46.9)/0.2 = 19.24 s and 1 cm at ln(469)/0.2 = 30.75 s;
    # the settle time is the first sample after the crossing
    for key, threshold in (("settle_time_10cm_s", 0.1), ("settle_time_1cm_s", 0.01)):
        crossing = math.log(E0 / threshold) / RATE
        assert crossing < summary[key] <= crossing + H + 1e-12
    assert summary["settle_time_10cm_s"] == pytest.approx(19.25, abs=1e-9)
    assert summary["settle_time_1cm_s"] == pytest.approx(30.8, abs=1e-9)

    # after 100 s the largest error is the sample at exactly t = 100 s
    assert summary["max_error_after_100s_m"] == pytest.approx(E0 * math.exp(-20.0), rel=1e-6)
    # rms over the samples k = 2000 .. 6000 of a geometric sequence e_k^2 = E0^2 r^k
    r = math.exp(-2.0 * RATE * H)
    count = 4001
    mean_square = E0**2 * r**2000 * (1.0 - r**count) / ((1.0 - r) * count)
    assert summary["rms_error_after_100s_m"] == pytest.approx(math.sqrt(mean_square), rel=1e-6)
    # and close to the continuous-time rms E0 exp(-20) / sqrt(2 * 0.2 * 200 s) = 1.08e-9 m
    assert summary["rms_error_after_100s_m"] == pytest.approx(E0 * math.exp(-20.0) / math.sqrt(80.0), rel=1e-2)
    # |e|(300) = 4.69 exp(-60) = 4e-26 is far below the round-off of positions of 20 m
    assert summary["final_error_m"] < 1e-13

    assert summary["peak_abs_tau"] == pytest.approx({"X": 680.0, "M": 2.6, "N": 195.0}, rel=1e-12)
    # 4 whole periods of 2.6 cos(2 pi t / 50) plus the end sample, 4001 samples in all
    assert summary["mean_tau_after_100s"] == pytest.approx({"X": 66.0, "M": 2.6 / 4001, "N": 1.0}, rel=1e-9)

    assert summary["stop_time_s"] == 300.0 and summary["step_s"] == 0.05
    assert summary["algorithm"] == "gauss-seidel"
    assert summary["steps"] == 6000 and isinstance(summary["steps"], int)
    assert summary["wall_time_s"] == 12.5


def test_final_error_of_a_biased_run():
    # the sampled-data bias at h = 0.05 s
    summary = run_summary(spiral_result(lambda t: nominal(t) + 0.0335))
    assert summary["final_error_m"] == pytest.approx(0.0335, rel=1e-10)
    assert summary["max_error_after_100s_m"] == pytest.approx(0.0335 + E0 * math.exp(-20.0), rel=1e-10)
    assert summary["rms_error_after_100s_m"] == pytest.approx(0.0335, rel=1e-6)
    # below 10 cm from the first sample after ln(4.69 / 0.0665) / 0.2 = 21.28 s; never below 1 cm
    crossing = math.log(E0 / (0.1 - 0.0335)) / RATE
    assert crossing < summary["settle_time_10cm_s"] <= crossing + H
    assert summary["settle_time_1cm_s"] is None


def test_settle_time_is_none_if_the_last_sample_is_above():
    spike = spiral_result(lambda t: np.where(t >= STOP - 1e-9, 0.5, nominal(t)))
    summary = run_summary(spike)
    assert summary["settle_time_10cm_s"] is None
    assert summary["settle_time_1cm_s"] is None
    assert summary["final_error_m"] == pytest.approx(0.5, rel=1e-12)


def test_settle_time_rules():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    assert settle_time(t, np.array([0.5, 0.05, 0.2, 0.05, 0.01]), 0.1) == 3.0  # re-entry counts
    assert settle_time(t, np.array([0.01, 0.01, 0.01, 0.01, 0.01]), 0.1) == 0.0  # settled from the start
    assert settle_time(t, np.array([0.5, 0.05, 0.05, 0.05, 0.1]), 0.1) is None  # "below" is strict
    assert settle_time(t, np.array([0.5, 0.05, np.nan, 0.05, 0.05]), 0.1) == 3.0  # NaN is not below
    assert settle_time(t[:0], t[:0], 0.1) is None


def test_after_100s_includes_a_sample_a_few_ulps_below_100s():
    result = spiral_result(nominal)
    result["time"][2000] = np.nextafter(100.0, 0.0)
    summary = run_summary(result)
    assert summary["max_error_after_100s_m"] == pytest.approx(E0 * math.exp(-20.0), rel=1e-6)


def test_run_shorter_than_100s_has_null_steady_state_metrics(tmp_path):
    summary = run_summary(spiral_result(nominal, stop=60.0), stop_time=60.0, steps=1200)
    assert summary["max_error_after_100s_m"] is None
    assert summary["rms_error_after_100s_m"] is None
    assert summary["mean_tau_after_100s"] == {"X": None, "M": None, "N": None}
    assert summary["settle_time_1cm_s"] == pytest.approx(30.8, abs=1e-9)
    assert summary["final_error_m"] == pytest.approx(E0 * math.exp(-12.0), rel=1e-6)
    written = json.loads(write_summary(summary, tmp_path / "summary.json").read_text())
    assert written["max_error_after_100s_m"] is None


def test_missing_columns_are_all_named():
    full = spiral_result(nominal, stop=10.0)
    keep = [n for n in full.dtype.names if n not in ("reference.p_d.z", "controller.tau.M")]
    partial = full[keep]
    with pytest.raises(ValueError, match="reference.p_d.z, controller.tau.M") as info:
        run_summary(partial)
    assert isinstance(info.value, MissingColumnsError)
    assert info.value.missing == ("reference.p_d.z", "controller.tau.M")
    with pytest.raises(ValueError, match="error_norm|position_error") as info:
        error_norm(partial)
    assert info.value.missing == ("reference.p_d.z",)
    no_plant = from_arrays(np.arange(3.0), {"controller.u_d": np.ones(3)})
    with pytest.raises(MissingColumnsError, match="plant.eta.x, plant.eta.y, plant.eta.z"):
        run_summary(no_plant)


def test_write_summary_is_strict_json_with_nulls_for_non_finite(tmp_path):
    diverged = spiral_result(nominal, stop=120.0)
    diverged["plant.eta.x"][-3:] = np.nan
    diverged["controller.tau.X"][-1] = np.inf
    summary = run_summary(diverged, stop_time=120.0, steps=2400, wall_time_s=float("nan"))
    assert math.isnan(summary["final_error_m"])
    assert summary["settle_time_10cm_s"] is None  # the last samples are not below
    path = write_summary(summary, tmp_path / "summary.json")
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert text.startswith('{\n  "stop_time_s": 120.0,\n  "time_reached_s": 120.0,\n  "step_s": 0.05,\n  "algorithm": "gauss-seidel",')
    assert text.endswith("}\n")
    written = json.loads(text, parse_constant=lambda name: pytest.fail(f"non-strict JSON constant {name}"))
    assert list(written) == list(SUMMARY_KEYS)
    assert written["final_error_m"] is None
    assert written["max_error_after_100s_m"] is None
    assert written["wall_time_s"] is None
    assert written["peak_abs_tau"] == {"X": None, "M": pytest.approx(2.6), "N": pytest.approx(195.0)}
    assert written["steps"] == 2400


def test_summary_file_round_trip(tmp_path):
    summary = run_summary(spiral_result(lambda t: nominal(t) + 0.0065), algorithm="jacobi")
    back = read_summary(write_summary(summary, tmp_path / "summary.json"))
    assert back == summary
    assert back["algorithm"] == "jacobi"


def test_empty_result_gives_nulls():
    empty = spiral_result(nominal, stop=1.0)[:0]
    summary = run_summary(empty, steps=0)
    assert summary["final_error_m"] is None
    assert summary["settle_time_10cm_s"] is None
    assert summary["peak_abs_tau"] == {"X": None, "M": None, "N": None}


@pytest.mark.parametrize("block_rows", [1, 7, 997, 100000])
def test_a_results_file_summarised_in_blocks_gives_the_same_numbers(tmp_path, block_rows):
    """The streamed path (a run too large for memory) reduces the CSV a block at a time; the
    error crosses 10 cm, goes back above it, and settles, so the settle time spans blocks."""
    from cosim.engine.results import write_csv
    from cosim.spiral.summary import summarize_csv

    bump = lambda t: nominal(t) + 0.2 * np.exp(-((t - 40.0) / 2.0) ** 2)  # noqa: E731
    result = spiral_result(bump)
    path = write_csv(result, tmp_path / "results.csv")
    settings = dict(stop_time=STOP, step=H, algorithm="gauss-seidel", wall_time_s=12.5, steps=6000)
    whole = run_summary(result)
    assert whole["settle_time_10cm_s"] > 40.0  # settled only after the bump
    blocked = summarize_csv(path, block_rows=block_rows, **settings)
    assert blocked.keys() == whole.keys()
    for key, value in whole.items():  # sums over blocks differ from one sum in the last digits only
        if isinstance(value, dict):
            assert blocked[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key
        elif isinstance(value, float):
            assert blocked[key] == pytest.approx(value, rel=1e-12), key
        else:
            assert blocked[key] == value, key
    for key in ("final_error_m", "max_error_after_100s_m", "settle_time_10cm_s", "settle_time_1cm_s"):
        assert blocked[key] == whole[key]  # no arithmetic: exact


def test_a_run_that_stopped_early_has_null_metrics_and_says_how_far_it_came():
    result = spiral_result(nominal, stop=150.0)
    summary = run_summary(result, completed=False, steps=3000)
    assert summary["time_reached_s"] == 150.0 and summary["stop_time_s"] == STOP and summary["steps"] == 3000
    metrics = ("final_error_m", "max_error_after_100s_m", "rms_error_after_100s_m", "settle_time_10cm_s",
               "settle_time_1cm_s")
    assert all(summary[key] is None for key in metrics)
    assert set(summary["peak_abs_tau"].values()) == {None} == set(summary["mean_tau_after_100s"].values())


def test_the_summary_record_says_how_the_run_ended():
    from cosim.spiral.summary import RECORD_KEYS, summary_record

    record = summary_record(run_summary(spiral_result(nominal)), status="completed", provenance={"x": 1})
    assert tuple(record) == RECORD_KEYS and record["status"] == "completed" and record["error"] is None
    failed = summary_record(None, status="failed", error="component 'plant': fmi2DoStep returned fmi2Error")
    assert failed["error"].startswith("component 'plant'") and failed["final_error_m"] is None
    with pytest.raises(ValueError, match="status must be one of completed, interrupted, failed"):
        summary_record(None, status="done")

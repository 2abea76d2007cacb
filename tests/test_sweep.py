"""Sweeps: case definitions, the command's own worker processes (a killed worker, a crashing
case, a damaged interpreter, Ctrl-C), a real local Dask cluster, a real scheduler with workers on
127.0.0.1, failed cases, interruption and rerun, the insensitivity study."""

from __future__ import annotations

import contextlib
import faulthandler
import io
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest
from dask_cluster import LoopbackCluster

from cosim.studies.cases import Case, SweepDefinitionError, SweepSettings, define_cases
from cosim.studies.local import LOCAL_START_METHOD
from cosim.cli.commands import main
from cosim.spiral.summary import SUMMARY_KEYS
from cosim.studies.report import log_fits
from cosim.studies.store import read_cases
from cosim.spiral.scenario import spiral_system
from cosim.ssp.archive import write_ssp

# the sampled-data bias, radius 20 m: h -> (|e|(300 s), max |e| for t >= 100 s)
SAMPLED_DATA_BIAS = {0.05: (0.0335, 0.0335), 0.1: (0.0698, 0.0698)}

KINDS = {"plant": {"m": "Real", "five_dof": "Boolean"}, "reference": {"radius": "Real"},
         "controller": {"K.x": "Real"}}


def sweep(args):
    """Run ``auv-cosim sweep ...`` (or ``study ...``) in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def sweep_while(args, action, timeout: float = 150.0):
    """:func:`sweep` while ``action`` runs in a thread, joined (for up to ``timeout`` s) after it."""
    thread = threading.Thread(target=action)
    thread.start()
    try:
        return sweep(args)
    finally:
        thread.join(timeout=timeout)


def table(folder: Path) -> list[dict]:
    return pq.read_table(folder / "cases.parquet").to_pylist()


def flat_summary_keys() -> list[str]:
    keys = []
    for key in SUMMARY_KEYS:
        keys += [f"{key}.{t}" for t in ("X", "M", "N")] if key in ("peak_abs_tau", "mean_tau_after_100s") else [key]
    return keys


# ------------------------------------------------------------------------ case definitions


def test_vary_lists_form_a_full_factorial_grid_typed_by_the_fmu_variables():
    cases = define_cases(["step=0.05,0.1", "reference.radius=20,30,40", "plant.five_dof=false,true"], [], None, 0,
                         KINDS)
    assert len(cases) == 12
    assert [dict(c.values) for c in cases[:3]] == [
        {"step": 0.05, "reference.radius": 20.0, "plant.five_dof": False},
        {"step": 0.05, "reference.radius": 20.0, "plant.five_dof": True},
        {"step": 0.05, "reference.radius": 30.0, "plant.five_dof": False},
    ]
    assert cases[0].parameters() == {"reference.radius": 20.0, "plant.five_dof": False}
    settings = SweepSettings("d" * 64, 300.0)
    assert len({c.case_id(settings) for c in cases}) == 12
    assert cases[0].step(settings) == 0.05 and Case({}).step(settings) == 0.05
    # the id says what decides the result: not the spelling of a value, but the system and settings
    assert Case({"step": 0.05}).case_id(settings) == define_cases(["step=5e-2"], [], None, 0, KINDS)[0].case_id(settings)
    assert Case({}).case_id(settings) != Case({}).case_id(SweepSettings("e" * 64, 300.0))
    assert Case({}).case_id(settings) != Case({}).case_id(SweepSettings("d" * 64, 200.0))
    assert Case({}).case_id(settings) != Case({}).case_id(SweepSettings("d" * 64, 300.0, fixed={"plant.m": 200.0}))


def test_samples_are_seeded_uniform_draws_combined_with_every_grid_point():
    draws = define_cases([], ["plant.m=180,220", "controller.K.x=0.2,0.4"], 50, 7, KINDS)
    again = define_cases([], ["plant.m=180,220", "controller.K.x=0.2,0.4"], 50, 7, KINDS)
    other = define_cases([], ["plant.m=180,220", "controller.K.x=0.2,0.4"], 50, 8, KINDS)
    values = [dict(c.values) for c in draws]
    assert values == [dict(c.values) for c in again] and values != [dict(c.values) for c in other]
    assert all(180 <= v["plant.m"] < 220 and 0.2 <= v["controller.K.x"] < 0.4 for v in values)
    assert len({v["plant.m"] for v in values}) == 50
    both = define_cases(["step=0.05,0.1"], ["plant.m=180,220"], 3, 7, KINDS)
    assert len(both) == 6 and [c.values["step"] for c in both] == [0.05] * 3 + [0.1] * 3
    assert [c.values["plant.m"] for c in both[:3]] == [c.values["plant.m"] for c in both[3:]]


def test_bad_definitions_are_reported_together_with_the_valid_names():
    with pytest.raises(SweepDefinitionError) as info:
        define_cases(["plant.mass=1,2", "rudder.x=1"], ["step=0.01,0.1"], None, 0, KINDS)
    text = str(info.value)
    assert "plant.mass" in text and "valid names: step, plant.m, plant.five_dof" in text
    assert "rudder.x" in text and "--uniform step" in text and "--uniform needs --samples" in text
    with pytest.raises(SweepDefinitionError, match="expected a number"):
        define_cases(["plant.m=heavy"], [], None, 0, KINDS)
    with pytest.raises(SweepDefinitionError, match="> 0 s"):
        define_cases(["step=0,0.1"], [], None, 0, KINDS)


def test_the_command_checks_names_and_steps_against_the_system_before_running_anything(spiral_ssp, tmp_path):
    code, out, err = sweep(["sweep", "--system", spiral_ssp, "--vary", "plant.mass=1,2", "--out", tmp_path / "a"])
    assert code == 1 and "plant.mass" in err and "valid names: step, plant.m," in err and "plant.eta0.x" in err
    code, _, err = sweep(["sweep", "--system", spiral_ssp, "--vary", "step=0.05,0.07", "--stop-time", "1",
                            "--out", tmp_path / "b"])
    assert code == 1 and "step 0.07 s" in err and "not a whole number of steps" in err
    assert not any((tmp_path / name).exists() for name in "abc")


# ------------------------------------------------------------------------ a LocalCluster


@pytest.fixture(scope="module")
def grid_2x2(spiral_ssp, tmp_path_factory):
    """The 2 x 2 sweep of step and radius at 300 s on a local Dask cluster of 2 worker processes
    (the paper's law at the samples)."""
    folder = tmp_path_factory.mktemp("sweep") / "grid"
    args = ["sweep", "--system", spiral_ssp, "--vary", "step=0.05,0.1", "--vary", "reference.radius=20,30",
            "--param", "controller.compensate_sampling=false", "--param", "controller.current_estimation=false",
            "--param", "controller.integral_action=false", "--stop-time", "300", "--workers", "2", "--executor", "dask",
            "--out", folder]
    code, out, err = sweep(args)
    assert code == 0, err
    return folder, args, out, err


@pytest.mark.slow
def test_2x2_sweep_on_a_local_cluster_gives_the_sampled_data_bias_for_radius_20(grid_2x2):
    folder, _, out, err = grid_2x2
    rows = table(folder)
    assert len(rows) == 4 and all(r["status"] == "ok" and r["error"] is None for r in rows)
    assert list(rows[0])[:3] == ["case_id", "step", "reference.radius"]
    assert set(flat_summary_keys()) <= set(rows[0])  # every metric of summary.json, flattened
    assert {(r["step"], r["reference.radius"]) for r in rows} == {(0.05, 20.0), (0.05, 30.0), (0.1, 20.0), (0.1, 30.0)}
    for r in rows:
        assert r["steps"] == round(300 / r["step"]) and r["step_s"] == r["step"] and r["algorithm"] == "gauss-seidel"
        if r["reference.radius"] == 20.0:
            want_final, want_max = SAMPLED_DATA_BIAS[r["step"]]
            assert r["final_error_m"] == pytest.approx(want_final, rel=0.15)
            assert r["max_error_after_100s_m"] == pytest.approx(want_max, rel=0.15)
    assert len({r["worker"] for r in rows}) >= 1 and all(r["worker"].startswith("tcp://127.0.0.1:") for r in rows)
    assert "4/4" in err  # the progress bar
    assert "4 cases: 4 ok, 0 failed" in out and "0.0335" in out  # the summary table
    assert (folder / "summary.txt").read_text().startswith("4 cases")


def test_figures_of_the_metrics_against_each_varied_parameter(grid_2x2):
    folder = grid_2x2[0]
    for name in ("metrics_vs_step.png", "metrics_vs_reference.radius.png"):
        assert (folder / "figures" / name).stat().st_size > 10_000
    assert log_fits([0.01, 0.5]) and log_fits([1e-6, 0.0335])  # error against step: log-log
    assert not log_fits([0.05, 0.1]) and not log_fits([0.186, 0.392])  # within a factor of 20: linear
    assert not log_fits([20.0, 30.0]) and not log_fits([0.0, 1.0]) and not log_fits([1.0, None])


def test_a_rerun_of_a_finished_sweep_recomputes_nothing(grid_2x2, monkeypatch):
    folder, args, _, _ = grid_2x2
    before = table(folder)
    stamps = {p.name: p.stat().st_mtime_ns for p in (folder / "cases").iterdir()}

    def no_cluster(*_, **__):
        raise AssertionError("a finished sweep must not start a cluster")

    monkeypatch.setattr("cosim.studies.sweep._start_workers", no_cluster)
    code, out, err = sweep([*args, "--no-plot"])
    assert code == 0, err
    assert "4 of 4 cases finished, 4 of them before this run; 0 failed" in out
    assert table(folder) == before
    assert {p.name: p.stat().st_mtime_ns for p in (folder / "cases").iterdir()} == stamps


@pytest.mark.slow
def test_300_short_cases_run_in_batches_and_a_rerun_skips_them_without_a_cluster(spiral_ssp, tmp_path, monkeypatch):
    folder = tmp_path / "short"
    args = ["sweep", "--system", spiral_ssp, "--samples", "300", "--seed", "5", "--uniform", "reference.radius=18,22",
            "--stop-time", "1", "--workers", "2", "--no-progress", "--out", folder]
    code, out, err = sweep(args)
    assert code == 0, err
    rows = table(folder)
    assert len(rows) == 300 and len({r["case_id"] for r in rows}) == 300
    assert all(r["status"] == "ok" and r["steps"] == 20 and 18 <= r["reference.radius"] < 22 for r in rows)
    parts = list((folder / "cases").glob("part-*.parquet"))
    assert 4 <= len(parts) <= 30  # one part per batch, not per case
    assert sum(pq.read_metadata(p).num_rows for p in parts) == 300
    assert len({r["worker"] for r in rows}) == 2
    assert "300 cases: 300 ok" in out and (folder / "figures" / "metrics_vs_reference.radius.png").is_file()

    def no_cluster(*_, **__):
        raise AssertionError("a finished sweep must not start a cluster")

    monkeypatch.setattr("cosim.studies.sweep._start_workers", no_cluster)
    code, out, err = sweep([*args, "--no-plot"])
    assert code == 0, err
    assert "300 of 300 cases finished, 300 of them before this run; 0 failed" in out
    assert table(folder) == rows


def test_the_same_folder_with_other_settings_is_refused(grid_2x2, tmp_path):
    folder, args, _, _ = grid_2x2
    code, _, err = sweep([*args[:-1], folder, "--stop-time", "200", "--no-plot"])
    assert code == 1 and "other settings" in err and "stop_time" in err


def test_an_fmu_failure_is_recorded_with_its_message_and_the_other_cases_finish(spiral_ssp, tmp_path):
    """plant.m = -1 makes the plant FMU refuse initialization with fmi2Fatal, which also leaves
    the worker's Python interpreter unusable: the worker is restarted, the others go on."""
    folder = tmp_path / "fail"
    code, out, err = sweep(["sweep", "--system", spiral_ssp, "--vary", "plant.m=-1,183",
                            "--vary", "reference.radius=20,30", "--stop-time", "5", "--workers", "2",
                            "--keep-results", "--no-plot", "--no-progress", "--out", folder])
    assert code == 0, err
    rows = {(r["plant.m"], r["reference.radius"]): r for r in table(folder)}
    assert len(rows) == 4
    for radius in (20.0, 30.0):
        bad, good = rows[(-1.0, radius)], rows[(183.0, radius)]
        assert bad["status"] == "failed" and "m must be > 0" in bad["error"] and "plant" in bad["error"]
        assert bad["final_error_m"] is None and bad["steps"] == 0
        assert good["status"] == "ok" and good["error"] is None and good["steps"] == 100
        kept = folder / "results" / good["case_id"]
        assert len((kept / "results.csv").read_text().splitlines()) == 102  # header and 101 rows
        assert (kept / "summary.json").is_file()
    assert "2 failed" in out and "m must be > 0" in out


def _children(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


@pytest.mark.slow
def test_an_interrupted_sweep_keeps_its_finished_cases_and_a_rerun_completes_the_table(spiral_ssp, tmp_path):
    folder = tmp_path / "interrupted"
    radii = [20.0, 21.0, 22.0, 23.0, 24.0, 25.0, 26.0, 27.0]
    args = ["sweep", "--system", spiral_ssp, "--vary", "reference.radius=" + ",".join(f"{r:g}" for r in radii),
            "--stop-time", "300", "--workers", "1", "--no-plot", "--no-progress", "--out", folder]
    process = subprocess.Popen([sys.executable, "-m", "cosim.cli", *map(str, args)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    workers: set[psutil.Process] = set()
    try:
        deadline = time.monotonic() + 120
        while len(list((folder / "cases").glob("*.parquet"))) < 2:
            assert process.poll() is None and time.monotonic() < deadline, process.communicate()
            workers.update(_children(process.pid))
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, err
    assert "interrupted" in err
    done = read_cases(folder)  # the table and any part written after it
    assert 2 <= len(done) < 8 and len(done) == len(list((folder / "cases").glob("part-*.parquet")))
    assert all(r["status"] == "ok" for r in done)
    gone = psutil.wait_procs(list(workers), timeout=30)[1]  # the local cluster went with it
    assert not gone, f"worker processes left running: {gone}"

    code, out, err = sweep(args)
    assert code == 0, err
    assert f"8 of 8 cases finished, {len(done)} of them before this run" in out
    rows = table(folder)
    assert sorted(r["reference.radius"] for r in rows) == radii
    assert all(r["status"] == "ok" for r in rows) and len({r["case_id"] for r in rows}) == 8
    by_id = {r["case_id"]: r for r in rows}
    assert all(by_id[r["case_id"]] == r for r in done)  # the cases finished before were not run again


@pytest.mark.slow
def test_a_sweep_killed_with_sigkill_loses_no_finished_batch_and_the_rerun_runs_only_the_rest(spiral_ssp, tmp_path):
    folder = tmp_path / "killed9"
    radii = [20.0 + i for i in range(12)]
    args = ["sweep", "--system", spiral_ssp, "--vary", "reference.radius=" + ",".join(f"{r:g}" for r in radii),
            "--stop-time", "100", "--workers", "2", "--no-plot", "--no-progress", "--out", folder]
    process = subprocess.Popen([sys.executable, "-m", "cosim.cli", *map(str, args)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(list((folder / "cases").glob("part-*.parquet"))) < 2:
            assert process.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        workers = _children(process.pid)
        process.kill()
        process.wait()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    gone = psutil.wait_procs(workers, timeout=60)[1]  # the local workers end with the command
    assert not gone, f"worker processes left running: {gone}"
    kept = {r["case_id"]: r for r in read_cases(folder)}
    assert 2 <= len(kept) < 12
    (folder / "cases" / ".part-00000099-0123abcd.parquet.deadbeef.tmp").write_bytes(b"half a part")  # as a kill leaves

    code, out, err = sweep(args)
    assert code == 0, err
    assert f"12 of 12 cases finished, {len(kept)} of them before this run" in out
    rows = table(folder)
    assert sorted(r["reference.radius"] for r in rows) == radii and len({r["case_id"] for r in rows}) == 12
    assert all(rows_by == kept[rows_by["case_id"]] for rows_by in rows if rows_by["case_id"] in kept)  # not run again
    assert not list(folder.rglob("*.tmp"))


# ------------------------------------------------------------------------ the command's own worker processes

forked = pytest.mark.skipif(LOCAL_START_METHOD != "fork",
                            reason="the fault is injected into worker processes forked from this one")


def _radii(n: int, first: float = 20.0, step: float = 1.0) -> str:
    return "reference.radius=" + ",".join(f"{first + step * i:g}" for i in range(n))


def test_local_workers_refuse_bad_settings_by_name(spiral_ssp, tmp_path):
    base = ["sweep", "--system", spiral_ssp, "--vary", "reference.radius=20,30", "--stop-time", "1", "--no-plot",
            "--no-progress"]
    code, _, err = sweep([*base, "--workers", "0", "--out", tmp_path / "a"])
    assert code == 1 and "--workers 0: expected 1 or more worker processes" in err
    code, _, err = sweep([*base, "--executor", "local", "--scheduler", "tcp://127.0.0.1:1", "--out", tmp_path / "b"])
    assert code == 1 and "--scheduler tcp://127.0.0.1:1 runs the sweep on Dask, not on 'local' workers" in err
    code, _, err = sweep(["study", "montecarlo", "--samples", "2", "--workers", "-1", "--out", tmp_path / "c"])
    assert code == 1 and "--workers -1: expected 1 or more" in err
    assert not any((tmp_path / name).exists() for name in "abc")


@pytest.mark.slow
def test_local_workers_and_a_local_dask_cluster_give_the_same_rows(spiral_ssp, tmp_path):
    base = ["sweep", "--system", spiral_ssp, "--vary", "reference.radius=20,30", "--vary", "step=0.05,0.1",
            "--stop-time", "20", "--workers", "2", "--no-plot", "--no-progress"]
    results = {}
    for executor in ("local", "dask"):
        code, out, err = sweep([*base, "--executor", executor, "--out", tmp_path / executor])
        assert code == 0, err
        assert "4 of 4 cases finished, 0 of them before this run (4 run in" in out and "on 2 workers" in out
        results[executor] = {r["case_id"]: r for r in table(tmp_path / executor)}
    assert results["local"].keys() == results["dask"].keys() and len(results["local"]) == 4
    timing = {"worker", "elapsed_s", "wall_time_s"}
    for case_id, row in results["local"].items():
        other = results["dask"][case_id]
        assert {k: v for k, v in row.items() if k not in timing} == {k: v for k, v in other.items() if k not in timing}
        assert row["worker"].startswith("local ") and other["worker"].startswith("tcp://127.0.0.1:")
        assert row["status"] == "ok" and row["final_error_m"] > 0


def _signal_a_busy_worker(folder: Path, before: set[int], signum: int, seen: dict[str, int]) -> None:
    """Once the sweep into ``folder`` has written a part, send ``signum`` to one of its worker
    processes (a child of this process not among ``before``); ``seen`` gets its pid and the parts
    written by then."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        done = len(list((folder / "cases").glob("part-*.parquet"))) if (folder / "cases").is_dir() else 0
        ours = [p for p in _children(os.getpid()) if p.pid not in before]
        if done >= 1 and ours:
            seen["pid"], seen["done"] = ours[0].pid, done
            os.kill(ours[0].pid, signum)
            return
        time.sleep(0.05)


@pytest.mark.slow
def test_a_local_worker_killed_mid_batch_is_replaced_and_its_batch_runs_once_elsewhere(spiral_ssp, tmp_path):
    folder = tmp_path / "killed-local"
    args = ["sweep", "--system", spiral_ssp, "--vary", _radii(8), "--stop-time", "300", "--workers", "2",
            "--no-plot", "--no-progress", "--out", folder]
    before = {p.pid for p in _children(os.getpid())}
    killed: dict[str, int] = {}
    code, _, err = sweep_while(args, lambda: _signal_a_busy_worker(folder, before, signal.SIGKILL, killed))
    assert killed, "no worker was killed"
    assert code == 0, err
    assert f"(pid {killed['pid']}) died with signal SIGKILL; running its batch again" in err
    rows = table(folder)
    assert sorted(r["reference.radius"] for r in rows) == [20.0 + i for i in range(8)]
    assert len({r["case_id"] for r in rows}) == 8 and all(r["status"] == "ok" and r["steps"] == 6000 for r in rows)
    assert len(list((folder / "cases").glob("part-*.parquet"))) == 8  # each batch written once
    # the killed one's batch ran on the worker started in its place
    assert sum(f"(pid {killed['pid']})" in r["worker"] for r in rows) <= killed["done"]
    assert any(r["worker"].startswith("local 3 (pid ") for r in rows)
    assert not [p for p in _children(os.getpid()) if p.pid not in before]  # all ended with the sweep


@pytest.mark.slow
def test_a_stopped_local_worker_is_found_killed_and_its_batch_runs_again(spiral_ssp, tmp_path):
    """SIGSTOP to a worker mid-batch: the command sees it stopped, kills it after
    STOPPED_GRACE_S, and its batch runs on the worker started in its place."""
    from cosim.studies.local import STOPPED_GRACE_S

    folder = tmp_path / "stopped"
    args = ["sweep", "--system", spiral_ssp, "--vary", _radii(6), "--stop-time", "300", "--workers", "2",
            "--no-plot", "--no-progress", "--out", folder]
    before = {p.pid for p in _children(os.getpid())}
    stopped: dict[str, int] = {}
    code, _, err = sweep_while(args, lambda: _signal_a_busy_worker(folder, before, signal.SIGSTOP, stopped),
                               timeout=300)
    assert stopped, "no worker was stopped"
    assert code == 0, err
    assert (f"worker local 1 (pid {stopped['pid']}) was killed: it was stopped for " in err
            or f"(pid {stopped['pid']}) was killed: it was stopped for " in err), err
    assert "(SIGSTOP or the like); running its batch again" in err
    rows = table(folder)
    assert sorted(r["reference.radius"] for r in rows) == [20.0 + i for i in range(6)]
    assert all(r["status"] == "ok" and r["steps"] == 6000 for r in rows)
    assert not [p for p in _children(os.getpid()) if p.pid not in before]
    assert STOPPED_GRACE_S == 10.0


@pytest.mark.slow
def test_a_batch_past_its_deadline_is_killed_and_after_three_recorded_as_failed(spiral_ssp, tmp_path, monkeypatch):
    import re

    monkeypatch.setenv("AUV_COSIM_BATCH_DEADLINE_S", "1")
    folder = tmp_path / "deadline"
    code, out, err = sweep(["sweep", "--system", spiral_ssp, "--vary", "step=0.05,0.00002", "--stop-time", "1",
                            "--workers", "1", "--no-plot", "--no-progress", "--out", folder])
    assert code == 0, err
    rows = {r["step_s"]: r for r in table(folder)}
    assert rows[0.05]["status"] == "ok"
    slow = rows[0.00002]  # 50000 steps: several seconds
    assert slow["status"] == "failed"
    assert re.search(r"3 worker processes died running it, the last one \(local \d \(pid \d+\)\) was killed: it "
                     r"ran its batch for \d s, past its deadline of 1 s \(set by AUV_COSIM_BATCH_DEADLINE_S\)",
                     slow["error"]), slow["error"]
    assert err.count("past its deadline of 1 s (set by AUV_COSIM_BATCH_DEADLINE_S); running its batch again") == 2


def test_a_batch_deadline_follows_the_rate_measured_in_the_sweep(spiral_ssp, tmp_path):
    from cosim.studies.local import DEADLINE_FACTOR, DEADLINE_FLOOR_S, LocalWorkers, _Worker
    from cosim.studies.shared import SystemPackage

    pool = LocalWorkers(SystemPackage.from_path(spiral_ssp), 1)
    try:
        worker = _Worker(process=None, conn=None, name="w", steps=6000)
        assert pool.deadline(worker) is None  # nothing measured yet: only a stopped worker is found
        pool._measure(0.36, 6000)  # 60 us a step
        assert pool.deadline(worker) == DEADLINE_FLOOR_S  # 20 x 0.36 s is below the floor
        pool._measure(30.0, 6000)  # a slower batch: 5 ms a step
        assert pool.deadline(worker) == pytest.approx(DEADLINE_FACTOR * 30.0)
        pool._measure(0.1, 6000)  # the slowest rate stands
        assert pool.deadline(worker) == pytest.approx(600.0)
    finally:
        pool.close()


def _crash_on_radius(monkeypatch, radius: float) -> None:
    """Worker processes forked from here crash (SIGSEGV) when they start the case of ``radius``."""
    from cosim.studies import worker

    real = worker.run_case

    def run_case(job, name="", progress=None):
        if job.columns.get("reference.radius") == radius:
            faulthandler.disable()  # pytest's: no traceback of the injected crash on the terminal
            os.kill(os.getpid(), signal.SIGSEGV)
        return real(job, name, progress)

    monkeypatch.setattr(worker, "run_case", run_case)


@pytest.mark.slow
@forked
def test_a_case_that_crashes_every_worker_is_isolated_and_recorded_as_failed(spiral_ssp, tmp_path, monkeypatch):
    _crash_on_radius(monkeypatch, 25.0)
    folder = tmp_path / "crash"
    code, out, err = sweep(["sweep", "--system", spiral_ssp, "--vary", _radii(40, step=0.25), "--stop-time", "1",
                            "--workers", "2", "--no-plot", "--no-progress", "--out", folder])
    assert code == 0, err
    rows = {r["reference.radius"]: r for r in table(folder)}
    assert len(rows) == 40
    bad = rows.pop(25.0)
    assert bad["status"] == "failed" and bad["steps"] == 0
    assert "3 worker processes died running it" in bad["error"] and "signal SIGSEGV" in bad["error"]
    assert all(r["status"] == "ok" and r["steps"] == 20 for r in rows.values())
    assert "40 cases: 39 ok, 1 failed" in out
    # the batch holding it killed 3 workers, then the case alone 3 more: 6 deaths, each reported once
    assert err.count("died with signal SIGSEGV; running its batch again") == 4


@pytest.mark.slow
@forked
def test_a_worker_left_damaged_by_an_fmu_ends_and_the_rest_of_its_batch_runs_on_its_replacement(
        spiral_ssp, tmp_path, monkeypatch):
    """A worker reports a damaged interpreter after the case of radius 25 (as after a fatal FMU
    error that leaves pythonfmu unable to instantiate): it runs nothing more, the cases after it
    in its batch run on the other workers, and a new process takes its place."""
    from cosim.studies import worker

    real = worker.run_case
    damaged = []

    def run_case(job, name="", progress=None):
        if job.columns.get("reference.radius") == 25.0:
            damaged.append(True)  # in the worker process that runs it
        return real(job, name, progress)

    monkeypatch.setattr(worker, "run_case", run_case)
    monkeypatch.setattr(worker, "poisoned", lambda: bool(damaged))
    folder = tmp_path / "damaged"
    code, _, err = sweep(["sweep", "--system", spiral_ssp, "--vary", _radii(40, step=0.25), "--stop-time", "1",
                          "--workers", "2", "--no-plot", "--no-progress", "--out", folder])
    assert code == 0, err
    rows = table(folder)
    assert len(rows) == 40 and len({r["case_id"] for r in rows}) == 40 and all(r["status"] == "ok" for r in rows)
    by_radius = {r["reference.radius"]: r for r in rows}
    culprit = by_radius[25.0]["worker"]
    later = sorted(r for r, row in by_radius.items() if row["worker"] == culprit)
    assert later[-1] == 25.0  # nothing ran on it after the damage
    assert len({r["worker"] for r in rows}) == 3


@pytest.mark.slow
@forked
def test_workers_that_cannot_start_or_read_the_system_stop_the_sweep_with_the_reason(spiral_ssp, tmp_path,
                                                                                        monkeypatch):
    from cosim.studies import local

    args = ["sweep", "--system", spiral_ssp, "--vary", _radii(6), "--stop-time", "1", "--workers", "2",
            "--no-plot", "--no-progress"]

    def unreadable(digest, path):
        raise OSError(f"no space left on the device (reading {path.name})")

    with monkeypatch.context() as patch:
        patch.setattr(local, "install_system", unreadable)
        started = time.monotonic()
        code, _, err = sweep([*args, "--out", tmp_path / "unreadable"])
    assert code == 1 and "could not read the system" in err and "no space left on the device" in err, err
    with monkeypatch.context() as patch:  # each worker process ends at once, before it is ready
        patch.setattr(local, "_die_with", lambda parent: os._exit(3))
        code, _, err = sweep([*args, "--out", tmp_path / "dead"])
    assert code == 1 and "local worker processes do not start: 3 in a row ended with exit code 3" in err, err
    assert time.monotonic() - started < 60  # no endless restarts
    assert not read_cases(tmp_path / "unreadable") and not read_cases(tmp_path / "dead")
    code, out, err = sweep([*args, "--out", tmp_path / "dead"])  # the same command, the workers sound again
    assert code == 0 and "6 of 6 cases finished, 0 of them before this run" in out, err


@forked
def test_worker_processes_start_with_ctrl_c_and_sigterm_blocked_until_they_set_their_own_handlers(
        spiral_ssp, tmp_path, monkeypatch):
    """A forked worker inherits the command's handlers, which raise KeyboardInterrupt: a signal in
    the instant after the fork (a worker terminated as soon as it is started) would otherwise run
    the command's own code on in the child (seen: a child that wrote the sweep's table and
    reported a test)."""
    from cosim.studies import local

    masks = tmp_path / "masks"
    masks.mkdir()
    real = local._die_with

    def die_with(parent):  # the first thing a worker does
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, [])
        (masks / str(os.getpid())).write_text(",".join(str(int(s)) for s in blocked))
        real(parent)

    monkeypatch.setattr(local, "_die_with", die_with)
    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    code, out, err = sweep(["sweep", "--system", spiral_ssp, "--vary", _radii(4), "--stop-time", "1", "--workers", "2",
                            "--no-plot", "--no-progress", "--out", tmp_path / "masked"])
    assert code == 0 and "4 of 4 cases finished" in out, err
    found = [{int(v) for v in f.read_text().split(",") if v} for f in masks.iterdir()]
    assert len(found) == 2 and all({signal.SIGINT, signal.SIGTERM} <= blocked for blocked in found), found
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before  # the command's own mask is as it was


@pytest.mark.slow
def test_ctrl_c_in_the_terminal_stops_the_command_and_its_workers_cleanly(spiral_ssp, tmp_path):
    """Ctrl-C reaches the whole foreground process group: the workers ignore it, the command
    stops, keeps its finished cases, ends its workers and says what to do."""
    folder = tmp_path / "ctrl-c"
    args = ["sweep", "--system", spiral_ssp, "--vary", _radii(8), "--stop-time", "300", "--workers", "2",
            "--no-plot", "--no-progress", "--out", folder]
    process = subprocess.Popen([sys.executable, "-m", "cosim.cli", *map(str, args)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(list((folder / "cases").glob("part-*.parquet"))) < 2:
            assert process.poll() is None and time.monotonic() < deadline, process.communicate()
            time.sleep(0.05)
        workers = _children(process.pid)
        assert len(workers) == 2
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == 130, err
    assert "interrupted: rerun the same command to run the" in err and "Traceback" not in err
    gone = psutil.wait_procs(workers, timeout=30)[1]
    assert not gone, f"worker processes left running: {gone}"
    done = read_cases(folder)
    assert 2 <= len(done) < 8 and all(r["status"] == "ok" and r["steps"] == 6000 for r in done)



# ------------------------------------------------------------------------ a scheduler and workers on 127.0.0.1


@pytest.fixture(scope="module")
def loopback_cluster(tmp_path_factory):
    cluster = LoopbackCluster(tmp_path_factory.mktemp("dask"), n_workers=2)
    yield cluster
    cluster.stop()


@pytest.mark.slow
def test_a_sweep_on_an_existing_cluster_ships_the_fmus_to_the_workers(spiral_ssp, loopback_cluster, tmp_path):
    from cosim.studies.sweep import SystemPackage

    folder = tmp_path / "remote"
    code, _, err = sweep(["sweep", "--system", spiral_ssp, "--scheduler", loopback_cluster.address,
                          "--vary", "reference.radius=20,30", "--samples", "2", "--seed", "3",
                          "--uniform", "controller.K.x=0.2,0.3", "--stop-time", "20", "--no-plot", "--no-progress",
                          "--out", folder])
    assert code == 0, err
    rows = table(folder)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    gains = sorted({r["controller.K.x"] for r in rows})
    assert len(gains) == 2 and all(0.2 <= k < 0.3 for k in gains)  # the same two draws at both radii
    assert sorted((r["reference.radius"], r["controller.K.x"]) for r in rows) == [(20.0, gains[0]), (20.0, gains[1]),
                                                                                   (30.0, gains[0]), (30.0, gains[1])]
    assert {r["worker"] for r in rows} <= _worker_addresses(loopback_cluster)
    digest = SystemPackage.from_path(spiral_ssp).digest
    for d in loopback_cluster.worker_dirs:  # each worker read the system from its own directory
        assert len(list(d.rglob(f"auv-cosim-systems/{digest}.ssp"))) == 1
    assert (folder / "system.ssp").read_bytes() == Path(spiral_ssp).read_bytes()


def _worker_addresses(cluster) -> set[str]:
    from distributed import Client

    with Client(cluster.address, timeout="30s") as client:
        return set(client.nthreads())


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_and_duplicates_no_case(spiral_ssp, loopback_cluster, tmp_path):
    from distributed import Client

    folder = tmp_path / "killed"
    radii = [20.0 + i for i in range(12)]
    args = ["sweep", "--system", spiral_ssp, "--scheduler", loopback_cluster.address,
            "--vary", "reference.radius=" + ",".join(f"{r:g}" for r in radii), "--stop-time", "300",
            "--no-plot", "--no-progress", "--out", folder]
    killed: dict[str, object] = {}

    def kill_a_busy_worker():
        with Client(loopback_cluster.address, timeout="30s") as client:
            pids = client.run(os.getpid)
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                done = len(list((folder / "cases").glob("*.parquet"))) if (folder / "cases").is_dir() else 0
                busy = [w for w, keys in client.processing().items() if keys and w in pids]
                if done >= 1 and busy:
                    killed["worker"], killed["keys"] = busy[0], list(client.processing()[busy[0]])
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    return
                time.sleep(0.05)

    code, _, err = sweep_while(args, kill_a_busy_worker)
    assert killed, "no worker was killed"
    assert code == 0, err
    rows = table(folder)
    assert len(rows) == 12 and len({r["case_id"] for r in rows}) == 12
    assert sorted(r["reference.radius"] for r in rows) == radii
    assert all(r["status"] == "ok" and r["steps"] == 6000 for r in rows)
    assert len(list((folder / "cases").glob("*.parquet"))) == 12
    # the case that was running on the killed worker was run again on a live one
    lost = {k.rsplit("-", 1)[1] for k in killed["keys"]}  # auv-cosim-batch-<serial>-<first case id>
    assert lost and all(r["worker"] != killed["worker"] for r in rows if r["case_id"] in lost)


@pytest.mark.slow
def test_a_sweep_goes_on_while_a_worker_joins_and_another_leaves(spiral_ssp, tmp_path):
    """A cluster of one ``dask worker``; once the first batch is in, a second worker is started
    (as a user adds a node), and once it has finished a case, the first one is stopped with
    SIGTERM (as a batch system ends a job). Every case is finished once, by both workers."""
    (tmp_path / "dask").mkdir()
    cluster = LoopbackCluster(tmp_path / "dask", n_workers=1)
    folder = tmp_path / "elastic"
    radii = [20.0 + 0.125 * i for i in range(120)]
    args = ["sweep", "--system", spiral_ssp, "--scheduler", cluster.address,
            "--vary", "reference.radius=" + ",".join(f"{r:g}" for r in radii), "--stop-time", "100",
            "--no-plot", "--no-progress", "--out", folder]
    events: dict[str, object] = {}

    def finished_by() -> dict[str, int]:
        by: dict[str, int] = {}
        if (folder / "cases").is_dir():
            for row in read_cases(folder):
                by[row["worker"]] = by.get(row["worker"], 0) + 1
        return by

    def join_then_leave():
        deadline = time.monotonic() + 240
        while not finished_by() and time.monotonic() < deadline:
            time.sleep(0.05)
        events["first"] = set(finished_by())
        cluster.add_worker()
        while time.monotonic() < deadline:
            by = finished_by()
            if set(by) - events["first"]:
                events["joined"], events["done_when_left"] = set(by) - events["first"], sum(by.values())
                cluster.stop_worker(0)
                return
            time.sleep(0.05)

    helper = threading.Thread(target=join_then_leave)
    try:
        helper.start()
        code, _, err = sweep(args)
        helper.join(timeout=300)
    finally:
        cluster.stop()
    assert code == 0, err
    assert events.get("joined"), f"the added worker ran no case: {events}"
    assert events["done_when_left"] < len(radii)  # the first worker left mid-sweep
    rows = table(folder)
    assert sorted(r["reference.radius"] for r in rows) == radii and len({r["case_id"] for r in rows}) == len(radii)
    assert all(r["status"] == "ok" and r["steps"] == 2000 for r in rows)
    workers = {r["worker"] for r in rows}
    assert events["first"] <= workers and events["joined"] <= workers and len(workers) == 2


@pytest.mark.slow
def test_a_damaged_worker_is_restarted_through_its_nanny(loopback_cluster):
    from distributed import Client

    from cosim.studies.on_dask import restart_worker

    with Client(loopback_cluster.address, timeout="30s") as client:
        before = client.run(os.getpid)
        victim = sorted(before)[0]
        restart_worker(client, victim)
        client.wait_for_workers(2, timeout=60)
        after = client.run(os.getpid)
    assert len(after) == 2 and before[victim] not in after.values()
    assert set(before.values()) - {before[victim]} <= set(after.values())  # the other one was left alone


# ------------------------------------------------------------------------ the insensitivity study


def insensitivity_rows(folder, controller: str) -> dict[float, dict]:
    """The study's table (insensitivity.csv) for one controller setting: scale -> row (numbers)."""
    import csv

    def number(v):
        return float(v) if v else None

    with open(folder / "insensitivity.csv", newline="") as f:
        return {float(r["coupling_scale"]): {k: v if k == "controller" else number(v) for k, v in r.items()}
                for r in csv.DictReader(f) if r["controller"] == controller}


@pytest.mark.slow
def test_insensitivity_study_with_sampling_compensation(spiral_ssp, tmp_path):
    """The default controller: the co-simulated error is no more than the continuous design's
    for the same unknown couplings plus 1 mm, and below half a millimetre (measured 0.083
    against 0.050 mm at x1, 0.19 against 0.066 mm at x3: the integral action takes the
    couplings' bias for a disturbance; the paper's law keeps 3.7 and 4.0 mm), and without
    couplings the sampled-data bias is 2.6e-6 m."""
    folder = tmp_path / "study"
    code, out, err = sweep(["study", "insensitivity", "--system", spiral_ssp, "--scales", "1,3", "--stop-time", "300",
                            "--controllers", "default", "--workers", "2", "--no-progress", "--no-plot", "--out", folder])
    assert code == 0, err
    rows = insensitivity_rows(folder, "default")
    assert rows[0.0]["sampled_data_bias_m"] < 1e-5
    for scale in (1.0, 3.0):
        assert rows[scale]["cosim_max_error_m"] <= rows[scale]["reference_max_error_m"] + 1e-3
        assert rows[scale]["cosim_max_error_m"] < 5e-4


@pytest.mark.slow
def test_insensitivity_study_reproduces_scenario_D_and_adds_the_two_biases(fmu_dir, tmp_path):
    """Without sampling compensation (an SSP binding controller.compensate_sampling = false) the
    paper's law's sampled-data bias and coupling bias add as vectors."""
    folder = tmp_path / "study"
    paper = {"controller.compensate_sampling": False, "controller.current_estimation": False,
             "controller.integral_action": False}
    uncompensated = write_ssp(spiral_system(fmu_dir).with_parameters(paper), tmp_path / "uncompensated.ssp")
    code, out, err = sweep(["study", "insensitivity", "--system", uncompensated, "--scales", "1", "--stop-time", "300",
                            "--controllers", "paper", "--workers", "2", "--no-progress", "--out", folder])
    assert code == 0, err
    rows = insensitivity_rows(folder, "paper")
    assert set(rows) == {0.0, 1.0}
    zero, one = rows[0.0], rows[1.0]
    assert zero["reference_max_error_m"] < 1e-5  # the diagonal plant: the continuous loop converges
    assert one["reference_max_error_m"] == pytest.approx(3.3e-3, rel=0.15)  # scenario D
    assert zero["sampled_data_bias_m"] == zero["cosim_max_error_m"] == pytest.approx(0.0335, rel=0.15)  # h = 0.05 s
    # "plus": the error vectors add; what their sum leaves unexplained is < 5 % of the coupling bias
    assert one["superposition_residual_m"] < 0.05 * one["reference_max_error_m"]
    assert one["cosim_max_error_m"] == pytest.approx(one["predicted_cosim_max_error_m"], rel=0.01)
    assert one["cosim_max_error_m"] == pytest.approx(zero["sampled_data_bias_m"] + one["reference_max_error_m"],
                                                     rel=0.02)  # at x1 the two vectors are nearly aligned
    assert (folder / "insensitivity.png").stat().st_size > 10_000
    assert "residual" in out and f"{1e3 * one['reference_max_error_m']:.3f} mm" in out
    cases = table(folder)
    assert len(cases) == 4 and {r["algorithm"] for r in cases} == {"reference", "gauss-seidel"}



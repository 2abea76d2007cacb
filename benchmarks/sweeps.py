"""Benchmarks of sweeps: ``python benchmarks/sweeps.py [--quick] [--rounds R] [--json FILE]``.

1. FMU instance reuse (docs/fmi-notes.md, instance reuse): N one-step runs of the spiral system in
   one fresh process, with fresh instances (instantiate/free per run, what ``Master`` does by
   default) and with a :class:`cosim.studies.pool.InstancePool` (``fmi2Reset`` per run): time per run
   and peak resident memory, and whether the process survives.
2. Sweep throughput against the loop bound, measured side by side in one run: each round runs
   the loop bound (two single spiral runs side by side, one per core: the bound is
   2 x 60 / loop cases per minute), then, for each executor (the command's own worker
   processes, ``--executor local``, the default; a local Dask cluster, ``--executor dask``), the
   whole ``auv-cosim sweep`` command for 48 spiral cases (300 s, h = 0.05 s, --workers 2;
   start-up, workers, results and figures included) and 400 cases of 1 s, then the loop bound
   again. Printed: cases per minute and the ratio to
   the bound for the whole command and in steady state (the middle half of the cases, from the
   times their parts were written), and the fixed cost per case and worker besides the loop.
   Medians over the rounds.
3. Scale: the case store with 10^4 synthetic rows (the cost of appending the 10th and the
   10 000th part, reading the record for a rerun, reading the consolidated table), a real sweep
   of 10^3 and of 10^4 cases of 1 s (wall time, peak memory of the client and of the largest
   worker), and the rerun of the finished 10^4-case sweep (nothing to run: start to end).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

_CYCLES = """
import json, resource, sys, time
from cosim.engine.master import Master, RunSettings
from cosim.studies.pool import InstancePool
from cosim.ssp.archive import read_system
system = read_system(sys.argv[1]).with_interfaces()  # each model description read once
pool = InstancePool() if sys.argv[2] == "pooled" else None
runs = int(sys.argv[3])
settings = RunSettings(step=0.05, stop_time=0.05)
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
started = time.perf_counter()
for _ in range(runs):
    Master(system, settings, instance_factory=pool).run()
elapsed = time.perf_counter() - started
print(json.dumps({"ms_per_run": 1e3 * elapsed / runs, "rss_start_mb": rss0 / 1024,
                  "rss_end_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "instantiations": pool.stats.instantiated if pool else 3 * runs}))
"""


def reuse_section(ssp: Path, runs: int) -> dict:
    out = {}
    print(f"1. {runs} one-step runs of the spiral system in one process")
    print(f"   {'instances':<8} {'ms/run':>7} {'RSS start MB':>13} {'RSS end MB':>11} {'instantiations':>15}")
    for mode in ("fresh", "pooled"):
        done = subprocess.run([sys.executable, "-c", _CYCLES, str(ssp), mode, str(runs)], capture_output=True,
                              text=True, timeout=1800)
        if done.returncode != 0:
            out[mode] = {"exit_code": done.returncode, "stderr": done.stderr[-2000:]}
            print(f"   {mode:<8} crashed with exit code {done.returncode}")
            continue
        data = json.loads(done.stdout.strip().splitlines()[-1])
        out[mode] = data
        print(f"   {mode:<8} {data['ms_per_run']:>7.1f} {data['rss_start_mb']:>13.0f} {data['rss_end_mb']:>11.0f} "
              f"{data['instantiations']:>15}")
    return out


_CLIENT = """
import atexit, resource, sys, time
started = time.perf_counter()


def report():
    own = resource.getrusage(resource.RUSAGE_SELF)
    workers = resource.getrusage(resource.RUSAGE_CHILDREN)
    print("CLIENT", own.ru_utime + own.ru_stime, own.ru_maxrss, workers.ru_maxrss, time.perf_counter() - started,
          file=sys.stderr)


atexit.register(report)
from cosim.cli import console
sys.argv[0] = "auv-cosim"
console()
"""


def loop_bound(ssp: Path) -> float:
    """The median loop time of two single spiral runs (300 s, h = 0.05 s) side by side, two
    repeats each, each process on its own (``benchmarks/workers.py``)."""
    cmd = [sys.executable, str(HERE / "workers.py"), "master", str(ssp), "0.05", "300", "2"]
    processes = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    loops = []
    for process in processes:
        out, _ = process.communicate(timeout=600)
        loops += json.loads([line for line in out.splitlines() if line.startswith("{")][-1])["loop_s"]
    return statistics.median(loops)


def run_command(args: list[str], env: dict | None = None) -> dict:
    """Run ``auv-cosim ARGS`` in a fresh process: wall time, the client's CPU time and peak
    memory, the peak memory of its largest worker process."""
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _CLIENT, *args], capture_output=True, text=True, timeout=3600,
                          env=env)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"auv-cosim {' '.join(args[:3])} ... failed:\n{done.stderr[-3000:]}")
    fields = [line for line in done.stderr.splitlines() if line.startswith("CLIENT")][-1].split()
    return {"wall_s": wall, "client_cpu_s": float(fields[1]), "client_rss_mb": int(fields[2]) / 1024,
            "worker_rss_mb": int(fields[3]) / 1024}


def sweep_case_args(ssp: Path, n: int, stop: float, folder: Path, *extra: str) -> list[str]:
    radii = ",".join(f"{20 + 10 * i / max(n - 1, 1):.6f}" for i in range(n))
    return ["sweep", "--system", str(ssp), "--vary", f"reference.radius={radii}", "--stop-time", f"{stop:g}",
            "--workers", "2", "--no-progress", "--out", str(folder), *extra]


def steady_rate(folder: Path) -> tuple[float, float]:
    """(cases per second over the middle half of the sweep, from the times its parts were
    written; median loop time of its cases)."""
    import numpy as np
    import pyarrow.parquet as pq

    parts = sorted((p.stat().st_mtime, pq.read_metadata(p).num_rows) for p in (folder / "cases").glob("*.parquet"))
    times = np.array([t for t, _ in parts])
    done = np.cumsum([n for _, n in parts])
    total = done[-1]
    t25, t75 = np.interp([0.25 * total, 0.75 * total], done, times)
    loops = pq.read_table(folder / "cases.parquet", columns=["wall_time_s"]).column(0).to_pylist()
    return 0.5 * total / (t75 - t25), statistics.median(loops)


def throughput_section(ssp: Path, work: Path, rounds: int, cases: int = 48, short: int = 400, number: int = 2,
                       executors: tuple[str, ...] = ("local", "dask")) -> dict:
    print(f"\n{number}. Sweep throughput against the loop bound, side by side, {rounds} rounds (--workers 2; "
          f"executors: {', '.join(executors)})")
    print(f"   {'round':>5} {'executor':>8} {'bound/min':>9} {'48: wall s':>10} {'/min':>6} {'ratio':>6} {'steady':>7} "
          f"{'client CPU s':>12} {'400x1s: wall s':>14} {'cases/s':>8} {'fixed ms':>9}")
    out: dict = {"rounds": []}
    for r in range(rounds):
        before = loop_bound(ssp)
        measured = []
        for executor in executors:
            long_folder, short_folder = work / f"sweep48-{executor}-{r}", work / f"sweep400-{executor}-{r}"
            whole = run_command(sweep_case_args(ssp, cases, 300.0, long_folder, "--executor", executor))
            steady, loop = steady_rate(long_folder)
            quick = run_command(sweep_case_args(ssp, short, 1.0, short_folder, "--executor", executor))
            short_steady, short_loop = steady_rate(short_folder)
            measured.append((executor, whole, steady, loop, quick, short_steady, short_loop))
        after = loop_bound(ssp)
        bound_loop = 0.5 * (before + after)
        bound = 2 * 60 / bound_loop
        for executor, whole, steady, loop, quick, short_steady, short_loop in measured:
            row = {
                "executor": executor, "bound_loop_s": bound_loop, "bound_per_min": bound, "wall_s": whole["wall_s"],
                "per_min": 60 * cases / whole["wall_s"], "ratio": 60 * cases / whole["wall_s"] / bound,
                "steady_per_min": 60 * steady, "steady_ratio": 60 * steady / bound, "sweep_loop_s": loop,
                "client_cpu_s": whole["client_cpu_s"], "short_wall_s": quick["wall_s"],
                "short_per_s": short / quick["wall_s"], "short_steady_per_s": short_steady,
                # per case and worker in steady state, less the case's own loop
                "fixed_ms": 1e3 * (2 / short_steady - short_loop), "short_loop_ms": 1e3 * short_loop,
            }
            out["rounds"].append(row)
            print(f"   {r + 1:>5} {executor:>8} {bound:>9.0f} {row['wall_s']:>10.2f} {row['per_min']:>6.0f} "
                  f"{row['ratio']:>6.2f} {row['steady_ratio']:>7.2f} {row['client_cpu_s']:>12.2f} "
                  f"{row['short_wall_s']:>14.2f} {row['short_per_s']:>8.0f} {row['fixed_ms']:>9.2f}")
    out["median"] = {}
    for executor in executors:
        mine = [x for x in out["rounds"] if x["executor"] == executor]
        median = {k: statistics.median(x[k] for x in mine) for k in mine[0] if k != "executor"}
        out["median"][executor] = median
        print(f"   median, {executor}: loop bound {median['bound_loop_s']:.3f} s a run = {median['bound_per_min']:.0f} "
              f"cases/min; {cases} cases of 300 s: {median['per_min']:.0f} cases/min for the whole command = "
              f"{100 * median['ratio']:.0f} % of the bound, {100 * median['steady_ratio']:.0f} % in steady state; "
              f"{short} cases of 1 s: {median['short_per_s']:.0f} cases/s, fixed cost {median['fixed_ms']:.2f} ms "
              f"per case and worker besides a {median['short_loop_ms']:.2f} ms loop")
    return out


def _synthetic_rows(first: int, count: int):
    import pyarrow as pa

    from cosim.studies.store import rows_table, schema_for
    from cosim.studies.sweep import column_types, metric_columns, table_columns

    types = column_types(["reference.radius"], {"reference.radius": "Real"})
    schema = schema_for(table_columns(["reference.radius"]), types)
    rows = []
    for i in range(first, first + count):
        row = dict.fromkeys(schema.names)
        row.update({c: 0.001 * i for c in metric_columns() if types[c] == pa.float64()})
        row.update(case_id=f"{i:016x}", status="ok", algorithm="gauss-seidel", steps=20, worker="tcp://127.0.0.1:1",
                   elapsed_s=0.004)
        row["reference.radius"] = 20.0 + 1e-3 * i
        rows.append(row)
    return rows_table(rows, schema), types


def store_section(work: Path, count: int) -> dict:
    """Append ``count`` one-row parts (the worst case: a batch per case) and time each append."""
    import pyarrow.parquet as pq

    from cosim.studies.store import CaseStore, read_table

    folder = work / "store"
    tables = [_synthetic_rows(i, 1) for i in range(count)]
    store = CaseStore(folder, tables[0][1])
    store.load()
    costs = []
    for table, _ in tables:
        started = time.perf_counter()
        store.append(table)
        costs.append(time.perf_counter() - started)
    store.write_table()
    started = time.perf_counter()
    again = CaseStore(folder, tables[0][1])
    again.load()
    load_s = time.perf_counter() - started
    started = time.perf_counter()
    rows = pq.read_table(folder / "cases.parquet").num_rows
    table_s = time.perf_counter() - started
    started = time.perf_counter()
    complete = read_table(folder).num_rows
    read_s = time.perf_counter() - started

    def window(k: int) -> float:  # the mean over 100 appends around the k-th (consolidations included)
        lo = max(0, min(k - 50, count - 100))
        return 1e3 * statistics.mean(costs[lo:lo + 100])

    out = {"count": count, "append_10th_ms": 1e3 * statistics.median(costs[5:15]), "append_last_ms":
           1e3 * statistics.median(costs[-10:]), "append_mean_first_100_ms": window(50),
           "append_mean_last_100_ms": window(count - 50), "load_s": load_s, "table_read_s": table_s,
           "read_table_s": read_s}
    assert rows == complete == count
    print(f"   case store, {count} one-row parts (a part per case, the worst case): append "
          f"{out['append_10th_ms']:.2f} ms for the 10th, {out['append_last_ms']:.2f} ms for the {count}th (means over "
          f"100 appends with the consolidations: {out['append_mean_first_100_ms']:.2f} and "
          f"{out['append_mean_last_100_ms']:.2f} ms); reading the record for a rerun {load_s:.2f} s; the consolidated "
          f"table {table_s:.3f} s (read_table {read_s:.3f} s)")
    return out


def scale_section(ssp: Path, work: Path, sizes: tuple[int, ...]) -> dict:
    import pyarrow.parquet as pq

    out = {}
    for n in sizes:
        folder = work / f"scale{n}"
        args = ["sweep", "--system", str(ssp), "--samples", str(n), "--seed", "1", "--uniform",
                "reference.radius=18,22", "--stop-time", "1", "--workers", "2", "--no-progress", "--out", str(folder)]
        run = run_command(args)
        rerun = run_command(args)
        start = run_command([*args, "--no-plot"])  # reading the record and the summary, no figures
        started = time.perf_counter()
        rows = pq.read_table(folder / "cases.parquet").num_rows
        read_s = time.perf_counter() - started
        parts = len(list((folder / "cases").glob("part-*.parquet")))
        out[n] = {**run, "rerun_wall_s": rerun["wall_s"], "rerun_no_plot_wall_s": start["wall_s"], "table_read_s": read_s,
                  "rows": rows, "parts": parts}
        print(f"   {n} cases of 1 s: {run['wall_s']:.1f} s ({n / run['wall_s']:.0f} cases/s) in {parts} parts; peak RSS "
              f"client {run['client_rss_mb']:.0f} MB, largest worker {run['worker_rss_mb']:.0f} MB; rerun with "
              f"nothing to do {rerun['wall_s']:.2f} s ({start['wall_s']:.2f} s without the figures); the table ({rows} rows) "
              f"reads in {read_s:.3f} s")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer runs and cases")
    p.add_argument("--rounds", type=int, default=None, help="rounds of the throughput section (default 3, quick 1)")
    p.add_argument("--sections", default="1,2,3", help="comma-separated sections to run")
    p.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)
    from cosim.spiral.build import SPIRAL_SSP, cached_build

    ssp = cached_build() / SPIRAL_SSP
    with tempfile.TemporaryDirectory(prefix="auv-cosim-bench-sweeps-") as tmp:
        work = Path(tmp)
        sections = {int(v) for v in args.sections.split(",")}
        results = {}
        if 1 in sections:
            results["reuse"] = reuse_section(ssp, 300 if args.quick else 2000)
        if 2 in sections:
            results["throughput"] = throughput_section(ssp, work, args.rounds or (1 if args.quick else 3))
        if 3 in sections:  # the sweeps first: a child's peak memory counts the parent's at the fork
            print("\n3. Scale")
            results["scale"] = scale_section(ssp, work, (300, 1000) if args.quick else (1000, 10_000))
            results["store"] = store_section(work, 1000 if args.quick else 10_000)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

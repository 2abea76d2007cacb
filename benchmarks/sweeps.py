"""Benchmarks of sweeps: ``python benchmarks/sweeps.py [--quick] [--json FILE]``.

1. FMU instance reuse (docs/fmi-notes.md, instance reuse): N one-step runs of the spiral system in
   one fresh process, with fresh instances (instantiate/free per run, what ``Master`` does by
   default) and with a :class:`cosim.studies.pool.InstancePool` (``fmi2Reset`` per run): time per run
   and peak resident memory, and whether the process survives.
2. Sweep throughput: a sweep of 300-s spiral cases at h = 0.05 s on a LocalCluster of 1 and 2
   worker processes: cases per minute (cluster start-up included, and in steady state from
   the per-case times), and the per-case overhead besides the simulation loop.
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
from fmpy import read_model_description
from cosim.engine.master import Master, RunSettings
from cosim.studies.pool import InstancePool
from cosim.ssp.archive import read_system
system = read_system(sys.argv[1])
mds = {c.name: read_model_description(str(system.source_path(c.name))) for c in system.components}
pool = InstancePool() if sys.argv[2] == "pooled" else None
runs = int(sys.argv[3])
settings = RunSettings(step=0.05, stop_time=0.05)
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
started = time.perf_counter()
for _ in range(runs):
    Master(system, settings, mds, instance_factory=pool).run()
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


def throughput_section(ssp: Path, work: Path, cases: int) -> dict:
    import pyarrow.parquet as pq

    out = {}
    print(f"\n2. Sweeps of {cases} spiral cases (300 s, h = 0.05 s) on a LocalCluster")
    print(f"   {'workers':>7} {'wall s':>7} {'cases/min':>10} {'steady cases/min':>17} {'loop s':>7} {'overhead s':>11}")
    for workers in (1, 2):
        folder = work / f"sweep{workers}"
        radii = ",".join(f"{20 + 10 * i / max(cases - 1, 1):.4f}" for i in range(cases))
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", "--system", str(ssp), "--vary",
                        f"reference.radius={radii}", "--workers", str(workers), "--no-plot", "--no-progress",
                        "--out", str(folder)], check=True, capture_output=True, timeout=3600)
        wall = time.perf_counter() - started
        rows = pq.read_table(folder / "cases.parquet").to_pylist()
        loop = statistics.median(r["wall_time_s"] for r in rows)
        overhead = statistics.median(r["elapsed_s"] - r["wall_time_s"] for r in rows)
        steady = 60 * workers / statistics.median(r["elapsed_s"] for r in rows)
        out[workers] = {"wall_s": wall, "cases_per_min": 60 * cases / wall, "steady_cases_per_min": steady,
                        "median_loop_s": loop, "median_overhead_s": overhead}
        print(f"   {workers:>7} {wall:>7.1f} {60 * cases / wall:>10.1f} {steady:>17.1f} {loop:>7.2f} {overhead:>11.3f}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer runs and cases")
    p.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)
    from cosim.spiral.build import SPIRAL_SSP, cached_build

    ssp = cached_build() / SPIRAL_SSP
    with tempfile.TemporaryDirectory(prefix="auv-cosim-bench-sweeps-") as tmp:
        results = {"reuse": reuse_section(ssp, 300 if args.quick else 2000),
                   "throughput": throughput_section(ssp, Path(tmp), 6 if args.quick else 16)}
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

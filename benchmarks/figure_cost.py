"""CPU time of the run's three figures: ``python benchmarks/figure_cost.py [--before DIR] [--rounds 3]``.

Draws trajectory.png, errors.png and controls.png of one default run (``auv-cosim run --no-plot``
made first) in fresh processes and reports the CPU time (``time.process_time``) of importing the
figures module (matplotlib) and of drawing each figure, medians over the rounds. CPU time, unlike
wall time, hardly moves when other jobs share the machine, so a before/after of the drawing
itself can be taken on a busy machine; ``--before DIR`` draws with the code of another checkout
in the same rounds, interleaved. ``--sweep`` times instead the figure of a 48-case sweep of
``reference.radius`` (rows as the case store holds them, synthetic), which the sweep command draws
after its cases.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

DRAW = r"""
import json, sys, time
t0 = time.process_time()
from cosim.spiral import figures
from cosim.engine.results import read_csv
t1 = time.process_time()
result = read_csv(sys.argv[1])
times = {"import": t1 - t0}
for name, make in (("trajectory", figures.trajectory_figure), ("errors", figures.errors_figure),
                   ("controls", figures.controls_figure)):
    a = time.process_time()
    figures.save_figure(make(result, title="co-simulation, h = 0.05 s, gauss-seidel"), f"{sys.argv[2]}/{name}.png")
    times[name] = time.process_time() - a
print(json.dumps(times))
"""


SWEEP = r"""
import json, sys, time
from pathlib import Path
t0 = time.process_time()
import cosim.spiral.figures
from cosim.studies.report import sweep_figures
t1 = time.process_time()
rows = [{"status": "ok", "case_id": str(i), "step_s": 0.05, "reference.radius": 10.0 + i,
         "final_error_m": 2.6e-6 * (1 + 0.01 * i), "max_error_after_100s_m": 2.7e-6 * (1 + 0.01 * i),
         "settle_time_10cm_s": 20.0 + 0.05 * (i // 4), "settle_time_1cm_s": 31.0, "peak_abs_tau.X": 640.0 + i}
        for i in range(48)]
a = time.process_time()
sweep_figures(rows, ["reference.radius"], Path(sys.argv[2]), {"reference.radius": "m"})
print(json.dumps({"import": t1 - t0, "sweep figure": time.process_time() - a}))
"""


def draw(csv: Path, out: Path, tree: Path | None, script: str = DRAW) -> dict[str, float]:
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    out.mkdir(parents=True, exist_ok=True)
    done = subprocess.run([sys.executable, "-c", script, str(csv), str(out)], capture_output=True, text=True, env=env,
                          cwd=tempfile.gettempdir(), timeout=600)
    if done.returncode != 0:
        raise SystemExit(done.stderr)
    return json.loads(done.stdout.splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--before", type=Path, metavar="DIR", help="also draw with the code of this checkout")
    p.add_argument("--sweep", action="store_true", help="the figure of a 48-case sweep instead")
    args = p.parse_args(argv)
    script, keys = (SWEEP, ("import", "sweep figure")) if args.sweep else \
        (DRAW, ("import", "trajectory", "errors", "controls"))
    trees = {"this code": None} if args.before is None else {"this code": None, "before": args.before.resolve()}
    with tempfile.TemporaryDirectory(prefix="auv-cosim-figure-cost-") as name:
        scratch = Path(name)
        subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--no-plot", "--out", str(scratch / "run")],
                       check=True, capture_output=True, timeout=600)
        csv = scratch / "run" / "results.csv"
        rows: dict[str, list[dict[str, float]]] = {label: [] for label in trees}
        for round_ in range(args.rounds):
            for label, tree in (trees.items() if round_ % 2 == 0 else reversed(trees.items())):
                rows[label].append(draw(csv, scratch / f"{label}-{round_}".replace(" ", "-"), tree, script))
    what = "the figure of a 48-case sweep" if args.sweep else "the three figures of the default run"
    print(f"{what}: CPU time in s, medians of {args.rounds} fresh processes")
    print(f"  {'':<10} " + " ".join(f"{k:>10}" for k in keys) + f" {'drawing':>9} {'all':>7}")
    for label, found in rows.items():
        medians = {k: statistics.median(r[k] for r in found) for k in keys}
        drawing = statistics.median(sum(r[k] for k in keys[1:]) for r in found)
        whole = statistics.median(sum(r.values()) for r in found)
        print(f"  {label:<10} " + " ".join(f"{medians[k]:10.3f}" for k in keys) + f" {drawing:9.3f} {whole:7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

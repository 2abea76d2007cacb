"""The main command as a newcomer meets it: ``python benchmarks/first_run.py [--rounds 3] [--before DIR]``.

Times the whole ``auv-cosim run`` (the spiral with its defaults: start-up, FMU loading, the loop,
results.csv, summary.json and the three figures) and ``auv-cosim run --no-plot``, each a fresh
process, alternating in each round so that both see the same machine, and reads the loop's own
wall time from each run's summary.json. Prints the medians and the ratios of the whole command
to the loop (the figures' cost is the difference of the two medians). The FMUs are built before
the first round (a first use builds them; that is not what is timed), and Python caches the
modules' bytecode as it does by default (``PYTHONDONTWRITEBYTECODE`` is dropped from the runs'
environment: with it every run compiles the project's modules anew, about 0.3 s here, which no
user's second run pays).

``--before DIR`` times the code of another checkout (``DIR`` first on ``PYTHONPATH``, its FMUs
built by it) in the same rounds, interleaved, for a before/after measured side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def one(folder: Path, system: Path | None, plot: bool, tree: Path | None = None) -> tuple[float, float]:
    """(wall time of the whole command, loop wall time from its summary.json) of one run, of the
    code of ``tree`` if given."""
    command = [sys.executable, "-m", "cosim.cli", "run", "--out", str(folder)]
    command += ["--system", str(system)] if system is not None else []
    command += [] if plot else ["--no-plot"]
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # the warm-up run caches the bytecode, as Python does by default
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env,
                          stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr}")
    return wall, json.loads((folder / "summary.json").read_text())["wall_time_s"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=3, help="runs of each kind (default 3; the medians are quoted)")
    p.add_argument("--system", type=Path, help="the system (default: the spiral built by this version)")
    p.add_argument("--json", type=Path, help="also write the figures to this file")
    p.add_argument("--before", type=Path, metavar="DIR", help="also time the code of this checkout, interleaved")
    args = p.parse_args(argv)
    trees = {"": None} if args.before is None else {"": None, "before: ": args.before.resolve()}
    kinds = [(label, tree, plot) for label, tree in trees.items() for plot in (True, False)]
    with tempfile.TemporaryDirectory(prefix="auv-cosim-first-run-") as name:
        scratch = Path(name)
        for label, tree in trees.items():  # builds the FMUs if that code has none yet
            one(scratch / "warm-up", args.system, False, tree)
        runs: dict[str, list[tuple[float, float]]] = {f"{label}{_kind(plot)}": [] for label, _, plot in kinds}
        for round_ in range(args.rounds):
            for label, tree, plot in (kinds if round_ % 2 == 0 else kinds[::-1]):
                key = f"{label}{_kind(plot)}"
                runs[key].append(one(scratch / f"{key}-{round_}".replace(": ", "-"), args.system, plot, tree))
    medians = {key: (statistics.median(w for w, _ in rows), statistics.median(l for _, l in rows))
               for key, rows in runs.items()}
    print(f"auv-cosim run, the spiral with its defaults: medians of {args.rounds} fresh processes")
    print(f"  {'':<36} {'whole s':>8} {'loop s':>8} {'whole / loop':>13}")
    for key, (whole, loop) in medians.items():
        print(f"  {key:<36} {whole:8.3f} {loop:8.3f} {whole / loop:13.2f}")
    for label in trees:
        figures = medians[f"{label}{_kind(True)}"][0] - medians[f"{label}{_kind(False)}"][0]
        print(f"  {label}the figures' cost (difference of the medians of the whole command): {figures:.3f} s")
    print("  each run (whole s / loop s):")
    for key, rows in runs.items():
        print(f"    {key:<34} " + ", ".join(f"{w:.2f}/{l:.3f}" for w, l in rows))
    if args.json:
        args.json.write_text(json.dumps({"runs": runs, "medians": medians}, indent=1) + "\n")
    return 0


def _kind(plot: bool) -> str:
    return "with the three figures" if plot else "--no-plot"


if __name__ == "__main__":
    raise SystemExit(main())

"""Regenerate every figure of the README and the docs from the current code, in one command:

    python docs/make_figures.py [--system FILE.ssp] [--out docs/figures]

It runs, in a scratch folder, what makes each figure: ``auv-cosim run`` (the spiral with its
defaults: ``trajectory.png``, ``errors.png``, ``controls.png`` of the README) and ``auv-cosim
study sampling`` (``sampling.png`` of docs/sampling.md), copies the figures into ``--out`` and
writes ``figures.json`` beside them: for each figure the command that drew it and the numbers it
shows, at full precision. ``tests/test_docs_figures.py`` runs the default run again and fails
when those numbers no longer are what the code gives: the committed figures are then stale, and
this command makes them again.

It also rewrites the README's sample output of ``auv-cosim run`` (the block after "prints a short
summary:") with what this run printed, but for the loop's wall time, which is the README's
measurement on an idle machine.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
README = ROOT / "README.md"
FIGURES = HERE / "figures"
RECORD = "figures.json"

RUN_FIGURES = ("trajectory.png", "errors.png", "controls.png")
SAMPLING_FIGURE = "sampling.png"

#: What each of the run's figures shows, as keys of summary.json.
SHOWN = {
    "trajectory.png": ("stop_time_s", "time_reached_s"),
    "errors.png": ("final_error_m", "max_error_after_100s_m", "settle_time_10cm_s", "settle_time_1cm_s"),
    "controls.png": ("peak_abs_tau", "mean_tau_after_100s"),
}

#: The relative tolerance within which a recorded number must be what the code gives: far below
#: any change of the code that moves a figure, far above the last bits of a platform's floats.
TOLERANCE = 1e-6

#: The README's sample output of the default run follows this sentence.
README_ANCHOR = "prints a short summary:\n\n```\n"


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=3600)
    if done.returncode != 0:
        raise SystemExit(f"auv-cosim {' '.join(args)} failed:\n{done.stderr}")
    return done


def default_run(scratch: Path, system: Path | None = None, plot: bool = True) -> tuple[dict, str]:
    """``auv-cosim run`` with the defaults into ``scratch/run``: (summary.json, what it printed)."""
    options = ["--system", str(system)] if system is not None else []
    done = cli("run", *options, "--out", str(scratch / "run"), "--no-progress", *([] if plot else ["--no-plot"]),
               cwd=scratch)
    return json.loads((scratch / "run" / "summary.json").read_text()), done.stdout


def shown_by_run(summary: dict) -> dict[str, dict]:
    """{figure: {key: value}}: the numbers of a run's summary each of its figures shows."""
    return {name: {key: summary[key] for key in keys} for name, keys in SHOWN.items()}


def sampling_rows(folder: Path) -> list[dict]:
    """The study's rows: step (None for the continuous design), compensation, final and max error."""
    import pyarrow.parquet as parquet

    rows = parquet.read_table(folder / "sampling.parquet").to_pylist()
    keep = ("step_s", "compensate_sampling", "status", "final_error_m", "max_error_after_100s_m")
    rows = [{key: row[key] for key in keep} for row in rows]
    return sorted(rows, key=lambda r: (r["step_s"] is not None, r["step_s"] or 0.0, bool(r["compensate_sampling"])))


def differences(recorded, produced, where: str = "", tolerance: float = TOLERANCE) -> list[str]:
    """Where ``produced`` is not ``recorded`` (numbers within ``tolerance``, relative)."""
    if isinstance(recorded, dict) and isinstance(produced, dict):
        found = []
        for key in sorted(set(recorded) | set(produced)):
            if key not in produced or key not in recorded:
                found.append(f"{where}{key}: recorded {recorded.get(key)!r}, produced {produced.get(key)!r}")
            else:
                found += differences(recorded[key], produced[key], f"{where}{key}.", tolerance)
        return found
    if isinstance(recorded, (int, float)) and isinstance(produced, (int, float)) \
            and not isinstance(recorded, bool) and not isinstance(produced, bool):
        if math.isclose(recorded, produced, rel_tol=tolerance, abs_tol=0.0):
            return []
    elif recorded == produced:
        return []
    return [f"{where.rstrip('.')}: recorded {recorded!r}, produced {produced!r}"]


#: The line of the run's output that measures the machine, not the code.
WALL_TIME_LINE = "  simulation loop wall time"


def rewrite_readme_output(printed: str) -> bool:
    """Put ``printed`` (the default run's output) in the README after :data:`README_ANCHOR`,
    keeping the README's loop wall time: the README says which measurement that one is (one run
    of this command on a shared machine would say little)."""
    text = README.read_text()
    start = text.find(README_ANCHOR)
    if start < 0:
        return False
    start += len(README_ANCHOR)
    end = text.index("```", start)
    kept = [line for line in text[start:end].splitlines() if line.startswith(WALL_TIME_LINE)]
    lines = [kept[0] if kept and line.startswith(WALL_TIME_LINE) else line for line in printed.rstrip("\n").splitlines()]
    README.write_text(text[:start] + "\n".join(lines) + "\n" + text[end:])
    return True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--system", type=Path, help="the system to run (default: the spiral built by this version)")
    p.add_argument("--out", type=Path, default=FIGURES, help="where the figures go (default: docs/figures)")
    p.add_argument("--no-readme", action="store_true", help="leave the README's sample output alone")
    args = p.parse_args(argv)
    system = None if args.system is None else args.system.resolve()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="auv-cosim-figures-") as name:
        scratch = Path(name)
        print("auv-cosim run ...", file=sys.stderr)
        summary, printed = default_run(scratch, system)
        print("auv-cosim study sampling ...", file=sys.stderr)
        options = ["--system", str(system)] if system is not None else []
        cli("study", "sampling", *options, "--out", str(scratch / "sampling"), "--no-progress", cwd=scratch)
        for figure in RUN_FIGURES:
            shutil.copyfile(scratch / "run" / figure, out / figure)
        shutil.copyfile(scratch / "sampling" / SAMPLING_FIGURE, out / SAMPLING_FIGURE)
        rows = sampling_rows(scratch / "sampling")
    record = {
        "about": "the numbers each figure of this folder shows, as the code made them; "
                 "python docs/make_figures.py makes the figures and this file again",
        "version": summary["provenance"].get("versions", {}).get("auv-cosim"),
        "figures": {
            **{name: {"command": "auv-cosim run", "shows": shown} for name, shown in shown_by_run(summary).items()},
            SAMPLING_FIGURE: {"command": "auv-cosim study sampling", "shows": {"rows": rows}},
        },
    }
    (out / RECORD).write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {', '.join(RUN_FIGURES)}, {SAMPLING_FIGURE} and {RECORD} into {out}")
    if not args.no_readme and out == FIGURES.resolve():
        if rewrite_readme_output(printed.replace(str(scratch / "run"), "results")):
            print("rewrote the README's sample output of auv-cosim run")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

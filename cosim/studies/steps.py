"""The step study (``auv-cosim study sampling``): the tracking error against the controller's step,
with and without the controller's sampling compensation (``controller.compensate_sampling``,
docs/sampling.md).

Every communication step h runs twice as a co-simulation of the system, once with the
compensation off (the continuous law evaluated at the sample instants, a steady error of
about 0.67 h m on the spiral) and once on; one continuous-time reference run gives the
continuous design's level. The table (``sampling.parquet``, one row per case) and the log-log
figure (``sampling.png``) of the final error against h are written into the study folder,
which is an ordinary sweep folder (rerunning the command recomputes nothing).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import CosimError
from cosim.files import atomic_path
from cosim.studies.cases import CONTINUOUS, STEP, Case, SweepSettings, kind_of
from cosim.spiral.scenario import DEFAULT_STOP_TIME
from cosim.studies.controllers import system_setting
from cosim.studies.sweep import Study, SystemPackage, run_sweep, study_system

STUDY_TABLE = "sampling.parquet"
STUDY_FIGURE = "sampling.png"
COMPENSATE = "controller.compensate_sampling"
DEFAULT_STEPS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5)

#: The study table's columns, in order (errors in m; max over t >= 100 s).
COLUMNS = ("step_s", "compensate_sampling", "algorithm", "status", "final_error_m", "max_error_after_100s_m",
           "error", "case_id")


def step_cases(steps: Sequence[float]) -> list[Case]:
    """For each step, the co-simulation with compensation off and on; and the reference."""
    cases = [Case({}, algorithm=CONTINUOUS)]
    for h in steps:
        for on in (False, True):
            cases.append(Case({STEP: float(h), COMPENSATE: on}))
    return cases


def step_table(report) -> list[dict[str, Any]]:
    """The study rows from the sweep's rows: the reference first, then by step and setting."""
    rows = []
    for r in report.rows:
        reference = r["algorithm"] == CONTINUOUS
        rows.append({
            "step_s": None if reference else float(r[STEP]),
            "compensate_sampling": None if reference else bool(r[COMPENSATE]),
            "algorithm": r["algorithm"],
            "status": r["status"],
            "final_error_m": r.get("final_error_m"),
            "max_error_after_100s_m": r.get("max_error_after_100s_m"),
            "error": r.get("error"),
            "case_id": r["case_id"],
        })
    rows.sort(key=lambda r: (r["step_s"] is not None, r["step_s"] or 0.0, bool(r["compensate_sampling"])))
    return rows


def write_table(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    import pyarrow as pa  # deferred: pyarrow is slow to import and only the table needs it
    import pyarrow.parquet as pq

    schema = pa.schema([("step_s", pa.float64()), ("compensate_sampling", pa.bool_()), ("algorithm", pa.string()),
                        ("status", pa.string()), ("final_error_m", pa.float64()),
                        ("max_error_after_100s_m", pa.float64()), ("error", pa.string()), ("case_id", pa.string())])
    table = pa.Table.from_pylist([{c: r[c] for c in COLUMNS} for r in rows], schema=schema)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """h, then final and max error after 100 s for each setting; the continuous level below."""
    by = {(r["step_s"], r["compensate_sampling"]): r for r in rows if r["step_s"] is not None}
    steps = sorted({h for h, _ in by})

    def cell(r, key):
        if r is None:
            return "-"
        if r["status"] != "ok" or r[key] is None:
            return "diverged" if "diverged" in (r["error"] or "") else "failed"
        return f"{r[key]:.3e} m"

    header = ("h", "off: final", "off: max t>=100 s", "on: final", "on: max t>=100 s", "off / on")
    lines = []
    for h in steps:
        off, on = by.get((h, False)), by.get((h, True))
        ratio = "-"
        if off and on and off["status"] == on["status"] == "ok" and on["final_error_m"]:
            ratio = f"{off['final_error_m'] / on['final_error_m']:.3g}"
        lines.append([f"{h:g} s", cell(off, "final_error_m"), cell(off, "max_error_after_100s_m"),
                      cell(on, "final_error_m"), cell(on, "max_error_after_100s_m"), ratio])
    widths = [max(len(t), *(len(line[i]) for line in lines)) for i, t in enumerate(header)] if lines else []
    out = ["  ".join(t.rjust(w) for t, w in zip(header, widths)), "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(line, widths)) for line in lines]
    reference = [r for r in rows if r["step_s"] is None and r["status"] == "ok"]
    if reference:
        out.append(f"continuous design: final {reference[0]['final_error_m']:.3e} m, "
                   f"max t>=100 s {reference[0]['max_error_after_100s_m']:.3e} m")
    return "\n".join(out)


def step_figure(rows: Sequence[dict[str, Any]], path: Path, algorithm: str, controller: str | None = None) -> Path:
    """The final error against h, log-log, for both settings; the steps are the x ticks, in plain
    decimals. ``controller`` (what the controller ran with) goes under the title."""
    from matplotlib.ticker import FixedLocator, NullLocator

    from cosim.spiral.figures import log_scale, save_figure, styled_figure  # matplotlib

    with styled_figure(6.8, 4.6) as figure:
        ax = figure.subplots()
        for on, label, marker in ((False, "compensation off (law at the sample instants)", "s"),
                                  (True, "compensation on (controller.compensate_sampling)", "o")):
            ok = [r for r in rows if r["compensate_sampling"] is on and r["status"] == "ok" and r["final_error_m"]]
            ok.sort(key=lambda r: r["step_s"])
            ax.loglog([r["step_s"] for r in ok], [r["final_error_m"] for r in ok], marker=marker, label=label)
            failed = sorted(r["step_s"] for r in rows if r["compensate_sampling"] is on and r["status"] != "ok")
            if failed:
                ax.plot([], [], linestyle="none", label=f"  {'off' if not on else 'on'}: diverged at h = "
                        + ", ".join(f"{h:g}" for h in failed) + " s")
        reference = [r for r in rows if r["step_s"] is None and r["status"] == "ok" and r["final_error_m"]]
        if reference:
            ax.axhline(reference[0]["final_error_m"], color="black", linestyle=":",
                       label=f"continuous design ({reference[0]['final_error_m']:.2g} m)")
        steps = sorted({r["step_s"] for r in rows if r["step_s"] is not None})
        if steps:
            h = np.array(steps)
            ax.loglog(h, 0.67 * h, color="grey", linestyle="--", linewidth=0.8, label="0.67 h m")
        log_scale(ax, "x")
        log_scale(ax, "y")
        if steps:  # the steps run, written as they were asked for
            ax.xaxis.set_major_locator(FixedLocator(steps))
            ax.xaxis.set_major_formatter(lambda value, _: f"{value:g}")
            ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xlabel("controller step h [s]")
        ax.set_ylabel("|e| at the stop time [m]")
        ax.set_title(f"Tracking error against the controller's step ({algorithm})"
                     + (f"\n{controller}" if controller else ""), fontsize=9)
        ax.legend(loc="best", fontsize=7)
        return save_figure(figure, path)


def run_step_study(system_path: Path, folder: Path, *, steps: Sequence[float] = DEFAULT_STEPS,
                 stop_time: float = DEFAULT_STOP_TIME, algorithm: str = "gauss-seidel", workers: int | None = None,
                 scheduler: str | None = None, executor: str | None = None, progress: bool = True,
                 plot: bool = True) -> Study:
    """Run the study into ``folder`` (a sweep folder, rerunnable) and write its table and figure."""
    steps = sorted({float(h) for h in steps})
    if not steps or not all(h > 0.0 and np.isfinite(h) for h in steps):
        raise CosimError(f"--steps: expected finite steps > 0 s, got {', '.join(f'{h:g}' for h in steps) or 'none'}")
    system, kinds = study_system(system_path, "step", stop_time=stop_time, steps=steps, needs=[COMPENSATE],
                                 steady=True, step_option="--steps")
    controller = system_setting(system)
    package = SystemPackage.from_path(system_path)
    settings = SweepSettings(package.digest, stop_time, min(steps), algorithm, {})
    report = run_sweep(package, step_cases(steps), settings, Path(folder),
                       kinds={STEP: "Real", COMPENSATE: kind_of(COMPENSATE, kinds)}, workers=workers,
                       scheduler=scheduler, executor=executor, progress=progress)
    rows = step_table(report)
    table_path = write_table(rows, Path(folder) / STUDY_TABLE)
    figure = step_figure(rows, Path(folder) / STUDY_FIGURE, algorithm, controller) if plot else None
    return Study.written(report, rows, f"{controller}\n{format_table(rows)}", table_path, figure)

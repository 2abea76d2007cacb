"""The current study (``auv-cosim study current``): the tracking error against the ocean current.

Every current speed runs in every direction (the current flows toward it, from north toward
east), and with ``seeds`` > 0 also as a Gauss-Markov current of that mean speed drawn with
each seed 1 ... seeds; every one of these cases runs once with each controller setting
(:mod:`cosim.studies.controllers`: the default controller, which estimates the current, and
the paper's law, which does not), as a co-simulation of the system and, with ``reference``,
also as the continuous-time loop. Still water (speed 0) runs once per setting. The study writes
``current.csv`` (one row per case), ``current.png`` (the max error after 100 s against the
speed, each setting's worst and median over the directions and seeds) and ``summary.txt``
(``docs/sweeps.md``, "The current study"). The folder is an ordinary sweep folder: rerunning
the command runs only what it lacks.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.errors import CosimError
from cosim.files import AtomicFile
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME
from cosim.studies.cases import CONTINUOUS, Case, SweepSettings, kind_of
from cosim.studies.controllers import CONTROLLER, DEFAULT_CONTROLLERS, describe, parse_controllers, with_controllers
from cosim.studies.report import preload_figures, wrapped_title

if TYPE_CHECKING:
    from cosim.studies.sweep import Study

STUDY_TABLE = "current.csv"
STUDY_FIGURE = "current.png"

SPEED, DIRECTION = "current.speed", "current.direction"
SEED, SPEED_SIGMA, DIRECTION_SIGMA, TIME_CONSTANT = (
    "current.seed", "current.speed_sigma", "current.direction_sigma", "current.time_constant")

#: The label columns of a case: the speed (m/s), the direction (deg) and the Gauss-Markov seed
#: (0: a constant current).
SPEED_LABEL, DIRECTION_LABEL, SEED_LABEL = "speed_m_s", "direction_deg", "seed"

DEFAULT_SPEEDS = (0.0, 0.1, 0.25, 0.5, 0.75, 1.0)
DEFAULT_DIRECTIONS_DEG = (0.0, 90.0, 180.0, 270.0)

#: The study table's columns, in order (errors in m; max over t >= 100 s).
COLUMNS = (CONTROLLER, SPEED_LABEL, DIRECTION_LABEL, SEED_LABEL, "algorithm", "status",
           "max_error_after_100s_m", "final_error_m", "error", "case_id")

#: A range of errors (largest / smallest) beyond which the figure's error axis is logarithmic.
LOG_AXIS_RATIO = 30.0


@dataclass(frozen=True)
class GaussMarkov:
    """The slowly varying current of the study's seeded cases (``seeds`` = 0: none)."""

    seeds: int = 0
    speed_sigma: float = 0.1  # m/s
    direction_sigma_deg: float = 0.0
    time_constant: float = 300.0  # s

    def __post_init__(self) -> None:
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 0:
            raise CosimError(f"--seeds: expected a whole number >= 0, got {self.seeds!r}")
        for name, low in (("speed_sigma", 0.0), ("direction_sigma_deg", 0.0), ("time_constant", None)):
            value = getattr(self, name)
            bad = not (isinstance(value, (int, float)) and math.isfinite(value))
            if bad or (low is not None and value < low) or (low is None and value <= 0.0):
                bound = "> 0" if low is None else ">= 0"
                raise CosimError(f"--{name.replace('_deg', '').replace('_', '-')}: expected a finite number "
                                 f"{bound}, got {value!r}")

    def bindings(self, seed: int) -> dict[str, Any]:
        return {SEED: seed, SPEED_SIGMA: float(self.speed_sigma),
                DIRECTION_SIGMA: math.radians(self.direction_sigma_deg), TIME_CONSTANT: float(self.time_constant)}


def _checked(values: Sequence[float], what: str, low: float | None = None) -> list[float]:
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (low is not None and v < low):
            bound = f" >= {low:g}" if low is not None else ""
            raise CosimError(f"--{what}: expected finite numbers{bound}, got {v!r}")
        out.append(float(v))
    if not out:
        raise CosimError(f"--{what}: give at least one value")
    return sorted(set(out))


def current_cases(speeds: Sequence[float], directions_deg: Sequence[float], gauss_markov: GaussMarkov,
                  controllers: Sequence[str], reference: bool = False) -> list[Case]:
    """The study's cases (see the module doc), each with its labels."""
    points = []
    for speed in _checked(speeds, "speeds", 0.0):
        for direction in (_checked(directions_deg, "directions") if speed > 0.0 else [0.0]):
            values = {SPEED: speed, DIRECTION: math.radians(direction)}
            labels = {SPEED_LABEL: speed, DIRECTION_LABEL: direction}
            points.append(Case(values, labels={**labels, SEED_LABEL: 0}))
            if speed > 0.0:
                points += [Case({**values, **gauss_markov.bindings(seed)}, labels={**labels, SEED_LABEL: seed})
                           for seed in range(1, gauss_markov.seeds + 1)]
    if reference:
        points = [Case(p.values, algorithm, p.labels) for p in points for algorithm in (None, CONTINUOUS)]
    return with_controllers(points, controllers)


def current_table(report) -> list[dict[str, Any]]:
    """The study rows from the sweep's rows, ordered by setting, speed, direction, seed."""
    rows = [{
        CONTROLLER: r[CONTROLLER], SPEED_LABEL: float(r[SPEED_LABEL]), DIRECTION_LABEL: float(r[DIRECTION_LABEL]),
        SEED_LABEL: int(r[SEED_LABEL]), "algorithm": r["algorithm"], "status": r["status"],
        "max_error_after_100s_m": r.get("max_error_after_100s_m"), "final_error_m": r.get("final_error_m"),
        "error": r.get("error"), "case_id": r["case_id"],
    } for r in report.rows]
    rows.sort(key=lambda r: (r[CONTROLLER], r["algorithm"] == CONTINUOUS, r[SPEED_LABEL], r[DIRECTION_LABEL],
                             r[SEED_LABEL]))
    return rows


def write_table(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    with AtomicFile(path) as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        for r in rows:
            writer.writerow(["" if r[c] is None else (repr(r[c]) if isinstance(r[c], float) else r[c])
                             for c in COLUMNS])
    return path


def _group(rows: Sequence[Mapping[str, Any]], controller: str, algorithm_is_reference: bool, varying: bool):
    """{speed: [max error after 100 s, or inf for a failed case]} of one setting's cases."""
    out: dict[float, list[float]] = {}
    for r in rows:
        if (r[CONTROLLER] != controller or (r["algorithm"] == CONTINUOUS) != algorithm_is_reference
                or (r[SEED_LABEL] > 0) != varying):
            continue
        value = r["max_error_after_100s_m"] if r["status"] == "ok" else None
        out.setdefault(r[SPEED_LABEL], []).append(math.inf if value is None else float(value))
    return out


def _length(value: float) -> str:
    """An error in the unit that reads best: m from 1 m, mm from 1 mm, else um."""
    if math.isinf(value):
        return "failed"
    for unit, scale in (("m", 1.0), ("mm", 1e-3)):
        if abs(value) >= scale:
            return f"{value / scale:.3g} {unit}"
    return f"{value / 1e-6:.3g} um"


def format_table(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], header: str) -> str:
    """Per speed and setting: the worst and median max |e| after 100 s over the directions (and
    the seeds), and the ratio of each setting's worst to the first setting's."""
    lines = []
    kinds = [("constant", False, False), ("Gauss-Markov", True, False), ("constant", False, True),
             ("Gauss-Markov", True, True)]
    for label, varying, reference in kinds:
        groups = {c: _group(rows, c, reference, varying) for c in controllers}
        speeds = sorted({s for g in groups.values() for s in g})
        if not speeds:
            continue
        columns = ["speed"]
        for c in controllers:
            columns += [f"{c}: worst", f"{c}: median"]
        columns += [f"{c} / {controllers[0]}" for c in controllers[1:]]
        table = []
        for s in speeds:
            line = [f"{s:g} m/s"]
            worst = {}
            for c in controllers:
                values = groups[c].get(s, [])
                worst[c] = max(values) if values else None
                line += [_length(worst[c]) if values else "-",
                         _length(float(np.percentile(values, 50, method="inverted_cdf"))) if values else "-"]
            for c in controllers[1:]:
                a, b = worst.get(c), worst.get(controllers[0])
                line.append(f"{a / b:.3g}" if a is not None and b and math.isfinite(a) and math.isfinite(b) else "-")
            table.append(line)
        widths = [max(len(h), *(len(t[i]) for t in table)) for i, h in enumerate(columns)]
        lines.append(f"{label} current ({'continuous-time loop' if reference else 'co-simulation'}), "
                     f"max |e| for t >= 100 s over the directions{' and seeds' if varying else ''}:")
        lines.append("  ".join(h.rjust(w) for h, w in zip(columns, widths)))
        lines.append("  ".join("-" * w for w in widths))
        lines += ["  ".join(t.rjust(w) for t, w in zip(line, widths)) for line in table]
    failed = sum(r["status"] != "ok" for r in rows)
    if failed:
        lines.append(f"{failed} failed case{'s' if failed != 1 else ''} (see the error column of {STUDY_TABLE})")
    return "\n".join([header, *lines])


def current_figure(rows: Sequence[Mapping[str, Any]], path: Path, controllers: Sequence[str], *, title: str) -> Path:
    """The max |e| after 100 s against the current speed: each setting's worst (solid) and
    median (dashed) over the directions, its Gauss-Markov cases (crosses: worst; plus: median)
    and the continuous-time loop's worst (dotted) where it ran; log axis for a wide range."""
    from cosim.spiral.figures import save_figure, styled_figure  # matplotlib

    finite = [r["max_error_after_100s_m"] for r in rows
              if r["status"] == "ok" and r["max_error_after_100s_m"] and r[SPEED_LABEL] > 0.0]
    with styled_figure(10.5, 5.0) as figure:
        ax = figure.subplots()
        for index, c in enumerate(controllers):
            color = f"C{index}"
            for varying, reference, style in ((False, False, "-"), (True, False, None), (False, True, ":"),
                                              (True, True, None)):
                groups = _group(rows, c, reference, varying)
                speeds = sorted(groups)
                if not speeds:
                    continue
                worst = [1e3 * max(groups[s]) for s in speeds]
                median = [1e3 * float(np.percentile(groups[s], 50, method="inverted_cdf")) for s in speeds]
                if varying and reference:
                    ax.plot(speeds, worst, linestyle="none", marker="1", markersize=9, color=color,
                            label=f"{c}: Gauss-Markov, continuous-time loop, worst")
                elif varying:
                    ax.plot(speeds, worst, linestyle="none", marker="x", color=color,
                            label=f"{c}: Gauss-Markov, worst of the seeds")
                    ax.plot(speeds, median, linestyle="none", marker="+", color=color,
                            label=f"{c}: Gauss-Markov, median")
                elif reference:
                    ax.plot(speeds, worst, linestyle=style, color=color, label=f"{c}: continuous-time loop, worst")
                else:
                    ax.plot(speeds, worst, linestyle=style, marker="o", color=color,
                            label=f"{c}: worst over the directions")
                    ax.plot(speeds, median, linestyle="--", color=color, linewidth=0.9,
                            label=f"{c}: median")
        if finite and max(finite) / min(finite) > LOG_AXIS_RATIO:
            ax.set_yscale("log")
        ax.set_xlabel("current speed [m/s]")
        ax.set_ylabel("max |e| for t >= 100 s [mm]")
        ax.set_title("Tracking error against the ocean current")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
        figure.suptitle(wrapped_title(title, 140), fontsize=8)
        return save_figure(figure, path)


def run_current_study(system_path: Path, folder: Path, *, speeds: Sequence[float] = DEFAULT_SPEEDS,
                      directions_deg: Sequence[float] = DEFAULT_DIRECTIONS_DEG,
                      gauss_markov: GaussMarkov = GaussMarkov(), controllers: Sequence[str] = DEFAULT_CONTROLLERS,
                      reference: bool = False, step: float = DEFAULT_STEP, stop_time: float = DEFAULT_STOP_TIME,
                      algorithm: str = "gauss-seidel", workers: int | None = None, scheduler: str | None = None,
                      executor: str | None = None, progress: bool = True, plot: bool = True) -> Study:
    """Run the study into ``folder`` (a sweep folder, rerunnable) and write its table and figure."""
    from cosim.studies.sweep import Study, SystemPackage, run_sweep, study_system  # pyarrow, tqdm: not for parsing

    controllers = parse_controllers(controllers)
    cases = current_cases(speeds, directions_deg, gauss_markov, controllers, reference)
    names = list(dict.fromkeys(n for c in cases for n in c.values))
    _, kinds = study_system(system_path, "current", stop_time=stop_time, steps=[step], needs=names, steady=True)
    package = SystemPackage.from_path(system_path)
    settings = SweepSettings(package.digest, stop_time, step, algorithm)
    report = run_sweep(package, cases, settings, Path(folder), kinds={n: kind_of(n, kinds) for n in names},
                       workers=workers, scheduler=scheduler, executor=executor, progress=progress,
                       background=preload_figures if plot else None)
    rows = current_table(report)
    gm = (f"; Gauss-Markov seeds 1-{gauss_markov.seeds}: speed sigma {gauss_markov.speed_sigma:g} m/s, direction "
          f"sigma {gauss_markov.direction_sigma_deg:g} deg, T = {gauss_markov.time_constant:g} s"
          if gauss_markov.seeds else "")
    header = (f"Current study: {len(rows)} cases, h = {step:g} s, {algorithm}, {stop_time:g} s{gm}\n"
              f"{describe(controllers)}")
    table_path = write_table(rows, Path(folder) / STUDY_TABLE)
    figure = current_figure(rows, Path(folder) / STUDY_FIGURE, controllers, title=header) if plot else None
    return Study.written(report, rows, format_table(rows, controllers, header), table_path, figure)

"""Monte Carlo study: the spiral from uncertain start poses with an uncertain plant.

Each sample draws, uniformly, the plant's start position and heading around the system's
(:data:`POSE`) and a factor in ``[1 - spread, 1 + spread]`` for each of
:data:`UNCERTAIN_PARAMETERS`, while the controller keeps the nominal model. The draws are one
seeded matrix filled row by row, so sample k is the same for every sample count and a larger
``--samples`` keeps the cases already run. It writes ``montecarlo.csv`` (percentiles; a case
that never settles counts as +inf, "never"), ``montecarlo.png`` and ``summary.txt``
(``docs/sweeps.md``, "The Monte Carlo study").
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import CosimError
from cosim.files import atomic_write
from cosim.studies.cases import Case, SweepSettings, check_case_count, check_seed, kind_of
from cosim.studies.report import preload_figures
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME
from cosim.studies.sweep import Study, SystemPackage, run_sweep, study_system

SAMPLE = "sample"
STUDY_TABLE = "montecarlo.csv"
STUDY_FIGURE = "montecarlo.png"

#: The plant's start pose that is drawn: (name, kind of spread).
POSE = (("plant.eta0.x", "position"), ("plant.eta0.y", "position"), ("plant.eta0.z", "position"),
        ("plant.eta0.psi", "heading"))

#: The plant parameters whose uncertainty is drawn (the ones that are not 0 in the nominal model).
UNCERTAIN_PARAMETERS = ("m", "I_x", "I_y", "I_z", "X_udot", "Y_vdot", "Z_wdot", "M_qdot", "N_rdot",
                        "X_u", "Y_v", "Z_w", "M_q", "N_r", "X_uu", "Y_vv", "Z_ww", "M_qq", "N_rr")

#: The metrics of the percentile table: (column, label, unit, scale to the unit).
METRICS = (
    ("final_error_m", "final |e|", "mm", 1e3),
    ("max_error_after_100s_m", "max |e|, t >= 100 s", "mm", 1e3),
    ("rms_error_after_100s_m", "rms |e|, t >= 100 s", "mm", 1e3),
    ("settle_time_10cm_s", "settled below 10 cm at", "s", 1.0),
    ("settle_time_1cm_s", "settled below 1 cm at", "s", 1.0),
    ("peak_abs_tau.X", "peak |X|", "N", 1.0),
)

#: Metrics where a missing value means "never" (+inf), not "unknown".
NEVER_METRICS = ("settle_time_10cm_s", "settle_time_1cm_s")

PERCENTILES = (5, 25, 50, 75, 95)


@dataclass(frozen=True)
class Uncertainty:
    position_spread_m: float = 2.0
    heading_spread_deg: float = 10.0
    parameter_spread: float = 0.1

    def __post_init__(self) -> None:
        for name in ("position_spread_m", "heading_spread_deg", "parameter_spread"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise CosimError(f"{name.replace('_', ' ')}: expected a finite number >= 0, got {value!r}")
        if self.parameter_spread >= 1:
            raise CosimError(f"parameter spread {self.parameter_spread!r}: expected below 1 (a factor of "
                             f"1 - spread must stay positive)")


def nominal_values(system, names: Sequence[str]) -> dict[str, float]:
    """The nominal value of each ``component.variable`` of ``names``: the system's binding, else
    the FMU's start value. A name the system lacks is an error listing the missing ones."""
    system = system.with_interfaces()
    bound = system.parameters()
    out, missing = {}, []
    for name in names:
        if name in bound:
            out[name] = float(bound[name])
            continue
        component, _, variable = name.partition(".")
        interface = system.interfaces.get(component)
        found = interface.variables.get(variable) if interface is not None else None
        start = found.start if found is not None else None
        if start is None:
            missing.append(name)
        else:
            out[name] = float(start)
    if missing:
        raise CosimError(f"the system has no value for {', '.join(missing)} (the Monte Carlo study draws them)")
    return out


def montecarlo_cases(nominal: Mapping[str, float], samples: int, seed: int, uncertainty: Uncertainty) -> list[Case]:
    """``samples`` cases, each labelled with its sample number (see the module doc)."""
    if not (isinstance(samples, int) and samples >= 1):
        raise CosimError(f"--samples: expected a whole number >= 1, got {samples!r}")
    check_case_count(samples, f"--samples {samples}")
    check_seed(seed)
    parameters = [f"plant.{p}" for p in UNCERTAIN_PARAMETERS]
    draws = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(samples, len(POSE) + len(parameters)))
    spread = {"position": uncertainty.position_spread_m, "heading": math.radians(uncertainty.heading_spread_deg)}
    cases = []
    for k, row in enumerate(draws):
        values: dict[str, float] = {}
        for (name, kind), u in zip(POSE, row):
            if spread[kind] > 0:
                values[name] = nominal[name] + spread[kind] * float(u)
        if uncertainty.parameter_spread > 0:
            for name, u in zip(parameters, row[len(POSE):]):
                values[name] = nominal[name] * (1.0 + uncertainty.parameter_spread * float(u))
        cases.append(Case(values, labels={SAMPLE: k}))
    return cases


def _values(rows: Sequence[Mapping[str, Any]], metric: str) -> np.ndarray:
    """The metric over the successful cases; "never" as +inf for the settle times."""
    never = metric in NEVER_METRICS
    out = [r.get(metric) for r in rows]
    return np.array([math.inf if (v is None and never) else v for v in out if v is not None or never], dtype=float)


def percentile_table(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per metric: cases, never (settle times), min, the :data:`PERCENTILES`, max, mean,
    in the metric's unit (None where undefined)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    table = []
    for metric, label, unit, scale in METRICS:
        values = _values(ok, metric)
        row: dict[str, Any] = {"metric": metric, "label": label, "unit": unit, "cases": int(values.size),
                               "never": int(np.isinf(values).sum()) if metric in NEVER_METRICS else 0}
        if values.size:
            scaled = values * scale
            row["min"] = float(scaled.min())
            for p in PERCENTILES:
                # "inverted_cdf": an order statistic, so a percentile among never-settled cases is inf
                row[f"p{p}"] = float(np.percentile(scaled, p, method="inverted_cdf"))
            row["max"] = float(scaled.max())
            finite = scaled[np.isfinite(scaled)]
            row["mean"] = float(finite.mean()) if finite.size == scaled.size else None
        else:
            row.update(dict.fromkeys(["min", *(f"p{p}" for p in PERCENTILES), "max", "mean"]))
        table.append(row)
    return table


def _number(value: float | None) -> str:
    if value is None:
        return "-"
    if math.isinf(value):
        return "never"
    return f"{value:.4g}"


def format_table(table: Sequence[Mapping[str, Any]], failed: int) -> str:
    header = ["metric", "unit", "cases", "never", "min", *(f"p{p}" for p in PERCENTILES), "max", "mean"]
    lines = [[r["label"], r["unit"], str(r["cases"]), str(r["never"]) if r["metric"] in NEVER_METRICS else "",
              *(_number(r[k]) for k in ["min", *(f"p{p}" for p in PERCENTILES), "max", "mean"])] for r in table]
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(header)]
    out = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(header, widths))),
           "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(line, widths))) for line in lines]
    if failed:
        out.append(f"{failed} failed case{'s' if failed != 1 else ''} left out (see the error column of cases.parquet)")
    return "\n".join(out)


def write_table(table: Sequence[Mapping[str, Any]], path: Path) -> Path:
    columns = ["metric", "unit", "cases", "never", "min", *(f"p{p}" for p in PERCENTILES), "max", "mean"]

    def write(handle) -> None:
        text = io.StringIO(newline="")
        writer = csv.writer(text)
        writer.writerow(columns)
        for r in table:
            writer.writerow(["" if r[c] is None else ("inf" if isinstance(r[c], float) and math.isinf(r[c])
                                                       else r[c]) for c in columns])
        handle.write(text.getvalue().encode())

    return atomic_write(path, write)


def _ecdf(axis, values: np.ndarray, label: str, total: int, unit: str) -> None:
    """Draw the empirical distribution of ``values`` (+inf: never) as a share of ``total`` cases."""
    finite = np.sort(values[np.isfinite(values)])
    if not finite.size:
        axis.plot([], [], label=f"{label}: never ({total - finite.size} of {total})")
        return
    share = np.arange(1, finite.size + 1) / total
    never = values.size - finite.size
    suffix = f", {never} of {total} never" if never else ""
    axis.step(np.concatenate([[finite[0]], finite]), np.concatenate([[0.0], share]), where="post",
              label=f"{label} (median {_number(float(np.percentile(values, 50, method='inverted_cdf')))} {unit}{suffix})")


def montecarlo_figure(rows: Sequence[Mapping[str, Any]], path: Path, *, title: str) -> Path:
    """Two panels: the distribution functions of the errors [mm] and of the settle times [s]."""
    from cosim.spiral.figures import save_figure, styled_figure  # matplotlib

    ok = [r for r in rows if r.get("status") == "ok"]
    with styled_figure(10.5, 4.2) as figure:
        left, right = figure.subplots(1, 2)
        for metric, label in (("final_error_m", "|e| at the stop time"), ("max_error_after_100s_m", "max |e|, t >= 100 s")):
            _ecdf(left, _values(ok, metric) * 1e3, label, len(ok), "mm")
        left.set_xlabel("position error [mm]")
        left.set_ylabel("share of cases [-]")
        left.set_title("error distribution")
        left.legend(loc="lower right")
        for metric, label in (("settle_time_10cm_s", "|e| < 10 cm from"), ("settle_time_1cm_s", "|e| < 1 cm from")):
            _ecdf(right, _values(ok, metric), label, len(ok), "s")
        right.set_xlabel("settle time [s]")
        right.set_ylabel("share of cases [-]")
        right.set_title("settle-time distribution")
        right.legend(loc="lower right")
        for axis in (left, right):
            axis.set_ylim(0.0, 1.02)
        figure.suptitle(title, fontsize=11)
        return save_figure(figure, path)


def run_montecarlo(system_path: Path, folder: Path, *, samples: int, seed: int = 0,
                   uncertainty: Uncertainty = Uncertainty(), step: float = DEFAULT_STEP,
                   stop_time: float = DEFAULT_STOP_TIME, algorithm: str = "gauss-seidel", workers: int | None = None,
                   scheduler: str | None = None, executor: str | None = None, progress: bool = True,
                   plot: bool = True) -> Study:
    """Run the study into ``folder`` (a sweep folder, rerunnable) and write its table and figure."""
    wanted = [name for name, _ in POSE] + [f"plant.{p}" for p in UNCERTAIN_PARAMETERS]
    system, kinds = study_system(system_path, "Monte Carlo", stop_time=stop_time, steps=[step], needs=wanted)
    cases = montecarlo_cases(nominal_values(system, wanted), samples, seed, uncertainty)
    package = SystemPackage.from_path(system_path)
    settings = SweepSettings(package.digest, stop_time, step, algorithm)
    names = list(dict.fromkeys(n for c in cases for n in c.values))
    report = run_sweep(package, cases, settings, Path(folder), kinds={n: kind_of(n, kinds) for n in names},
                       workers=workers, scheduler=scheduler, executor=executor, progress=progress,
                       background=preload_figures if plot else None)
    table = percentile_table(report.rows)
    failed = sum(r.get("status") != "ok" for r in report.rows)
    heading = (f"Monte Carlo: {sum(r.get('status') == 'ok' for r in report.rows)} cases (seed {seed}), start "
               f"±{uncertainty.position_spread_m:g} m and ±{uncertainty.heading_spread_deg:g}°, plant parameters "
               f"±{100 * uncertainty.parameter_spread:g} %, h = {step:g} s")
    text = heading + "\n" + format_table(table, failed)
    table_path = write_table(table, Path(folder) / STUDY_TABLE)
    figure = montecarlo_figure(report.rows, Path(folder) / STUDY_FIGURE, title=heading) if plot else None
    return Study.written(report, table, text, table_path, figure)

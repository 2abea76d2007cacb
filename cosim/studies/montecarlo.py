"""Monte Carlo study: the spiral from uncertain start poses with an uncertain plant.

Each sample draws, uniformly, the plant's start position and heading around the system's
(:data:`POSE`) and a factor in ``[1 - spread, 1 + spread]`` for each of
:data:`UNCERTAIN_PARAMETERS` (the damping coefficients and the added masses may have spreads of
their own), while the controller keeps the nominal model. With a symmetric hull (the default: a
body of revolution) the parameters of :data:`SYMMETRIC_PAIRS` share one factor, as that
symmetry ties them. The draws are one seeded matrix filled row by row, so sample k is the same
for every sample count and a larger ``--samples`` keeps the cases already run; every sample
runs once with each controller setting (:mod:`cosim.studies.controllers`). It writes
``montecarlo.csv`` (percentiles per setting; a case that never settles counts as +inf,
"never"), ``montecarlo.png`` and ``summary.txt`` (``docs/sweeps.md``, "The Monte Carlo study").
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
from cosim.studies.controllers import (
    CONTROLLER, DEFAULT_CONTROLLERS, ESTIMATION, INTEGRAL, describe, parse_controllers, with_controllers,
)
from cosim.studies.report import preload_figures, wrapped_title
from cosim.spiral.mission import is_mission
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME
from cosim.studies.shared import mission_metric_columns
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
ADDED_MASSES = ("X_udot", "Y_vdot", "Z_wdot", "M_qdot", "N_rdot")
DAMPING = ("X_u", "Y_v", "Z_w", "M_q", "N_r", "X_uu", "Y_vv", "Z_ww", "M_qq", "N_rr")

#: The parameters a body of revolution ties together (sway and heave, pitch and yaw): with a
#: symmetric hull the second of each pair takes the first's factor. Drawn apart, the sway and
#: heave added masses differ, and the Munk moment (m33 - m22) v w drives the undamped roll.
SYMMETRIC_PAIRS = (("I_y", "I_z"), ("Y_vdot", "Z_wdot"), ("M_qdot", "N_rdot"))

#: The metrics of the percentile table: (column, label, unit, scale to the unit).
METRICS = (
    ("final_error_m", "final |e|", "mm", 1e3),
    ("max_error_after_100s_m", "max |e|, t >= 100 s", "mm", 1e3),
    ("rms_error_after_100s_m", "rms |e|, t >= 100 s", "mm", 1e3),
    ("settle_time_10cm_s", "settled below 10 cm at", "s", 1.0),
    ("settle_time_1cm_s", "settled below 1 cm at", "s", 1.0),
    ("peak_abs_tau.X", "peak |X|", "N", 1.0),
)

#: What a mission's percentile table adds (its system's reference flies a waypoint table).
MISSION_METRICS = (
    ("mission.legs.max_error_after_100s_m", "max |e| on the legs, t >= 100 s", "mm", 1e3),
    ("mission.turns.max_error_after_100s_m", "max |e| in the turns, t >= 100 s", "mm", 1e3),
    ("mission.last_waypoint_error_m", "|e| at the last waypoint", "mm", 1e3),
)

#: Metrics where a missing value means "never" (+inf), not "unknown".
NEVER_METRICS = ("settle_time_10cm_s", "settle_time_1cm_s")

PERCENTILES = (5, 25, 50, 75, 95)


@dataclass(frozen=True)
class Uncertainty:
    position_spread_m: float = 2.0
    heading_spread_deg: float = 10.0
    parameter_spread: float = 0.1
    damping_spread: float | None = None  # None: parameter_spread
    added_mass_spread: float | None = None  # None: parameter_spread
    symmetric_hull: bool = True  # the pairs of SYMMETRIC_PAIRS share a factor

    def __post_init__(self) -> None:
        for name in ("position_spread_m", "heading_spread_deg", "parameter_spread", "damping_spread",
                     "added_mass_spread"):
            value = getattr(self, name)
            if value is None and name in ("damping_spread", "added_mass_spread"):
                continue
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise CosimError(f"{name.replace('_', ' ')}: expected a finite number >= 0, got {value!r}")
            if name in ("parameter_spread", "damping_spread", "added_mass_spread") and value >= 1:
                raise CosimError(f"{name.replace('_', ' ')} {value!r}: expected below 1 (a factor of "
                                 f"1 - spread must stay positive)")

    def spread_of(self, parameter: str) -> float:
        """The relative half-width of the factor of the plant parameter ``parameter``."""
        if parameter in DAMPING and self.damping_spread is not None:
            return self.damping_spread
        if parameter in ADDED_MASSES and self.added_mass_spread is not None:
            return self.added_mass_spread
        return self.parameter_spread

    def describe(self) -> str:
        spreads = {"damping": self.spread_of("X_u"), "added masses": self.spread_of("X_udot"),
                   "mass and inertias": self.parameter_spread}
        if len(set(spreads.values())) == 1:
            text = f"plant parameters ±{100 * self.parameter_spread:g} %"
        else:
            text = ", ".join(f"{what} ±{100 * v:g} %" for what, v in spreads.items())
        hull = ("symmetric hull (Y_vdot = Z_wdot, M_qdot = N_rdot, I_y = I_z drawn as pairs)" if self.symmetric_hull
                else "every parameter drawn apart")
        return f"{text}, {hull}"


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
        factors = dict(zip(UNCERTAIN_PARAMETERS, (float(u) for u in row[len(POSE):])))
        if uncertainty.symmetric_hull:
            for first, second in SYMMETRIC_PAIRS:
                factors[second] = factors[first]
        for parameter, name in zip(UNCERTAIN_PARAMETERS, parameters):
            half_width = uncertainty.spread_of(parameter)
            if half_width > 0:
                values[name] = nominal[name] * (1.0 + half_width * factors[parameter])
        cases.append(Case(values, labels={SAMPLE: k}))
    return cases


def _values(rows: Sequence[Mapping[str, Any]], metric: str) -> np.ndarray:
    """The metric over the successful cases; "never" as +inf for the settle times."""
    never = metric in NEVER_METRICS
    out = [r.get(metric) for r in rows]
    return np.array([math.inf if (v is None and never) else v for v in out if v is not None or never], dtype=float)


def percentile_table(rows: Sequence[Mapping[str, Any]], metrics: Sequence[tuple[str, str, str, float]] = METRICS,
                     ) -> list[dict[str, Any]]:
    """One row per metric of ``metrics``: cases, never (settle times), min, the :data:`PERCENTILES`,
    max, mean, in the metric's unit (None where undefined)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    table = []
    for metric, label, unit, scale in metrics:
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
    out = _aligned(header, lines)
    if failed:
        out.append(f"{failed} failed case{'s' if failed != 1 else ''} left out (see the error column of cases.parquet)")
    return "\n".join(out)


def _aligned(header: Sequence[str], lines: Sequence[Sequence[str]]) -> list[str]:
    """Columns padded to their widest cell: the first left-aligned, the others right-aligned."""
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(header)]
    out = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(header, widths))),
           "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(line, widths))) for line in lines]
    return out


def settings_table(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                   metrics: Sequence[tuple[str, str, str, float]] = METRICS) -> list[dict[str, Any]]:
    """:func:`percentile_table` of ``metrics`` over each controller setting's cases, each row with
    its setting in :data:`~cosim.studies.controllers.CONTROLLER`, the settings in the given order."""
    return [{CONTROLLER: c, **row} for c in controllers
            for row in percentile_table([r for r in rows if r.get(CONTROLLER) == c], metrics)]


#: The metrics the side-by-side block compares, and the statistics it shows of each.
SIDE_BY_SIDE = ("max_error_after_100s_m", "final_error_m", "settle_time_1cm_s")
SIDE_BY_SIDE_STATISTICS = ("p50", "p95", "max")


def format_settings(table: Sequence[Mapping[str, Any]], controllers: Sequence[str], failed: int) -> str:
    """The settings side by side (median, 95th percentile and worst of the main metrics), then
    each setting's whole percentile table."""
    by = {(r[CONTROLLER], r["metric"]): r for r in table}
    header = ["metric", "unit"] + [f"{c}: {k}" for c in controllers for k in SIDE_BY_SIDE_STATISTICS]
    lines = []
    for metric in SIDE_BY_SIDE:
        first = by[(controllers[0], metric)]
        lines.append([first["label"], first["unit"]]
                     + [_number(by[(c, metric)][k]) for c in controllers for k in SIDE_BY_SIDE_STATISTICS])
    out = ["side by side:", *_aligned(header, lines)]
    for c in controllers:
        out += ["", f"controller {c}:", format_table([r for r in table if r[CONTROLLER] == c], 0)]
    if failed:
        out.append(f"{failed} failed case{'s' if failed != 1 else ''} left out (see the error column of cases.parquet)")
    return "\n".join(out)


def write_table(table: Sequence[Mapping[str, Any]], path: Path) -> Path:
    columns = ["metric", "unit", "cases", "never", "min", *(f"p{p}" for p in PERCENTILES), "max", "mean"]
    if table and CONTROLLER in table[0]:
        columns.insert(0, CONTROLLER)

    def write(handle) -> None:
        text = io.StringIO(newline="")
        writer = csv.writer(text)
        writer.writerow(columns)
        for r in table:
            writer.writerow(["" if r[c] is None else ("inf" if isinstance(r[c], float) and math.isinf(r[c])
                                                       else r[c]) for c in columns])
        handle.write(text.getvalue().encode())

    return atomic_write(path, write)


def _ecdf(axis, values: np.ndarray, label: str, total: int, unit: str, **style) -> None:
    """Draw the empirical distribution of ``values`` (+inf: never) as a share of ``total`` cases."""
    finite = np.sort(values[np.isfinite(values)])
    if not finite.size:
        axis.plot([], [], label=f"{label}: never ({total - finite.size} of {total})", **style)
        return
    share = np.arange(1, finite.size + 1) / total
    never = values.size - finite.size
    suffix = f", {never} of {total} never" if never else ""
    axis.step(np.concatenate([[finite[0]], finite]), np.concatenate([[0.0], share]), where="post",
              label=f"{label} (median {_number(float(np.percentile(values, 50, method='inverted_cdf')))} {unit}{suffix})",
              **style)


#: A range of errors (largest / smallest) beyond which the error panel's axis is logarithmic.
LOG_AXIS_RATIO = 30.0


def montecarlo_figure(rows: Sequence[Mapping[str, Any]], path: Path, *, title: str,
                      controllers: Sequence[str] | None = None) -> Path:
    """Two panels: the distribution functions of the errors [mm] and of the settle times [s],
    of each controller setting (one colour each; all rows as one setting if ``controllers`` is None)."""
    from cosim.spiral.figures import save_figure, styled_figure  # matplotlib

    ok = [r for r in rows if r.get("status") == "ok"]
    groups = {None: ok} if controllers is None else {c: [r for r in ok if r.get(CONTROLLER) == c] for c in controllers}
    errors = [v for r in ok for v in (r.get("final_error_m"), r.get("max_error_after_100s_m")) if v]
    with styled_figure(10.5, 4.6) as figure:
        left, right = figure.subplots(1, 2)
        for index, (c, group) in enumerate(groups.items()):
            prefix = "" if c is None else f"{c}: "
            for metric, label, line in (("final_error_m", "|e| at the stop time", ":"),
                                        ("max_error_after_100s_m", "max |e|, t >= 100 s", "-")):
                _ecdf(left, _values(group, metric) * 1e3, prefix + label, len(group), "mm", color=f"C{index}",
                      linestyle=line)
            for metric, label, line in (("settle_time_10cm_s", "|e| < 10 cm from", ":"),
                                        ("settle_time_1cm_s", "|e| < 1 cm from", "-")):
                _ecdf(right, _values(group, metric), prefix + label, len(group), "s", color=f"C{index}",
                      linestyle=line)
        if errors and max(errors) / min(errors) > LOG_AXIS_RATIO:
            left.set_xscale("log")
        left.set_xlabel("position error [mm]")
        left.set_ylabel("share of cases [-]")
        left.set_title("error distribution")
        left.legend(loc="lower right", fontsize=7)
        right.set_xlabel("settle time [s]")
        right.set_ylabel("share of cases [-]")
        right.set_title("settle-time distribution")
        right.legend(loc="lower right", fontsize=7)
        for axis in (left, right):
            axis.set_ylim(0.0, 1.02)
        figure.suptitle(wrapped_title(title), fontsize=8)
        return save_figure(figure, path)


def run_montecarlo(system_path: Path, folder: Path, *, samples: int, seed: int = 0,
                   uncertainty: Uncertainty = Uncertainty(), step: float = DEFAULT_STEP,
                   stop_time: float = DEFAULT_STOP_TIME, algorithm: str = "gauss-seidel",
                   controllers: Sequence[str] = DEFAULT_CONTROLLERS, workers: int | None = None,
                   scheduler: str | None = None, executor: str | None = None, progress: bool = True,
                   plot: bool = True) -> Study:
    """Run the study into ``folder`` (a sweep folder, rerunnable) and write its table and figure."""
    controllers = parse_controllers(controllers)
    wanted = [name for name, _ in POSE] + [f"plant.{p}" for p in UNCERTAIN_PARAMETERS]
    system, kinds = study_system(system_path, "Monte Carlo", stop_time=stop_time, steps=[step],
                                 needs=[*wanted, ESTIMATION, INTEGRAL])
    cases = with_controllers(montecarlo_cases(nominal_values(system, wanted), samples, seed, uncertainty), controllers)
    package = SystemPackage.from_path(system_path)
    settings = SweepSettings(package.digest, stop_time, step, algorithm)
    names = list(dict.fromkeys(n for c in cases for n in c.values))
    mission = is_mission(system)
    report = run_sweep(package, cases, settings, Path(folder), kinds={n: kind_of(n, kinds) for n in names},
                       workers=workers, scheduler=scheduler, executor=executor, progress=progress,
                       background=preload_figures if plot else None,
                       metrics=mission_metric_columns() if mission else ())
    table = settings_table(report.rows, controllers, METRICS + MISSION_METRICS if mission else METRICS)
    failed = sum(r.get("status") != "ok" for r in report.rows)
    done = sum(r.get("status") == "ok" for r in report.rows)
    heading = (f"Monte Carlo: {samples} samples (seed {seed}) x {len(controllers)} controller settings, {done} cases "
               f"finished; start ±{uncertainty.position_spread_m:g} m and ±{uncertainty.heading_spread_deg:g}°, "
               f"{uncertainty.describe()}; h = {step:g} s, {algorithm}\n{describe(controllers)}")
    text = heading + "\n" + format_settings(table, controllers, failed)
    table_path = write_table(table, Path(folder) / STUDY_TABLE)
    figure = (montecarlo_figure(report.rows, Path(folder) / STUDY_FIGURE, title=heading, controllers=controllers)
              if plot else None)
    return Study.written(report, table, text, table_path, figure)

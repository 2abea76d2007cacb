"""The insensitivity study: off-diagonal plant couplings against a diagonal controller model.

The couplings (``docs/model.md``, "Couplings for the insensitivity study") are scaled by s in
the plant while the controller's model stays diagonal; every scale runs as the continuous-time
run (the bias of the ignored couplings) and as a co-simulation (which adds the sampled-data
bias), once with each controller setting (:mod:`cosim.studies.controllers`: the default
controller's integral action removes most of the coupling bias, the paper's law keeps it). The
table's ``predicted_cosim_max_error_m`` and ``superposition_residual_m`` check that
the two error vectors add (``docs/sweeps.md``, "The insensitivity study").
"""

from __future__ import annotations

import csv
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from auv_model.parameters import COUPLINGS

from cosim.engine.results import read_csv
from cosim.errors import CosimError
from cosim.files import AtomicFile
from cosim.spiral.summary import POSITION_COLUMNS, REFERENCE_COLUMNS, TRANSIENT_END_S, position_error
from cosim.studies.cases import CONTINUOUS, Case, SweepSettings, kind_of
from cosim.studies.controllers import (
    CONTROLLER, DEFAULT_CONTROLLERS, ESTIMATION, INTEGRAL, describe, parse_controllers, sampling_compensation,
    with_controllers,
)
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME
from cosim.studies.report import wrapped_title
from cosim.studies.sweep import Study, SystemPackage, run_sweep, study_system

STUDY_TABLE = "insensitivity.csv"
STUDY_FIGURE = "insensitivity.png"
SCALE = "coupling_scale"

#: The study table's columns, in order (errors in m, over t >= 100 s).
COLUMNS = (
    CONTROLLER,  # the controller setting (cosim.studies.controllers)
    SCALE,
    "reference_max_error_m",  # the coupling bias: continuous-time loop
    "reference_final_error_m",
    "cosim_max_error_m",
    "cosim_final_error_m",
    "sampled_data_bias_m",  # the co-simulation at scale 0
    "sum_of_biases_m",  # sampled_data_bias_m + reference_max_error_m
    "predicted_cosim_max_error_m",  # vector superposition, see the module doc
    "superposition_residual_m",
)


def coupling_bindings(scale: float, component: str = "plant") -> dict[str, float]:
    """The off-diagonal couplings times ``scale`` as ``component.<name>`` bindings."""
    return {f"{component}.{name}": float(value) * scale for name, value in COUPLINGS.items()}


def insensitivity_cases(scales: Sequence[float], controllers: Sequence[str] = DEFAULT_CONTROLLERS) -> list[Case]:
    """For each scale, the reference case and the co-simulation case (labelled with the scale),
    each with every controller setting."""
    cases = []
    for s in scales:
        values = coupling_bindings(s)
        cases.append(Case(values, algorithm=CONTINUOUS, labels={SCALE: float(s)}))
        cases.append(Case(values, labels={SCALE: float(s)}))
    return with_controllers(cases, controllers)


def _error_vectors(folder: Path, case_id: str) -> tuple[np.ndarray, np.ndarray]:
    result = read_csv(folder / "results" / case_id / "results.csv", columns=POSITION_COLUMNS + REFERENCE_COLUMNS)
    return result["time"], position_error(result)


def insensitivity_table(report, scales: Sequence[float],
                        controllers: Sequence[str] = DEFAULT_CONTROLLERS) -> list[dict[str, float | str | None]]:
    """The study table from the cases of ``report`` (their results.csv are read for the
    superposition check): for each controller setting, a row per scale."""
    return [row for c in controllers
            for row in _setting_table(report, [r for r in report.rows if r.get(CONTROLLER) == c], scales, c)]


def _setting_table(report, rows, scales: Sequence[float], controller: str) -> list[dict[str, float | str | None]]:
    by = {(r[SCALE], r["algorithm"]): r for r in rows if r.get("status") == "ok"}
    cosim_algorithms = {a for (_, a) in by if a != CONTINUOUS}
    algorithm = next(iter(cosim_algorithms), None)
    base_ref, base_cosim = by.get((0.0, CONTINUOUS)), by.get((0.0, algorithm))
    vectors = {}

    def errors(row):
        if row["case_id"] not in vectors:
            vectors[row["case_id"]] = _error_vectors(report.folder, row["case_id"])
        return vectors[row["case_id"]]

    table = []
    for s in scales:
        ref, cosim = by.get((float(s), CONTINUOUS)), by.get((float(s), algorithm))
        row: dict[str, float | str | None] = dict.fromkeys(COLUMNS)
        row[CONTROLLER] = controller
        row[SCALE] = float(s)
        if ref:
            row["reference_max_error_m"] = ref["max_error_after_100s_m"]
            row["reference_final_error_m"] = ref["final_error_m"]
        if cosim:
            row["cosim_max_error_m"] = cosim["max_error_after_100s_m"]
            row["cosim_final_error_m"] = cosim["final_error_m"]
        if base_cosim:
            row["sampled_data_bias_m"] = base_cosim["max_error_after_100s_m"]
            if ref and ref["max_error_after_100s_m"] is not None and row["sampled_data_bias_m"] is not None:
                row["sum_of_biases_m"] = row["sampled_data_bias_m"] + ref["max_error_after_100s_m"]
        if ref and cosim and base_ref and base_cosim:
            t, e_c = errors(cosim)
            t_r, e_r = errors(ref)
            t0, e_c0 = errors(base_cosim)
            t_r0, e_r0 = errors(base_ref)
            if not (len(t) == len(t_r) == len(t0) == len(t_r0) and np.allclose(t, t_r, atol=1e-6)):
                raise CosimError("the reference and co-simulation results are on different time grids")
            steady = t >= TRANSIENT_END_S - 1e-9
            coupling = e_r - e_r0
            row["predicted_cosim_max_error_m"] = float(np.linalg.norm((e_c0 + coupling)[steady], axis=1).max())
            row["superposition_residual_m"] = float(np.linalg.norm((e_c - e_c0 - coupling)[steady], axis=1).max())
        table.append(row)
    return table


def format_table(rows: Sequence[dict[str, float | str | None]]) -> str:
    """One block per controller setting, a line per scale."""
    settings = list(dict.fromkeys(r[CONTROLLER] for r in rows))
    blocks = []
    for c in settings:
        blocks += [f"controller {c}:", _format_rows([r for r in rows if r[CONTROLLER] == c])]
    return "\n".join(blocks)


def _format_rows(rows: Sequence[dict[str, float | str | None]]) -> str:
    header = ("scale", "reference max |e|", "co-sim max |e|", "sampled-data bias", "sum of the maxima",
              "predicted (vectors)", "residual")
    keys = (SCALE, "reference_max_error_m", "cosim_max_error_m", "sampled_data_bias_m", "sum_of_biases_m",
            "predicted_cosim_max_error_m", "superposition_residual_m")

    def mm(value, key):
        if value is None:
            return "-"
        return f"{value:g}" if key == SCALE else f"{value * 1e3:.3f} mm"

    lines = [[mm(r[k], k) for k in keys] for r in rows]
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(header)]
    out = ["  ".join(h.rjust(w) for h, w in zip(header, widths)), "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(line, widths)) for line in lines]
    return "\n".join(out)


def write_table(rows: Sequence[dict[str, float | None]], path: Path) -> Path:
    """The study's table as CSV, replaced atomically (:class:`cosim.files.AtomicFile`)."""
    with AtomicFile(path) as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        for r in rows:
            writer.writerow(["" if r[c] is None else (r[c] if isinstance(r[c], str) else repr(r[c])) for c in COLUMNS])
    return path


def _mm(value: float | None) -> float:
    """An error in mm for a figure; a missing value (None) is a gap, a zero stays a zero."""
    return np.nan if value is None else 1e3 * value


def insensitivity_figure(rows: Sequence[dict[str, float | str | None]], path: Path, step: float, *,
                         title: str = "", note: str = "") -> Path:
    """Left: the coupling bias of the continuous-time loop; right: the co-simulated error; a
    colour per controller setting (rows without one are drawn as one setting); ``note`` (what
    the residual is, :func:`residual_note`) under the panels."""
    from cosim.spiral.figures import save_figure, styled_figure  # matplotlib

    settings = list(dict.fromkeys(r.get(CONTROLLER) for r in rows))
    with styled_figure(10.5, 4.9 if note else 4.4) as figure:
        left, right = figure.subplots(1, 2)
        values = []
        for index, c in enumerate(settings):
            group = [r for r in rows if r.get(CONTROLLER) == c]
            s = [r[SCALE] for r in group]
            prefix = "" if c is None else f"{c}: "
            color = f"C{index}"
            left.plot(s, [_mm(r["reference_max_error_m"]) for r in group], marker="o", color=color,
                      label=f"{prefix}continuous-time reference")
            right.plot(s, [_mm(r["cosim_max_error_m"]) for r in group], marker="o", color=color,
                       label=f"{prefix}co-simulation, h = {step:g} s")
            right.plot(s, [_mm(r["predicted_cosim_max_error_m"]) for r in group], linestyle="--", color=color,
                       marker="+", markersize=8, label=f"{prefix}sampled-data bias + coupling bias (vectors)")
            right.plot(s, [_mm(r["sum_of_biases_m"]) for r in group], linestyle=":", color=color,
                       label=f"{prefix}sum of the maxima")
            values += [v for r in group for k in ("reference_max_error_m", "cosim_max_error_m") if (v := r.get(k))]
        left.plot([1.0, 3.0], [3.3, 4.4], linestyle="none", marker="x", markersize=8, color="black",
                  label="the paper's law, independent simulation, s = 1 and 3 (docs/control.md)")
        if values and max(values) / min(values) > 30.0:
            for axis in (left, right):
                axis.set_yscale("log")
        left.set_xlabel("coupling scale s [1] of the plant; controller model diagonal")
        left.set_ylabel("max |e| for t >= 100 s [mm]")
        left.set_title("bias of the ignored couplings")
        left.legend(loc="best", fontsize=7)
        right.set_xlabel("coupling scale s [1]")
        right.set_ylabel("max |e| for t >= 100 s [mm]")
        right.set_title("co-simulated error")
        right.legend(loc="best", fontsize=7)
        figure.suptitle("Insensitivity to off-diagonal mass and damping terms"
                        + (f"\n{wrapped_title(title)}" if title else ""), fontsize=9)
        if note:
            figure.supxlabel(wrapped_title(note, 170), fontsize=7.5, style="italic")
        return save_figure(figure, path)


def residual_note(compensation: bool | None) -> str:
    """What the superposition check can say with the controller's sampling compensation on or off."""
    if compensation is None:
        return ""
    if not compensation:
        return ("controller.compensate_sampling = false: the sampled-data bias is the law's, the same at every "
                "scale, and the residual is what the two biases leave unexplained")
    return ("controller.compensate_sampling = true: the controller predicts the vehicle over each step with its "
            "own model, which is diagonal, so the couplings make that prediction wrong and the sampled-data error "
            "changes with s; the superposition assumes the s = 0 one, and the residual is that change. The check "
            "of the two biases adding is made with the compensation off: a system binding "
            "controller.compensate_sampling = false (docs/sweeps.md)")


def run_insensitivity(system_path: Path, folder: Path, *, scales: Sequence[float] = (0, 0.5, 1, 1.5, 2, 2.5, 3),
                      step: float = DEFAULT_STEP, stop_time: float = DEFAULT_STOP_TIME,
                      controllers: Sequence[str] = DEFAULT_CONTROLLERS, workers: int | None = None,
                      scheduler: str | None = None, executor: str | None = None, progress: bool = True,
                      plot: bool = True) -> Study:
    """Run the study into ``folder`` (a sweep folder, rerunnable) and write its table and figure."""
    controllers = parse_controllers(controllers)
    scales = sorted({0.0, *(float(s) for s in scales)})
    fixed = coupling_bindings(0.0, "controller")  # the controller's model stays diagonal
    system, kinds = study_system(system_path, "insensitivity", stop_time=stop_time, steps=[step],
                                 needs=[*fixed, *coupling_bindings(1.0), ESTIMATION, INTEGRAL], steady=True)
    note = residual_note(sampling_compensation(system))
    package = SystemPackage.from_path(system_path)
    settings = SweepSettings(package.digest, stop_time, step, "gauss-seidel", fixed)
    cases = insensitivity_cases(scales, controllers)
    names = list(dict.fromkeys(n for c in cases for n in c.values))
    report = run_sweep(package, cases, settings, Path(folder), kinds={n: kind_of(n, kinds) for n in names},
                       workers=workers, scheduler=scheduler, executor=executor, keep_results=True, progress=progress)
    rows = insensitivity_table(report, scales, controllers)
    heading = f"Insensitivity study: h = {step:g} s, gauss-seidel, {stop_time:g} s\n{describe(controllers)}"
    table_path = write_table(rows, Path(folder) / STUDY_TABLE)
    figure = insensitivity_figure(rows, Path(folder) / STUDY_FIGURE, step, title=heading, note=note) if plot else None
    text = heading + "\n" + format_table(rows) + (f"\n{textwrap.fill(note, 100)}" if note else "")
    return Study.written(report, rows, text, table_path, figure)

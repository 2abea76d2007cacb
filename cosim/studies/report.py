"""The summary table and the figures of a sweep: the metrics against the varied parameters.

Axes are logarithmic where the values fit a power law's view: all positive and spanning at
least a factor of two (so final error against step is log-log, error against a radius of
20 and 30 m is not). With several varied parameters, each figure draws one line per
combination of the others (up to :data:`MAX_LINES`), else a scatter.
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cosim.engine.interfaces import variable_unit
from cosim.engine.system import split_name
from cosim.errors import one_line

# deferred, for the start-up of a sweep that draws no figure: matplotlib (and cosim.spiral.figures)


def wrapped_title(text: str, width: int = 150) -> str:
    """A study's heading as a figure's title: its lines joined with "; ", wrapped at ``width``."""
    return "\n".join(textwrap.wrap(text.replace("\n", "; "), width))


def preload_figures() -> None:
    """Import what the figures need (matplotlib) while the cases run, not after them."""
    import cosim.spiral.figures  # noqa: F401

#: Metrics drawn against each varied parameter: (column, axis label).
PLOTTED_METRICS = (
    ("final_error_m", "|e| at the stop time [m]"),
    ("max_error_after_100s_m", "max |e| for t >= 100 s [m]"),
    ("settle_time_10cm_s", "|e| < 10 cm from [s]"),
    ("peak_abs_tau.X", "peak |X| [N]"),
)

#: Metrics of the printed table when it lists every case.
TABLE_METRICS = ("final_error_m", "max_error_after_100s_m", "settle_time_10cm_s", "settle_time_1cm_s",
                 "peak_abs_tau.X")

#: Cases up to which the table lists every case; above, it gives statistics per metric.
MAX_TABLE_ROWS = 40

MAX_LINES = 8
FIGURES_DIR = "figures"


def _text(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _format(header: Sequence[str], lines: Sequence[Sequence[str]]) -> str:
    widths = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h) for i, h in enumerate(header)]
    out = ["  ".join(h.rjust(w) for h, w in zip(header, widths)), "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(line, widths)) for line in lines]
    return "\n".join(out)


#: What a mission's table adds: the max |e| on the legs and in the turns, and the last waypoint.
MISSION_TABLE_METRICS = ("mission.legs.max_error_after_100s_m", "mission.turns.max_error_after_100s_m",
                         "mission.last_waypoint_time_s")


def summary_table(rows: Sequence[Mapping[str, Any]], names: Sequence[str], *, max_rows: int = MAX_TABLE_ROWS,
                  metrics: Sequence[str] = TABLE_METRICS) -> str:
    """The sweep's results as text: every case (up to ``max_rows``) or statistics of ``metrics``,
    then the failed cases with their messages."""
    ok = [r for r in rows if r.get("status") == "ok"]
    failed = [r for r in rows if r.get("status") != "ok"]
    parts = [f"{len(rows)} cases: {len(ok)} ok, {len(failed)} failed"]
    if rows and len(rows) <= max_rows:
        header = [*names, "status", *metrics]
        parts.append(_format(header, [[_text(r.get(c)) for c in header] for r in rows]))
    elif ok:
        header = ["metric", "cases", "min", "median", "max"]
        lines = []
        for metric in metrics:
            values = sorted(r[metric] for r in ok if isinstance(r.get(metric), (int, float)))
            if values:
                lines.append([metric, str(len(values)), _text(values[0]), _text(values[len(values) // 2]),
                              _text(values[-1])])
        parts.append(_format(header, lines))
    if failed:
        parts.append("failed cases:")
        for r in failed[:10]:
            what = ", ".join(f"{n}={_text(r.get(n))}" for n in names)
            message = one_line(r.get("error") or "")
            parts.append(f"  {r['case_id']} ({what}): {message}")
        if len(failed) > 10:
            parts.append(f"  ... and {len(failed) - 10} more (see the error column of cases.parquet)")
    return "\n".join(parts)


def log_fits(values: Sequence[Any]) -> bool:
    """True if ``values`` are all positive finite numbers spanning a factor of 2 or more."""
    numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if not numbers or len(numbers) != len(values) or not all(math.isfinite(v) and v > 0 for v in numbers):
        return False
    return max(numbers) / min(numbers) >= 2.0


def _log_axis(axis, set_scale) -> None:
    """A log scale with plain numbers; of the minor ticks only 2 and 5 times a power of ten are
    labelled (all nine crowd into each other)."""
    from matplotlib.ticker import FuncFormatter

    set_scale("log")
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))

    def minor(v: float, _) -> str:
        mantissa = v / 10.0 ** math.floor(math.log10(v) + 1e-9)
        return f"{v:g}" if round(mantissa, 6) in (2.0, 5.0) else ""

    axis.set_minor_formatter(FuncFormatter(minor))


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _file_name(name: str) -> str:
    return "metrics_vs_" + re.sub(r"[^A-Za-z0-9_.-]+", "_", name) + ".png"


def parameter_units(system, names: Sequence[str]) -> dict[str, str]:
    """{name: unit} of the varied ``names`` that are ``component.variable`` parameters of
    ``system`` with a declared unit (from the FMUs' model descriptions); ``step`` is in s."""
    interfaces, _ = system.load_interfaces()
    units = {"step": "s"}
    for name in names:
        try:
            component, variable = split_name(name)
        except ValueError:
            continue
        found = interfaces.get(component)
        unit = variable_unit(found.variables[variable]) if found and variable in found.variables else None
        if unit:
            units[name] = unit
    return units


def axis_label(name: str, units: Mapping[str, str]) -> str:
    """``reference.radius [m]``; a name without a known unit is shown alone."""
    unit = units.get(name)
    return f"{name} [{unit.replace('.', ' ')}]" if unit else name


def _has_value(row: Mapping[str, Any], metric: str) -> bool:
    value = row.get(metric)
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def sweep_figures(rows: Sequence[Mapping[str, Any]], names: Sequence[str], folder: Path,
                  units: Mapping[str, str] | None = None) -> list[Path]:
    """One figure per numeric varied parameter, ``figures/metrics_vs_<name>.png``: the
    metrics of :data:`PLOTTED_METRICS` of the successful cases against it.

    ``units`` ({name: unit}, see :func:`parameter_units`; ``step`` is always in s) labels the
    horizontal axes. A metric that no successful case has (the error after 100 s of runs
    shorter than 100 s, a settle time never reached) gets no panel; a parameter with no
    metric to draw gets no figure.
    """
    from cosim.spiral.figures import save_figure, styled_figure  # matplotlib

    units = {"step": "s", **(units or {})}
    ok = [r for r in rows if r.get("status") == "ok"]
    written = []
    for name in names:
        xs = [r.get(name) for r in ok]
        if len(set(xs)) < 2 or not _numeric(xs):
            continue
        metrics = [(metric, label) for metric, label in PLOTTED_METRICS if any(_has_value(r, metric) for r in ok)]
        if not metrics:
            continue
        others = [n for n in names if n != name]
        groups: dict[tuple, list[Mapping[str, Any]]] = {}
        for r in ok:
            groups.setdefault(tuple(r.get(n) for n in others), []).append(r)
        as_lines = len(groups) <= MAX_LINES and all(len(g) >= 2 for g in groups.values())
        labelled = len(groups) <= MAX_LINES
        n_rows, n_cols = (2, 2) if len(metrics) == 4 else (1, len(metrics))
        with styled_figure(10.0 if n_cols > 1 else 6.0, 7.0 if n_rows == 2 else 4.0) as figure:
            axes = [figure.add_subplot(n_rows, n_cols, i + 1) for i in range(len(metrics))]
            for ax, (metric, label) in zip(axes, metrics):
                drawn = []
                for index, (key, group) in enumerate(groups.items()):
                    points = sorted((r[name], r[metric]) for r in group if _has_value(r, metric))
                    if not points:
                        continue
                    x, y = zip(*points)
                    drawn += y
                    if others and labelled:
                        legend = ", ".join(f"{n} = {_text(v)}{' ' + units[n].replace('.', ' ') if n in units else ''}"
                                           for n, v in zip(others, key))
                    elif not others:
                        legend = "successful cases"
                    else:  # too many combinations to name: one entry for all points
                        legend = "successful cases (all combinations)" if index == 0 else None
                    if as_lines:
                        ax.plot(x, y, marker="o", markersize=4, label=legend)
                    else:
                        ax.scatter(x, y, s=12, label=legend)
                if log_fits(xs):
                    _log_axis(ax.xaxis, ax.set_xscale)
                if drawn and log_fits(drawn):
                    _log_axis(ax.yaxis, ax.set_yscale)
                ax.set_xlabel(axis_label(name, units))
                ax.set_ylabel(label)
            axes[0].legend(loc="best", title="each marker: one case", title_fontsize=7.5)
            figure.suptitle(f"Sweep: metrics against {name} ({len(ok)} successful cases)", fontsize=11)
            folder.joinpath(FIGURES_DIR).mkdir(parents=True, exist_ok=True)
            written.append(save_figure(figure, folder / FIGURES_DIR / _file_name(name)))
    return written

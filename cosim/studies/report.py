"""The summary table and the figures of a sweep: the metrics against the varied parameters.

Axes are logarithmic only where the values span more than :data:`LOG_RATIO` (all positive):
final error against a step of 0.01 to 0.5 s is log-log, errors of 0.19 to 0.39 m are not. With
several varied parameters, each figure draws one line per combination of the others (up to
:data:`MAX_LINES`, each with its own marker and line style so that lines on top of each other
stay visible); random samples, where no two cases share the other values, are one set of
points, coloured by the other parameter when there is one. A metric that no case has gets no
panel, and the figure says why. A settle time is a multiple of the step: its panel never spans
less than the largest step of its cases.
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


def _cell(row: Mapping[str, Any], column: str) -> str:
    """A table cell: a missing metric of a successful case says why, as ``run`` does: a settle
    time never reached is "never", a metric after 100 s of a shorter run "n/a"."""
    value = row.get(column)
    if value is None and row.get("status") == "ok":
        if column.startswith("settle_time"):
            return "never"
        if "after_100s" in column:
            return "n/a"
    return _text(value)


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
        parts.append(_format(header, [[_cell(r, c) for c in header] for r in rows]))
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


#: A log axis only for values whose largest is more than this many times the smallest: below,
#: a log axis shows one or two tick labels over the whole range.
LOG_RATIO = 20.0


def log_fits(values: Sequence[Any]) -> bool:
    """True if ``values`` are all positive finite numbers, the largest more than
    :data:`LOG_RATIO` times the smallest."""
    numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if not numbers or len(numbers) != len(values) or not all(math.isfinite(v) and v > 0 for v in numbers):
        return False
    return max(numbers) / min(numbers) > LOG_RATIO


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


#: Why a metric may have no value in any successful case, for the figure's note.
ABSENT_BECAUSE = {
    "max_error_after_100s_m": "every run is shorter than 100 s",
    "settle_time_10cm_s": "no case stays below 10 cm (settled: never)",
}

#: Markers and line styles of the lines of a figure, in turn: lines on top of each other stay visible.
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
LINESTYLES = ("-", "--", "-.", ":")


def _step_of(row: Mapping[str, Any]) -> float | None:
    step = row.get("step_s", row.get("step"))
    return float(step) if isinstance(step, (int, float)) and not isinstance(step, bool) and step > 0 else None


def _at_least_the_step(ax, values: Sequence[float], steps: Sequence[float]) -> None:
    """A settle-time axis spanning at least the largest step of its cases (settle times are
    multiples of the step: a narrower view shows the rounding as a trend)."""
    if not steps or not values:
        return
    resolution = max(steps)
    low, high = min(values), max(values)
    if high - low < 2.0 * resolution:
        middle = 0.5 * (low + high)
        ax.set_ylim(middle - 1.5 * resolution, middle + 1.5 * resolution)
    ax.ticklabel_format(axis="y", useOffset=False)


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
                  units: Mapping[str, str] | None = None, subtitle: str | None = None) -> list[Path]:
    """One figure per numeric varied parameter, ``figures/metrics_vs_<name>.png``: the
    metrics of :data:`PLOTTED_METRICS` of the successful cases against it.

    ``units`` ({name: unit}, see :func:`parameter_units`; ``step`` is always in s) labels the
    horizontal axes; ``subtitle`` (what the cases ran with) goes under the title. A metric that
    no successful case has (the error after 100 s of runs shorter than 100 s, a settle time
    never reached) gets no panel, and a note at the bottom of the figure says so; a parameter
    with no metric to draw gets no figure.
    """
    from cosim.spiral.figures import fixed_layout, new_figure, save_figure, STYLE  # matplotlib
    import matplotlib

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
        absent = [(label.rsplit(" [", 1)[0], ABSENT_BECAUSE.get(metric, "no case has a value"))
                  for metric, label in PLOTTED_METRICS if (metric, label) not in metrics]
        others = [n for n in names if n != name]
        groups: dict[tuple, list[Mapping[str, Any]]] = {}
        for r in ok:
            groups.setdefault(tuple(r.get(n) for n in others), []).append(r)
        as_lines = len(groups) <= MAX_LINES and all(len(g) >= 2 for g in groups.values())
        # random samples: no two cases share the other values, one set of points
        colour_by = others[0] if not as_lines and len(others) == 1 and _numeric([r.get(others[0]) for r in ok]) \
            else None
        n_rows, n_cols = (2, 2) if len(metrics) == 4 else (1, len(metrics))
        with matplotlib.rc_context(STYLE):
            figure = new_figure(10.0 if n_cols > 1 else 6.0, 7.0 if n_rows == 2 else 4.0, layout=None)
            axes = [figure.add_subplot(n_rows, n_cols, i + 1) for i in range(len(metrics))]
            title = f"Sweep: metrics against {name} ({len(ok)} successful cases)"
            if subtitle:
                title += "\n" + wrapped_title(subtitle, 120)
            lines = title.count("\n") + 1
            figure.suptitle(title, fontsize=11 if lines == 1 else 9.5, y=1.0 - 0.1 / figure.get_size_inches()[1],
                            va="top")
            note = "; ".join(f"no panel for {what}: {why}" for what, why in absent)
            if note:
                figure.text(0.5, 0.012, note, ha="center", va="bottom", fontsize=7.5, style="italic")
            # the margins first: a colour bar takes its room from its axes as they are placed
            fixed_layout(figure, title_lines=lines, axes_title_lines=0, bottom=0.75 if note else 0.55,
                         right=0.6 if colour_by else 0.25, hspace=0.55, wspace=1.25 if colour_by else 0.8)
            for ax, (metric, label) in zip(axes, metrics):
                drawn = []
                if as_lines:
                    for index, (key, group) in enumerate(groups.items()):
                        points = sorted((r[name], r[metric]) for r in group if _has_value(r, metric))
                        if not points:
                            continue
                        x, y = zip(*points)
                        drawn += y
                        legend = "successful cases" if not others else ", ".join(
                            f"{n} = {_text(v)}{' ' + units[n].replace('.', ' ') if n in units else ''}"
                            for n, v in zip(others, key))
                        ax.plot(x, y, marker=MARKERS[index % len(MARKERS)],
                                linestyle=LINESTYLES[index % len(LINESTYLES)],
                                markersize=max(3.0, 7.5 - 0.6 * index), markerfacecolor="none" if index % 2 else None,
                                label=legend, zorder=3 + index)
                else:
                    cases = [r for r in ok if _has_value(r, metric)]
                    x, y = [r[name] for r in cases], [r[metric] for r in cases]
                    drawn += y
                    if colour_by is not None:
                        points = ax.scatter(x, y, s=16, c=[r[colour_by] for r in cases], cmap="viridis",
                                            label="successful cases")
                        bar = figure.colorbar(points, ax=ax, pad=0.03)
                        bar.set_label(f"colour: {axis_label(colour_by, units)}", fontsize=7.5)
                    else:
                        ax.scatter(x, y, s=14, label="successful cases" + (" (all combinations)" if others else ""))
                if log_fits(xs):
                    _log_axis(ax.xaxis, ax.set_xscale)
                if drawn and log_fits(drawn):
                    _log_axis(ax.yaxis, ax.set_yscale)
                elif metric.startswith("settle_time"):
                    _at_least_the_step(ax, drawn, [s for s in map(_step_of, ok) if s is not None])
                else:
                    ax.ticklabel_format(axis="y", useOffset=False)
                ax.set_xlabel(axis_label(name, units))
                ax.set_ylabel(label)
            _legend_once(axes[0])
            folder.joinpath(FIGURES_DIR).mkdir(parents=True, exist_ok=True)
            written.append(save_figure(figure, folder / FIGURES_DIR / _file_name(name)))
    return written


def _legend_once(ax) -> None:
    """The legend of ``ax`` with every label once, saying what a marker is."""
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    ax.legend(list(unique.values()), list(unique.keys()), loc="best", title="each marker: one case",
              title_fontsize=7.5)

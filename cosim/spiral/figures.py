"""Report figures of a tracking run: trajectory, position error and control forces.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas attached
directly, without pyplot, so they never open a window, need no display and leave the backend
of an interactive session alone.

Axes follow NED: x north, y east, z down. The 3-D view puts east to the right and north into
the page with z increasing downwards, so the picture is not mirrored and a descent goes down.

A mission's run (its result has the reference's ``mission.segment`` column) gets a trajectory
figure of its own, a plan view and a depth profile with the waypoints marked
(:func:`mission_trajectory_figure`), and its error figure shades the turns.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import LogFormatter

from fmu_src.interface import SEGMENT_CODES, UNITS

from cosim.engine.results import TIME, ResultsError, require_columns
from cosim.files import atomic_path
from cosim.spiral.summary import CURRENT_COLUMNS, ESTIMATE_COLUMNS, FIGURE_FILES, ROLL_COLUMN
from cosim.spiral.summary import (
    POSITION_COLUMNS,
    REFERENCE_COLUMNS,
    SEGMENT_COLUMN,
    SETTLE_THRESHOLDS_M,
    TAU_COLUMNS,
    TRACKING_COLUMNS,
    TRANSIENT_END_S,
    error_norm,
    has_segments,
    position_error,
    settle_time,
)


DPI = 150

VEHICLE_COLOR = "#1f5fa8"
REFERENCE_COLOR = "#555555"
COMPONENT_COLORS = ("#1f5fa8", "#d1495b", "#2a9d4b")  # x, y, z
THRESHOLD_COLOR = "#8c6d1f"
CURRENT_COLOR = "#2a9d8f"  # the water's velocity
ESTIMATE_COLOR = "#e76f51"  # the controller's estimate of it


#: The current's field in the plan view: arrows on a CURRENT_GRID x CURRENT_GRID grid, the
#: longest one this share of the plan view's span.
CURRENT_GRID = 4
CURRENT_ARROW_SPAN = 0.12
TURN_COLOR = "#f2c57c"  # a mission's turns, shaded
AFTER_COLOR = "#d9d9d9"  # past a mission's last waypoint, shaded
WAYPOINT_COLOR = "#b5651d"

#: The matplotlib settings of every figure of the project (the studies' too).
STYLE = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.4,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.framealpha": 0.9,
    "savefig.dpi": DPI,
    # axes titles at a fixed height: matplotlib otherwise measures every axis's tick labels at
    # each draw to move the title clear of top ticks, which no figure of the project has
    "axes.titley": 1.0,
}

#: Height of a line of the figure's title (11 pt) and of an axes title (10 pt), in inches.
SUPTITLE_LINE_IN = 0.19
AXES_TITLE_IN = 0.27


def _unit(name: str) -> str:
    """Display unit of a port: 'N.m' is written 'N m'."""
    return UNITS[name].replace(".", " ")


def new_figure(width_in: float, height_in: float, *, layout: str | None = "constrained") -> Figure:
    """A figure of the project's resolution, drawn without a GUI backend; ``layout=None`` for a
    fixed layout (:func:`fixed_layout`), which costs nothing to draw where matplotlib's
    constrained layout measures every text of every axes."""
    figure = Figure(figsize=(width_in, height_in), dpi=DPI, layout=layout)
    FigureCanvasAgg(figure)
    return figure


def fixed_layout(figure: Figure, *, title_lines: int = 0, axes_title_lines: int = 1, left: float = 0.8,
                 right: float = 0.25, bottom: float = 0.55, hspace: float = 0.35, wspace: float = 0.75) -> None:
    """Place the axes of a figure of :func:`new_figure` ``(..., layout=None)`` by margins in
    inches: ``left``, ``right`` and ``bottom`` to the figure's edges, room above the top row for
    ``title_lines`` lines of the figure's title and ``axes_title_lines`` of an axes title, and
    ``hspace`` / ``wspace`` inches between rows / columns (besides a one-line axes title over each
    row below the first). Margins are the same for every run, whatever its numbers: drawing does
    no layout."""
    width, height = figure.get_size_inches()
    axes_title = AXES_TITLE_IN if axes_title_lines else 0.0
    top = 0.12 + SUPTITLE_LINE_IN * title_lines + AXES_TITLE_IN * max(axes_title_lines, 0) + 0.04
    gridspecs = {ax.get_subplotspec().get_gridspec() for ax in figure.axes if ax.get_subplotspec() is not None}
    rows = max((g.nrows for g in gridspecs), default=1)
    cols = max((g.ncols for g in gridspecs), default=1)
    free_h = height - top - bottom
    free_w = width - left - right
    gap_h = hspace + axes_title
    cell_h = (free_h - (rows - 1) * gap_h) / rows
    cell_w = (free_w - (cols - 1) * wspace) / cols
    figure.subplots_adjust(left=left / width, right=1.0 - right / width, bottom=bottom / height,
                           top=1.0 - top / height, hspace=gap_h / cell_h, wspace=wspace / cell_w)


@contextmanager
def styled_figure(width_in: float, height_in: float) -> Iterator[Figure]:
    """:func:`new_figure`, with the project's :data:`STYLE` in force while it is drawn."""
    with matplotlib.rc_context(STYLE):
        yield new_figure(width_in, height_in)


_SUPERSCRIPTS = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


class PowerOfTenFormatter(LogFormatter):
    """Tick labels of a log axis as ``10⁻⁵`` and ``2×10⁻⁵``: matplotlib's look, in plain text
    instead of mathtext, whose parser costs about 0.1 s the first time a process draws it."""

    def _num_to_string(self, x, vmin, vmax):
        exponent = math.floor(math.log10(x) + 1e-9)
        mantissa = x / 10.0 ** exponent
        power = "10" + str(exponent).translate(_SUPERSCRIPTS)
        return power if abs(mantissa - 1.0) < 1e-6 else f"{mantissa:.2g}×{power}"


def log_scale(axis, which: str = "y") -> None:
    """Put ``which`` axis ("x" or "y") of ``axis`` on a log scale labelled by :class:`PowerOfTenFormatter`."""
    getattr(axis, f"set_{which}scale")("log", nonpositive="mask")
    scale = getattr(axis, f"{which}axis")
    scale.set_major_formatter(PowerOfTenFormatter())
    scale.set_minor_formatter(PowerOfTenFormatter(labelOnlyBase=False))


#: Units in which a length is drawn, by its size: (smallest size in m, factor from m, unit).
LENGTH_UNITS = ((0.1, 1.0, "m"), (1e-4, 1e3, "mm"), (1e-7, 1e6, "µm"), (0.0, 1e9, "nm"))


def length_unit(peak: float) -> tuple[float, str]:
    """(factor from m, unit) in which lengths up to ``peak`` m read as plain numbers."""
    for smallest, factor, unit in LENGTH_UNITS:
        if peak >= smallest:
            return factor, unit
    return 1.0, "m"  # NaN


def _check_rows(result: np.ndarray, what: str) -> None:
    if result.shape[0] == 0:
        raise ResultsError(f"{what}: the result has no rows to plot")


def _steady(time: np.ndarray) -> np.ndarray:
    return time >= TRANSIENT_END_S - 1e-9


def _suptitle(figure: Figure, title: str, subtitle: str | None) -> int:
    """The figure's title, ``subtitle`` (the run's settings) under it; returns its number of lines."""
    text = title if not subtitle else f"{title}\n{subtitle}"
    if figure.get_layout_engine() is None:  # a fixed layout: the title hangs from the top edge
        figure.suptitle(text, fontsize=11, y=1.0 - 0.1 / figure.get_size_inches()[1], va="top")
    else:
        figure.suptitle(text, fontsize=11)
    return text.count("\n") + 1


def trajectory_figure(result: np.ndarray, *, title: str | None = None) -> Figure:
    """3-D path of the vehicle against the reference, with a plan view beside it."""
    require_columns(result, POSITION_COLUMNS + REFERENCE_COLUMNS, "trajectory_figure")
    _check_rows(result, "trajectory_figure")
    north, east, down = (np.asarray(result[name], dtype=float) for name in POSITION_COLUMNS)
    north_d, east_d, down_d = (np.asarray(result[name], dtype=float) for name in REFERENCE_COLUMNS)

    with matplotlib.rc_context(STYLE):
        current = _in_a_current(result)
        figure = new_figure(11.0, 6.2 if current else 5.2, layout=None)
        grid = figure.add_gridspec(1, 2, width_ratios=(1.35, 1.0))
        ax3 = figure.add_subplot(grid[0], projection="3d")
        ax3.plot(east_d, north_d, down_d, color=REFERENCE_COLOR, linestyle="--", linewidth=1.1)
        ax3.plot(east, north, down, color=VEHICLE_COLOR)
        for xs, ys, zs, color in ((east_d, north_d, down_d, REFERENCE_COLOR), (east, north, down, VEHICLE_COLOR)):
            for index, marker in ((0, "o"), (-1, "s")):
                ax3.scatter(xs[index], ys[index], zs[index], depthshade=False, **_marker_style(marker, color))
        ax3.set_xlabel(f"east y [{_unit('eta.y')}]")
        ax3.set_ylabel(f"north x [{_unit('eta.x')}]")
        ax3.set_zlabel(f"down z [{_unit('eta.z')}]")
        ax3.invert_zaxis()
        ax3.set_box_aspect(_equalish_aspect(
            np.concatenate([east, east_d]), np.concatenate([north, north_d]), np.concatenate([down, down_d])
        ))
        ax3.view_init(elev=22.0, azim=-58.0)
        ax3.set_title("3-D path (NED, z down)")

        ax2 = figure.add_subplot(grid[1])
        ax2.plot(east_d, north_d, color=REFERENCE_COLOR, linestyle="--", linewidth=1.1)
        ax2.plot(east, north, color=VEHICLE_COLOR)
        for xs, ys, color in ((east_d, north_d, REFERENCE_COLOR), (east, north, VEHICLE_COLOR)):
            _plan_ends(ax2, xs, ys, color)
        water = _draw_current(ax2, result, north, east, np.concatenate([north, north_d, east, east_d]))
        ax2.set_aspect("equal", adjustable="datalim")
        ax2.set_xlabel(f"east y [{_unit('eta.y')}]")
        ax2.set_ylabel(f"north x [{_unit('eta.x')}]")
        ax2.set_title("plan view")

        # with the current's field drawn, the legend goes under the plan view, off the arrows
        _plan_legend(ax2, result, water, below=bool(water))
        lines = _suptitle(figure, "Trajectory", title)
        fixed_layout(figure, title_lines=lines, left=0.3, bottom=1.9 if water else 0.55, wspace=0.9)
    return figure


def _heading_text(v_n: float, v_e: float) -> str:
    """``0.5 m/s toward 90 deg`` (from north toward east)."""
    return f"{np.hypot(v_n, v_e):.3g} m/s toward {np.degrees(np.arctan2(v_e, v_n)) % 360.0:.0f} deg"


def _in_a_current(result: np.ndarray) -> bool:
    """The result has the current's columns and the water moves horizontally at some time."""
    names = result.dtype.names or ()
    if not all(c in names for c in CURRENT_COLUMNS):
        return False
    speed = np.hypot(*(np.asarray(result[c], dtype=float) for c in CURRENT_COLUMNS))
    return bool(np.any(speed[np.isfinite(speed)] > 0.0))


def _draw_current(axis, result: np.ndarray, north: np.ndarray, east: np.ndarray,
                  extent: np.ndarray) -> list[tuple[Line2D, str]]:
    """The horizontal current as a field of arrows over the plan view (its mean over the run),
    and on top of it, where recorded, the controller's estimate (its mean over t >= 100 s, or
    over the run if shorter): equal arrows mean a true estimate. Returns the legend's (handle,
    label) pairs; nothing for a result without the current, or in still water."""
    if not _in_a_current(result):
        return []
    names = result.dtype.names
    v_n, v_e = (np.asarray(result[c], dtype=float) for c in CURRENT_COLUMNS)
    speed = np.hypot(v_n, v_e)
    finite = np.isfinite(speed)
    mean = (float(v_n[finite].mean()), float(v_e[finite].mean()))
    label = f"current v_c: mean {_heading_text(*mean)}"
    if np.ptp(speed[finite]) > 1e-9 * speed[finite].max() or np.ptp(v_n[finite]) > 1e-9 * speed[finite].max():
        label += f" (speed {speed[finite].min():.3g} to {speed[finite].max():.3g} m/s)"
    fields = [(mean, CURRENT_COLOR, 0.006, label)]
    if all(c in names for c in ESTIMATE_COLUMNS):
        time = np.asarray(result[TIME], dtype=float)
        late = _steady(time) if np.any(_steady(time)) else np.ones(len(time), dtype=bool)
        estimate = [np.asarray(result[c], dtype=float)[late] for c in ESTIMATE_COLUMNS]
        if np.all(np.isfinite(estimate)) and np.any(np.hypot(*estimate) > 0.0):
            mean_hat = (float(estimate[0].mean()), float(estimate[1].mean()))
            since = "t >= 100 s" if late.sum() < len(time) else "the run"
            fields.append((mean_hat, ESTIMATE_COLOR, 0.0025,
                           f"controller's estimate v_c_hat: mean over {since} {_heading_text(*mean_hat)}"))
    span = float(np.ptp(extent[np.isfinite(extent)])) or 1.0
    metres_per_speed = CURRENT_ARROW_SPAN * span / max(np.hypot(*f[0]) for f in fields)
    grid = np.linspace(0.0, 1.0, CURRENT_GRID + 2)[1:-1]
    lo_e, lo_n = np.nanmin(east), np.nanmin(north)
    e0, n0 = np.meshgrid(lo_e + grid * (np.nanmax(east) - lo_e), lo_n + grid * (np.nanmax(north) - lo_n))
    legend = []
    for index, ((m_n, m_e), color, width, text) in enumerate(fields):
        axis.quiver(e0, n0, np.full_like(e0, m_e * metres_per_speed), np.full_like(n0, m_n * metres_per_speed),
                    angles="xy", scale_units="xy", scale=1.0, color=color, width=width, alpha=0.75, zorder=1 + index)
        legend.append((Line2D([], [], color=color, marker=r"$\rightarrow$", markersize=11, linestyle="none"), text))
    return legend


def _plan_ends(ax, xs: np.ndarray, ys: np.ndarray, color: str) -> None:
    """The start (circle) and end (square) of a path in a 2-D view, styled by :func:`_marker_style`."""
    for index, marker in ((0, "o"), (-1, "s")):
        style = _marker_style(marker, color)
        ax.plot(xs[index], ys[index], linestyle="none", marker=marker, markersize=np.sqrt(style["s"]),
                markerfacecolor=style["facecolor"], markeredgecolor=style["edgecolor"],
                markeredgewidth=style["linewidth"])


def _plan_legend(ax, result: np.ndarray, extra: Sequence[tuple[object, str]] = (), below: bool = False) -> None:
    """The legend of a plan view: vehicle, reference, the start and end markers, and ``extra``
    (handle, label) pairs; inside the axes where it covers least, or ``below`` them."""
    def ends(marker: str) -> tuple[Line2D, Line2D]:
        """The vehicle's (filled) and the reference's (hollow) marker, shown side by side."""
        pair = []
        for color in (VEHICLE_COLOR, REFERENCE_COLOR):
            style = _marker_style(marker, color)
            pair.append(Line2D([], [], linestyle="none", marker=marker, markersize=np.sqrt(style["s"]),
                               markerfacecolor=style["facecolor"], markeredgecolor=style["edgecolor"],
                               markeredgewidth=style["linewidth"]))
        return tuple(pair)

    handles = [
        Line2D([], [], color=VEHICLE_COLOR, label="vehicle p"),
        Line2D([], [], color=REFERENCE_COLOR, linestyle="--", linewidth=1.1, label="reference p_d"),
        ends("o"),
        ends("s"),
        *(handle for handle, _ in extra),
    ]
    labels = ["vehicle p", "reference p_d", f"start (t = {result[TIME][0]:g} s)",
              f"end (t = {result[TIME][-1]:g} s)", *(label for _, label in extra)]
    wide = max(len(label) for label in labels) > 40  # two columns of these would be wider than the axes
    place = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.13), "ncols": 1 if wide else 2, "fontsize": 7.5} \
        if below else {"loc": "best"}
    legend = ax.legend(handles=handles, labels=labels, handler_map={tuple: HandlerTuple(ndivide=None)}, **place)
    legend.set_title("markers: vehicle filled, reference hollow", prop={"size": 7.5})


def segment_spans(time: np.ndarray, segment: np.ndarray, kind: str) -> list[tuple[float, float]]:
    """(first, last) time of each run of consecutive rows on a segment of ``kind`` ("leg",
    "turn", "after"), extended to the next row so that the spans tile the time axis."""
    on = np.asarray(segment) == SEGMENT_CODES[kind]
    if not on.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
    last = len(time) - 1
    return [(float(time[a]), float(time[min(b, last)])) for a, b in zip(edges[::2], edges[1::2])]


def _shade_segments(axes: Sequence, time: np.ndarray, segment: np.ndarray) -> list[tuple[Patch, str]]:
    """Shade a mission's turns (and the run past its last waypoint) on every axis; the legend
    entries of what was shaded."""
    entries = []
    for kind, color, label in (("turn", TURN_COLOR, "turns"), ("after", AFTER_COLOR, "past the last waypoint")):
        spans = [(a, b) for a, b in segment_spans(time, segment, kind) if b > a]
        for ax in axes:
            for a, b in spans:
                ax.axvspan(a, b, color=color, alpha=0.45, linewidth=0, zorder=0)
        if spans:
            entries.append((Patch(color=color, alpha=0.45, linewidth=0), label))
    return entries


def _closest_times(time: np.ndarray, reference: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """For each waypoint, the recorded time at which the reference passes closest to it."""
    return np.array([time[int(np.argmin(np.sum((reference - w) ** 2, axis=1)))] for w in waypoints])


def mission_trajectory_figure(result: np.ndarray, *, waypoints: Sequence[Sequence[float]] | None = None,
                              title: str | None = None) -> Figure:
    """A mission's path: the plan view (north up, east right) and the depth profile (depth,
    down, against time) of the vehicle and the reference, with the ``waypoints`` ((x, y, z)
    rows, numbered from 0) marked in both: in the depth profile at the time the reference
    passes closest to each. A result with :data:`~cosim.spiral.summary.SEGMENT_COLUMN` has its
    turns shaded in the depth profile."""
    require_columns(result, POSITION_COLUMNS + REFERENCE_COLUMNS, "mission_trajectory_figure")
    _check_rows(result, "mission_trajectory_figure")
    time = np.asarray(result[TIME], dtype=float)
    north, east, down = (np.asarray(result[name], dtype=float) for name in POSITION_COLUMNS)
    north_d, east_d, down_d = (np.asarray(result[name], dtype=float) for name in REFERENCE_COLUMNS)
    points = np.asarray([tuple(w)[:3] for w in waypoints or ()], dtype=float).reshape(-1, 3)

    with matplotlib.rc_context(STYLE):
        figure = new_figure(11.0, 6.0, layout=None)
        grid = figure.add_gridspec(1, 2, width_ratios=(1.0, 1.15))
        plan = figure.add_subplot(grid[0])
        plan.plot(east_d, north_d, color=REFERENCE_COLOR, linestyle="--", linewidth=1.1)
        plan.plot(east, north, color=VEHICLE_COLOR)
        for xs, ys, color in ((east_d, north_d, REFERENCE_COLOR), (east, north, VEHICLE_COLOR)):
            _plan_ends(plan, xs, ys, color)
        extra: list[tuple[object, str]] = []
        if len(points):
            plan.plot(points[:, 1], points[:, 0], linestyle=":", linewidth=0.8, color=WAYPOINT_COLOR,
                      marker="D", markersize=4.5, markerfacecolor="white", markeredgecolor=WAYPOINT_COLOR)
            for i, (x, y, _) in enumerate(points):
                plan.annotate(str(i), (y, x), xytext=(4, 4), textcoords="offset points", fontsize=7.5,
                              color=WAYPOINT_COLOR)
            extra.append((Line2D([], [], linestyle=":", linewidth=0.8, color=WAYPOINT_COLOR, marker="D",
                                 markersize=4.5, markerfacecolor="white", markeredgecolor=WAYPOINT_COLOR),
                          f"waypoints 0 to {len(points) - 1}, joined in order"))
        plan.set_aspect("equal", adjustable="datalim")
        plan.set_xlabel(f"east y [{_unit('eta.y')}]")
        plan.set_ylabel(f"north x [{_unit('eta.x')}]")
        plan.set_title("plan view")
        _plan_legend(plan, result, extra, below=True)

        depth = figure.add_subplot(grid[1])
        shaded = []
        if has_segments(result.dtype.names or ()):
            shaded = _shade_segments([depth], time, np.asarray(result[SEGMENT_COLUMN]))
        depth.plot(time, down_d, color=REFERENCE_COLOR, linestyle="--", linewidth=1.1, label="reference p_d")
        depth.plot(time, down, color=VEHICLE_COLOR, label="vehicle p")
        if len(points):
            passed = _closest_times(time, np.column_stack([north_d, east_d, down_d]), points)
            depth.plot(passed, points[:, 2], linestyle="none", marker="D", markersize=4.5, markerfacecolor="white",
                       markeredgecolor=WAYPOINT_COLOR, label="waypoint depth (where p_d passes closest)")
        handles, labels = depth.get_legend_handles_labels()
        depth.legend(handles=[*handles, *(h for h, _ in shaded)], labels=[*labels, *(l for _, l in shaded)],
                     loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=2)
        depth.invert_yaxis()
        depth.set_xlim(time[0], time[-1])
        depth.set_xlabel("time t [s]")
        depth.set_ylabel(f"depth z [{_unit('eta.z')}] (down)")
        depth.set_title("depth profile")
        lines = _suptitle(figure, "Mission trajectory", title)
        fixed_layout(figure, title_lines=lines, bottom=1.45, wspace=0.9)
    return figure


def _marker_style(marker: str, color: str) -> dict:
    """Start/end markers: filled for the vehicle, larger and hollow for the reference."""
    if color == REFERENCE_COLOR:
        return {"marker": marker, "s": 70.0, "facecolor": "none", "edgecolor": color, "linewidth": 1.3}
    return {"marker": marker, "s": 30.0, "facecolor": color, "edgecolor": color, "linewidth": 1.0}


def _equalish_aspect(*coordinates: np.ndarray, floor: float = 0.15) -> tuple[float, float, float]:
    """Box aspect proportional to the data ranges, no axis flatter than ``floor`` of the largest."""
    spans = np.array([np.ptp(c[np.isfinite(c)]) if np.any(np.isfinite(c)) else 0.0 for c in coordinates])
    largest = float(spans.max()) if spans.max() > 0 else 1.0
    spans = np.maximum(spans, floor * largest)
    return tuple(float(s) for s in spans / largest)


def errors_figure(result: np.ndarray, *, title: str | None = None) -> Figure:
    """|e| on a log scale with the 10 cm and 1 cm thresholds, and the components of e; for a
    mission (a result with :data:`~cosim.spiral.summary.SEGMENT_COLUMN`) the turns are shaded
    and the title gives the max |e| on the legs and in the turns after 100 s."""
    require_columns(result, POSITION_COLUMNS + REFERENCE_COLUMNS, "errors_figure")
    _check_rows(result, "errors_figure")
    time = np.asarray(result[TIME], dtype=float)
    e = position_error(result)
    norm = error_norm(result)
    steady = _steady(time)
    show_steady = int(np.count_nonzero(steady)) >= 2

    with matplotlib.rc_context(STYLE):
        figure = new_figure(8.5, 8.0 if show_steady else 6.0, layout=None)
        rows = 3 if show_steady else 2
        axes = figure.subplots(rows, 1, height_ratios=(1.25, 1.0, 1.0)[:rows])
        ax_norm, ax_comp = axes[0], axes[1]

        positive = norm[np.isfinite(norm) & (norm > 0)]
        ax_norm.plot(time, norm, color="black", linewidth=1.3, label="|e|")
        if positive.size:
            log_scale(ax_norm)
        settle_drawn = False
        for (key, threshold), style in zip(SETTLE_THRESHOLDS_M.items(), ("--", ":")):
            label = f"{threshold * 100:g} cm"
            ax_norm.axhline(threshold, color=THRESHOLD_COLOR, linestyle=style, linewidth=1.0, label=f"|e| = {label}")
            settled = settle_time(time, norm, threshold)
            if settled is not None and settled > time[0]:
                ax_norm.axvline(settled, color=THRESHOLD_COLOR, linestyle=style, linewidth=0.8, alpha=0.7,
                                label=None if settle_drawn else "settle time (|e| stays below from then on)")
                settle_drawn = True
                ax_norm.annotate(
                    f"< {label} from {settled:.6g} s", xy=(settled, threshold), xytext=(4, 3),
                    textcoords="offset points", fontsize=7.5, color=THRESHOLD_COLOR,
                )
        ax_norm.set_ylabel("|e| [m]")
        heading = f"position error e = p − p_d; final |e| = {norm[-1]:.3g} m"
        shaded: list[tuple[Patch, str]] = []
        if has_segments(result.dtype.names or ()):
            segment = np.asarray(result[SEGMENT_COLUMN])
            shaded = _shade_segments(axes, time, segment)
            parts = [f"{label} {norm[steady & (segment == SEGMENT_CODES[kind])].max():.3g} m"
                     for kind, label in (("leg", "legs"), ("turn", "turns"))
                     if np.any(steady & (segment == SEGMENT_CODES[kind]))]
            if parts:
                heading += f"\nmax |e| for t ≥ {TRANSIENT_END_S:g} s: " + ", ".join(parts)
        ax_norm.set_title(heading)
        handles, labels = ax_norm.get_legend_handles_labels()
        ax_norm.legend(handles=[*handles, *(h for h, _ in shaded)], labels=[*labels, *(l for _, l in shaded)],
                       loc="upper right")

        for i, axis in enumerate("xyz"):
            ax_comp.plot(time, e[:, i], color=COMPONENT_COLORS[i], linewidth=1.2, label=f"e_{axis}")
        ax_comp.axhline(0.0, color="black", linewidth=0.6)
        ax_comp.set_ylabel("e [m]")
        ax_comp.set_title("components (NED)")
        ax_comp.legend(loc="upper right", ncols=3)
        ax_comp.sharex(ax_norm)
        ax_norm.tick_params(labelbottom=False)
        ax_norm.set_xlim(time[0], time[-1])

        if show_steady:
            ax_zoom = axes[2]
            late = e[steady]
            finite = np.abs(late[np.isfinite(late)])
            factor, unit = length_unit(float(finite.max()) if finite.size else 1.0)
            for i, axis in enumerate("xyz"):
                ax_zoom.plot(time[steady], factor * late[:, i], color=COMPONENT_COLORS[i], linewidth=1.2,
                             label=f"e_{axis}")
            ax_zoom.axhline(0.0, color="black", linewidth=0.6)
            ax_zoom.set_xlim(time[steady][0], time[-1])
            ax_zoom.ticklabel_format(axis="y", useOffset=False)
            ax_zoom.set_ylabel(f"e [{unit}]")
            ax_zoom.set_title(f"components for t ≥ {TRANSIENT_END_S:g} s")
            ax_zoom.legend(loc="best", ncols=3)
            ax_comp.tick_params(labelbottom=True)
        axes[-1].set_xlabel("time t [s]")
        if not show_steady:
            ax_comp.set_xlabel("time t [s]")
        lines = _suptitle(figure, "Tracking error", title)
        fixed_layout(figure, title_lines=lines, axes_title_lines=heading.count("\n") + 1, hspace=0.3)
    return figure



#: A signal counts as steady for t >= 100 s when its range there is below this fraction of its
#: size (the larger of |mean| and 1 % of its peak over the run).
STEADY_TOLERANCE = 0.05

#: A roll angle that moves by more than this over t >= 100 s is called a drift (rad).
ROLL_DRIFT_RAD = 0.05


def is_steady(values: np.ndarray, peak: float) -> bool:
    """Whether ``values`` (a signal over t >= 100 s) stay within :data:`STEADY_TOLERANCE` of
    their size; ``peak`` is the signal's peak |value| over the whole run."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return True
    size = max(abs(float(np.mean(finite))), 0.01 * peak)
    return float(np.ptp(finite)) <= STEADY_TOLERANCE * size


def roll_drift(result: np.ndarray, steady: np.ndarray) -> tuple[float, float] | None:
    """(phi at 100 s, phi at the end) if the result has the roll angle and it drifts by more
    than :data:`ROLL_DRIFT_RAD` over t >= 100 s, else None."""
    if ROLL_COLUMN not in (result.dtype.names or ()) or np.count_nonzero(steady) < 2:
        return None
    phi = np.asarray(result[ROLL_COLUMN], dtype=float)[steady]
    if not np.all(np.isfinite(phi)) or np.ptp(phi) <= ROLL_DRIFT_RAD:
        return None
    return float(phi[0]), float(phi[-1])


def controls_figure(result: np.ndarray, *, title: str | None = None) -> Figure:
    """X, M and N over the whole run, and (right) zoomed on t >= 100 s with their means.

    A signal that is not steady over t >= 100 s says so in its zoom title (with its first and
    last value there) instead of offering its mean as a steady state. When the roll angle drifts
    (6-DOF model: p stays 0, the Euler roll angle grows as psi_dot sin(theta) and nothing rights
    the vehicle), the figure says that M and N drift with it.
    """
    require_columns(result, TAU_COLUMNS, "controls_figure")
    _check_rows(result, "controls_figure")
    time = np.asarray(result[TIME], dtype=float)
    steady = _steady(time)
    show_steady = int(np.count_nonzero(steady)) >= 2
    drift = roll_drift(result, steady)

    with matplotlib.rc_context(STYLE):
        figure = new_figure(11.0 if show_steady else 7.5, 7.0, layout=None)
        columns = 2 if show_steady else 1
        axes = np.asarray(figure.subplots(3, columns, squeeze=False,
                                          width_ratios=(1.4, 1.0)[:columns]))
        for row, name in enumerate(TAU_COLUMNS):
            port = name.split(".", 1)[1]  # "tau.X"
            symbol = port.split(".", 1)[1]
            unit = _unit(port)
            values = np.asarray(result[name], dtype=float)
            label = f"{symbol} [{unit}]"
            ax = axes[row, 0]
            ax.plot(time, values, color=COMPONENT_COLORS[row])
            ax.axhline(0.0, color="black", linewidth=0.6)
            ax.set_ylabel(label)
            ax.set_xlim(time[0], time[-1])
            finite = np.abs(values[np.isfinite(values)])
            peak = float(finite.max()) if finite.size else 0.0
            if finite.size:
                ax.set_title(f"{symbol}: peak |{symbol}| = {peak:.4g} {unit}", loc="left")
            if row:
                ax.sharex(axes[0, 0])
            if show_steady:
                ax.axvspan(time[steady][0], time[-1], color="#e8e8e8", alpha=0.5, linewidth=0)
                zoom = axes[row, 1]
                late = values[steady]
                mean = float(np.mean(late))
                zoom.plot(time[steady], late, color=COMPONENT_COLORS[row])
                zoom.axhline(mean, color="black", linestyle="--", linewidth=0.9)
                zoom.set_xlim(time[steady][0], time[-1])
                zoom.ticklabel_format(axis="y", useOffset=False)
                if is_steady(late, peak):
                    text = f"t ≥ {TRANSIENT_END_S:g} s: mean {symbol} (dashed) = {mean:.4g} {unit}"
                else:
                    text = f"t ≥ {TRANSIENT_END_S:g} s: {symbol} not steady, {late[0]:.3g} → {late[-1]:.3g} {unit}"
                zoom.set_title(text, loc="left")
                if row:
                    zoom.sharex(axes[0, 1])
        for ax in axes[:-1].ravel():
            ax.tick_params(labelbottom=False)
        for ax in axes[-1]:
            ax.set_xlabel("time t [s]")
        handles = [Line2D([], [], color="black", linewidth=0.6, label="zero")]
        if show_steady:
            handles += [
                Patch(color="#e8e8e8", alpha=0.5, linewidth=0,
                      label=f"t ≥ {TRANSIENT_END_S:g} s (zoomed on the right)"),
                Line2D([], [], color="black", linestyle="--", linewidth=0.9,
                       label=f"mean over t ≥ {TRANSIENT_END_S:g} s"),
            ]
        axes[0, 0].legend(handles=handles, loc="upper right")
        heading = "Control forces and moments τ = (X, M, N)"
        if drift is not None:
            heading += (f"\nthe roll angle φ drifts from {drift[0]:.3g} to {drift[1]:.3g} rad over "
                        f"t ≥ {TRANSIENT_END_S:g} s (p ≈ 0, no restoring moment), and M and N drift with it: "
                        "see docs/model.md")
        lines = _suptitle(figure, heading, title)
        fixed_layout(figure, title_lines=lines, hspace=0.12, wspace=0.8)
    return figure


def save_figure(figure: Figure, path: Path | str) -> Path:
    """Write ``figure`` as PNG at :data:`DPI` and return the path (replaced atomically,
    :func:`cosim.files.atomic_path`)."""
    path = Path(path)
    with matplotlib.rc_context(STYLE), atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=DPI, format="png")
    return path


def plot_all(result: np.ndarray, out_dir: Path | str, *, title: str | None = None,
             waypoints: Sequence[Sequence[float]] | None = None, stop: Callable[[], bool] | None = None,
             written: Callable[[Path], None] | None = None, only: Sequence[str] | None = None) -> list[Path]:
    """Write ``trajectory.png``, ``errors.png`` and ``controls.png`` into ``out_dir`` (with
    ``only``, those of these names).

    ``title`` (e.g. ``"co-simulation, h = 0.05 s, gauss-seidel"``) is added under each heading.
    A mission's result (with :data:`~cosim.spiral.summary.SEGMENT_COLUMN`) or one given its
    ``waypoints`` gets :func:`mission_trajectory_figure` as its trajectory figure.
    The directory is created if needed. Returns the paths written, in the order of
    :data:`FIGURE_FILES`: all of them, or those drawn before ``stop()`` said to stop (it is
    asked before each figure). ``written(path)`` is called as each one is in place.
    """
    require_columns(result, TRACKING_COLUMNS, "plot_all")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    trajectory = trajectory_figure
    if waypoints is not None or has_segments(result.dtype.names or ()):
        def trajectory(result, *, title=None):
            return mission_trajectory_figure(result, waypoints=waypoints, title=title)
    makers: Sequence = (trajectory, errors_figure, controls_figure)
    paths: list[Path] = []
    for make, name in zip(makers, FIGURE_FILES):
        if only is not None and name not in only:
            continue
        if stop is not None and stop():
            break
        paths.append(save_figure(make(result, title=title), out_dir / name))
        if written is not None:
            written(paths[-1])
    return paths


__all__ = [
    "DPI", "FIGURE_FILES", "controls_figure", "errors_figure", "mission_trajectory_figure", "plot_all", "save_figure",
    "segment_spans", "trajectory_figure",
]

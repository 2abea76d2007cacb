"""Report figures of a tracking run: trajectory, position error and control forces.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas attached
directly, without pyplot, so they never open a window, need no display and leave the backend
of an interactive session alone.

Axes follow NED: x north, y east, z down. The 3-D view puts east to the right and north into
the page with z increasing downwards, so the picture is not mirrored and a descent goes down.
"""

from __future__ import annotations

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

from fmu_src.interface import UNITS

from cosim.engine.results import TIME, ResultsError, require_columns
from cosim.files import atomic_path
from cosim.spiral.summary import (
    POSITION_COLUMNS,
    REFERENCE_COLUMNS,
    SETTLE_THRESHOLDS_M,
    TAU_COLUMNS,
    TRACKING_COLUMNS,
    TRANSIENT_END_S,
    error_norm,
    position_error,
    settle_time,
)

#: File names written by :func:`plot_all`, in order.
FIGURE_FILES = ("trajectory.png", "errors.png", "controls.png")

DPI = 150

VEHICLE_COLOR = "#1f5fa8"
REFERENCE_COLOR = "#555555"
COMPONENT_COLORS = ("#1f5fa8", "#d1495b", "#2a9d4b")  # x, y, z
THRESHOLD_COLOR = "#8c6d1f"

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
}


def _unit(name: str) -> str:
    """Display unit of a port: 'N.m' is written 'N m'."""
    return UNITS[name].replace(".", " ")


def new_figure(width_in: float, height_in: float) -> Figure:
    """A figure of the project's layout and resolution, drawn without a GUI backend."""
    figure = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


@contextmanager
def styled_figure(width_in: float, height_in: float) -> Iterator[Figure]:
    """:func:`new_figure`, with the project's :data:`STYLE` in force while it is drawn."""
    with matplotlib.rc_context(STYLE):
        yield new_figure(width_in, height_in)


def _check_rows(result: np.ndarray, what: str) -> None:
    if result.shape[0] == 0:
        raise ResultsError(f"{what}: the result has no rows to plot")


def _steady(time: np.ndarray) -> np.ndarray:
    return time >= TRANSIENT_END_S - 1e-9


def _suptitle(figure: Figure, title: str, subtitle: str | None) -> None:
    figure.suptitle(title if not subtitle else f"{title}\n{subtitle}", fontsize=11)


def trajectory_figure(result: np.ndarray, *, title: str | None = None) -> Figure:
    """3-D path of the vehicle against the reference, with a plan view beside it."""
    require_columns(result, POSITION_COLUMNS + REFERENCE_COLUMNS, "trajectory_figure")
    _check_rows(result, "trajectory_figure")
    north, east, down = (np.asarray(result[name], dtype=float) for name in POSITION_COLUMNS)
    north_d, east_d, down_d = (np.asarray(result[name], dtype=float) for name in REFERENCE_COLUMNS)

    with matplotlib.rc_context(STYLE):
        figure = new_figure(11.0, 5.2)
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
            for index, marker in ((0, "o"), (-1, "s")):
                style = _marker_style(marker, color)
                ax2.plot(xs[index], ys[index], linestyle="none", marker=marker, markersize=np.sqrt(style["s"]),
                         markerfacecolor=style["facecolor"], markeredgecolor=style["edgecolor"],
                         markeredgewidth=style["linewidth"])
        ax2.set_aspect("equal", adjustable="datalim")
        ax2.set_xlabel(f"east y [{_unit('eta.y')}]")
        ax2.set_ylabel(f"north x [{_unit('eta.x')}]")
        ax2.set_title("plan view")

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
        ]
        labels = ["vehicle p", "reference p_d", f"start (t = {result[TIME][0]:g} s)",
                  f"end (t = {result[TIME][-1]:g} s)"]
        legend = ax2.legend(handles=handles, labels=labels, loc="best", handler_map={tuple: HandlerTuple(ndivide=None)})
        legend.set_title("markers: vehicle filled, reference hollow", prop={"size": 7.5})
        _suptitle(figure, "Trajectory", title)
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
    """|e| on a log scale with the 10 cm and 1 cm thresholds, and the components of e."""
    require_columns(result, POSITION_COLUMNS + REFERENCE_COLUMNS, "errors_figure")
    _check_rows(result, "errors_figure")
    time = np.asarray(result[TIME], dtype=float)
    e = position_error(result)
    norm = error_norm(result)
    steady = _steady(time)
    show_steady = int(np.count_nonzero(steady)) >= 2

    with matplotlib.rc_context(STYLE):
        figure = new_figure(8.5, 8.0 if show_steady else 6.0)
        rows = 3 if show_steady else 2
        axes = figure.subplots(rows, 1, height_ratios=(1.25, 1.0, 1.0)[:rows])
        ax_norm, ax_comp = axes[0], axes[1]

        positive = norm[np.isfinite(norm) & (norm > 0)]
        ax_norm.plot(time, norm, color="black", linewidth=1.3, label="|e|")
        if positive.size:
            ax_norm.set_yscale("log", nonpositive="mask")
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
                    f"< {label} from {settled:.3g} s", xy=(settled, threshold), xytext=(4, 3),
                    textcoords="offset points", fontsize=7.5, color=THRESHOLD_COLOR,
                )
        ax_norm.set_ylabel("|e| [m]")
        ax_norm.set_title(f"position error e = p − p_d; final |e| = {norm[-1]:.3g} m")
        ax_norm.legend(loc="upper right")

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
            for i, axis in enumerate("xyz"):
                ax_zoom.plot(time[steady], e[steady, i], color=COMPONENT_COLORS[i], linewidth=1.2,
                             label=f"e_{axis}")
            ax_zoom.axhline(0.0, color="black", linewidth=0.6)
            ax_zoom.set_xlim(time[steady][0], time[-1])
            ax_zoom.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useMathText=True)
            ax_zoom.set_ylabel("e [m]")
            ax_zoom.set_title(f"components for t ≥ {TRANSIENT_END_S:g} s")
            ax_zoom.legend(loc="best", ncols=3)
            ax_comp.tick_params(labelbottom=True)
        axes[-1].set_xlabel("time t [s]")
        if not show_steady:
            ax_comp.set_xlabel("time t [s]")
        _suptitle(figure, "Tracking error", title)
    return figure


#: The roll angle column: when it drifts after the transient, the moments M and N drift with it.
ROLL_COLUMN = "plant.eta.phi"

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
        figure = new_figure(11.0 if show_steady else 7.5, 7.0)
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
        _suptitle(figure, heading, title)
    return figure


def save_figure(figure: Figure, path: Path | str) -> Path:
    """Write ``figure`` as PNG at :data:`DPI` and return the path (replaced atomically,
    :func:`cosim.files.atomic_path`)."""
    path = Path(path)
    with matplotlib.rc_context(STYLE), atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=DPI, format="png")
    return path


def plot_all(result: np.ndarray, out_dir: Path | str, *, title: str | None = None,
             stop: Callable[[], bool] | None = None) -> list[Path]:
    """Write ``trajectory.png``, ``errors.png`` and ``controls.png`` into ``out_dir``.

    ``title`` (e.g. ``"co-simulation, h = 0.05 s, gauss-seidel"``) is added under each heading.
    The directory is created if needed. Returns the paths written, in the order of
    :data:`FIGURE_FILES`: all of them, or those drawn before ``stop()`` said to stop (it is
    asked before each figure).
    """
    require_columns(result, TRACKING_COLUMNS, "plot_all")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    makers: Sequence = (trajectory_figure, errors_figure, controls_figure)
    written = []
    for make, name in zip(makers, FIGURE_FILES):
        if stop is not None and stop():
            break
        written.append(save_figure(make(result, title=title), out_dir / name))
    return written


__all__ = [
    "DPI", "FIGURE_FILES", "controls_figure", "errors_figure", "plot_all", "save_figure", "trajectory_figure",
]

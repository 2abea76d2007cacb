"""Figures: three PNGs of the expected size and content, drawn without pyplot."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest

from cosim.spiral.figures import FIGURE_FILES, DPI, controls_figure, errors_figure, plot_all, trajectory_figure
from cosim.engine.results import MissingColumnsError, ResultsError, from_arrays
from cosim.spiral.summary import POSITION_COLUMNS, REFERENCE_COLUMNS, TAU_COLUMNS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def spiral(stop: float = 300.0, h: float = 0.05, bias: float = 0.0335) -> np.ndarray:
    """Helix reference, an error decaying from [-3, -3, 2] m to a rotating bias, and forces."""
    t = np.arange(int(round(stop / h)) + 1) * h
    p_d = np.column_stack([20.0 * np.sin(0.05 * t), 20.0 * np.cos(0.05 * t), 0.1 * t])
    e = np.outer(np.exp(-0.2 * t), [-3.0, -3.0, 2.0])
    e += bias * np.column_stack([np.sin(0.05 * t), np.cos(0.05 * t), np.full_like(t, 0.1)])
    columns = {name: (p_d + e)[:, i] for i, name in enumerate(POSITION_COLUMNS)}
    columns |= {name: p_d[:, i] for i, name in enumerate(REFERENCE_COLUMNS)}
    columns |= dict(zip(TAU_COLUMNS, (66.2 + 614.0 * np.exp(-1.5 * t), 94.0 * np.exp(-t) * np.cos(2.0 * t),
                                       1.0 - 196.0 * np.exp(-t))))
    return from_arrays(t, columns)


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def test_plot_all_writes_three_pngs(tmp_path):
    out = tmp_path / "nested" / "results"
    paths = plot_all(spiral(), out, title="co-simulation, h = 0.05 s, gauss-seidel")
    assert [p.name for p in paths] == list(FIGURE_FILES) == ["trajectory.png", "errors.png", "controls.png"]
    sizes = {}
    for path in paths:
        assert path.parent == out
        assert path.stat().st_size > 30_000  # drawn, not blank
        sizes[path.name] = png_size(path)
    assert sizes == {
        "trajectory.png": (round(11.0 * DPI), round(5.2 * DPI)),
        "errors.png": (round(8.5 * DPI), round(8.0 * DPI)),
        "controls.png": (round(11.0 * DPI), round(7.0 * DPI)),
    }


def test_trajectory_is_ned_with_z_down_and_marked_ends():
    result = spiral()
    figure = trajectory_figure(result)
    ax3, plan = figure.axes[:2]
    assert ax3.name == "3d"
    assert ax3.zaxis_inverted()
    assert "east" in ax3.get_xlabel() and "north" in ax3.get_ylabel() and "down" in ax3.get_zlabel()
    assert all("[m]" in label for label in (ax3.get_xlabel(), ax3.get_ylabel(), ax3.get_zlabel()))
    # the 3-D box follows the data: 40 m across, 30 m deep
    aspect = ax3.get_box_aspect()
    assert aspect[2] / aspect[0] == pytest.approx(30.0 / (np.ptp(result["plant.eta.y"])), rel=0.05)
    labels = [text.get_text() for text in plan.get_legend().get_texts()]
    assert labels == ["vehicle p", "reference p_d", "start (t = 0 s)", "end (t = 300 s)"]
    vehicle = plan.lines[1]
    np.testing.assert_array_equal(vehicle.get_xdata(), result["plant.eta.y"])
    np.testing.assert_array_equal(vehicle.get_ydata(), result["plant.eta.x"])


def test_errors_figure_has_log_norm_and_thresholds():
    result = spiral()
    figure = errors_figure(result)
    norm_axes, components, steady = figure.axes[:3]
    assert norm_axes.get_yscale() == "log"
    horizontal = sorted(
        line.get_ydata()[0] for line in norm_axes.lines if np.ptp(np.asarray(line.get_ydata(), float)) == 0
    )
    assert horizontal == [0.01, 0.1]
    assert "final |e| = 0.0337 m" in norm_axes.get_title()
    assert [line.get_label() for line in components.lines[:3]] == ["e_x", "e_y", "e_z"]
    assert steady.get_xlim() == (100.0, 300.0)


def test_controls_figure_units_and_steady_state_means():
    figure = controls_figure(spiral())
    left = [ax for ax in figure.axes if ax.get_ylabel()]
    assert [ax.get_ylabel() for ax in left] == ["X [N]", "M [N m]", "N [N m]"]
    assert "peak |X| = 680.2 N" in left[0].get_title(loc="left")
    zoom_x = figure.axes[1]
    assert zoom_x.get_title(loc="left") == "t ≥ 100 s: mean X (dashed) = 66.2 N"
    assert zoom_x.get_xlim() == (100.0, 300.0)


def test_short_run_has_no_steady_state_panels(tmp_path):
    result = spiral(stop=60.0, bias=0.0)
    assert len(errors_figure(result).axes) == 2
    assert len(controls_figure(result).axes) == 3
    paths = plot_all(result, tmp_path)
    assert png_size(paths[1]) == (round(8.5 * DPI), round(6.0 * DPI))
    assert png_size(paths[2]) == (round(7.5 * DPI), round(7.0 * DPI))


def test_missing_columns_and_empty_results_are_errors(tmp_path):
    result = spiral(stop=5.0)
    no_tau = result[[n for n in result.dtype.names if n != "controller.tau.N"]]
    with pytest.raises(MissingColumnsError, match="controller.tau.N"):
        plot_all(no_tau, tmp_path)
    assert not any(tmp_path.iterdir())
    with pytest.raises(ResultsError, match="no rows"):
        trajectory_figure(result[:0])


def test_plotting_does_not_import_pyplot(tmp_path):
    script = (
        "import sys\n"
        "import numpy as np\n"
        "from cosim.spiral.figures import plot_all\n"
        "from cosim.engine.results import from_arrays\n"
        "from cosim.spiral.summary import POSITION_COLUMNS, REFERENCE_COLUMNS, TAU_COLUMNS\n"
        "t = np.linspace(0.0, 10.0, 51)\n"
        "r = from_arrays(t, {n: np.sin(t + i) for i, n in enumerate(POSITION_COLUMNS + REFERENCE_COLUMNS"
        " + TAU_COLUMNS)})\n"
        f"paths = plot_all(r, {str(tmp_path)!r})\n"
        "print(len(paths), 'matplotlib.pyplot' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["3", "False"]

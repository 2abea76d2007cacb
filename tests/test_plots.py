"""Figures: three PNGs of the expected size and content, drawn without pyplot."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.lines import Line2D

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


@pytest.mark.slow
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


# --------------------------------------------------------- what the figures say about themselves


def with_roll_drift(result: np.ndarray) -> np.ndarray:
    """The synthetic run with the 6-DOF roll drift: phi grows at 0.005 rad/s, and the turning
    moment moves from N to M as it does (M ~ sin(phi), N ~ cos(phi))."""
    t = result["time"]
    phi = 0.005 * t
    columns = {name: result[name] for name in result.dtype.names[1:]}
    columns["plant.eta.phi"] = phi
    columns["controller.tau.M"] = result["controller.tau.M"] + 2.6 * np.sin(phi)
    columns["controller.tau.N"] = result["controller.tau.N"] - 1.0 + 1.0 * np.cos(phi)
    return from_arrays(t, columns)


def legend_labels(ax) -> list[str]:
    return [text.get_text() for text in ax.get_legend().get_texts()]


def test_controls_figure_says_that_m_and_n_drift_with_the_roll_angle():
    figure = controls_figure(with_roll_drift(spiral()))
    zoom_x, zoom_m, zoom_n = figure.axes[1], figure.axes[3], figure.axes[5]
    assert zoom_x.get_title(loc="left") == "t ≥ 100 s: mean X (dashed) = 66.2 N"  # X is steady
    assert zoom_m.get_title(loc="left") == "t ≥ 100 s: M not steady, 1.25 → 2.59 N m"
    assert zoom_n.get_title(loc="left").startswith("t ≥ 100 s: N not steady, ")
    heading = figure.get_suptitle()
    assert "roll angle φ drifts from 0.5 to 1.5 rad" in heading and "M and N drift with it" in heading
    assert "docs/model.md" in heading


def test_controls_figure_without_drift_offers_the_means():
    figure = controls_figure(spiral())  # no roll column, M and N settle
    titles = [figure.axes[i].get_title(loc="left") for i in (1, 3, 5)]
    assert all(": mean " in title and "not steady" not in title for title in titles)
    assert "drifts" not in figure.get_suptitle()


def test_controls_legend_explains_the_shading_and_the_dashed_mean():
    figure = controls_figure(spiral())
    assert legend_labels(figure.axes[0]) == ["zero", "t ≥ 100 s (zoomed on the right)", "mean over t ≥ 100 s"]
    short = controls_figure(spiral(stop=60.0, bias=0.0))
    assert legend_labels(short.axes[0]) == ["zero"]  # no shading, no mean: nothing else to explain


def test_errors_legend_explains_thresholds_and_settle_lines():
    labels = legend_labels(errors_figure(spiral()).axes[0])
    assert labels == ["|e|", "|e| = 10 cm", "settle time (|e| stays below from then on)", "|e| = 1 cm"]


def test_trajectory_legend_explains_filled_and_hollow_markers():
    legend = trajectory_figure(spiral()).axes[1].get_legend()
    assert legend.get_title().get_text() == "markers: vehicle filled, reference hollow"
    drawn = [line for line in legend.findobj(Line2D) if line.get_marker() in ("o", "s")]
    # start and end each shown twice: the vehicle's filled marker and the reference's hollow one
    assert [(line.get_marker(), line.get_markerfacecolor() == "none") for line in drawn] == [
        ("o", False), ("o", True), ("s", False), ("s", True)]


def sweep_rows(stop_time: float) -> list[dict]:
    """Rows of a 4 x 2 sweep over step and reference.radius, as the case store holds them."""
    rows = []
    for h in (0.02, 0.05, 0.1, 0.2):
        for radius in (20.0, 30.0):
            error = 0.67 * h * radius / 20.0
            rows.append({"status": "ok", "step": h, "reference.radius": radius, "final_error_m": error,
                         "max_error_after_100s_m": error if stop_time >= 100 else None,
                         "settle_time_10cm_s": 20.0 + 10.0 * h, "settle_time_1cm_s": None,
                         "peak_abs_tau.X": 680.0})
    rows.append({"status": "failed", "step": 0.5, "reference.radius": 20.0})
    return rows


def test_sweep_figures_label_both_axes_with_units(tmp_path, monkeypatch):
    from cosim.spiral import figures as figure_module
    from cosim.studies import report as sweep_report

    figures = []
    monkeypatch.setattr(figure_module, "save_figure", lambda figure, path: figures.append(figure) or Path(path))
    paths = sweep_report.sweep_figures(sweep_rows(300.0), ["step", "reference.radius"], tmp_path,
                                       {"reference.radius": "m"})
    assert [p.name for p in paths] == ["metrics_vs_step.png", "metrics_vs_reference.radius.png"]
    by_step, by_radius = figures
    assert [ax.get_xlabel() for ax in by_step.axes] == ["step [s]"] * 4
    assert [ax.get_xlabel() for ax in by_radius.axes] == ["reference.radius [m]"] * 4
    assert [ax.get_ylabel() for ax in by_step.axes] == [
        "|e| at the stop time [m]", "max |e| for t >= 100 s [m]", "|e| < 10 cm from [s]", "peak |X| [N]"]
    # the legend names the other parameter's values with their unit, and says what a marker is
    legend = by_step.axes[0].get_legend()
    assert legend.get_title().get_text() == "each marker: one case"
    assert legend_labels(by_step.axes[0]) == ["reference.radius = 20 m", "reference.radius = 30 m"]
    assert legend_labels(by_radius.axes[0])[0] == "step = 0.02 s"


def test_sweep_figures_of_a_short_run_have_no_empty_panel(tmp_path, monkeypatch):
    from cosim.spiral import figures as figure_module
    from cosim.studies import report as sweep_report

    figures = []
    monkeypatch.setattr(figure_module, "save_figure", lambda figure, path: figures.append(figure) or Path(path))
    sweep_report.sweep_figures(sweep_rows(60.0), ["step"], tmp_path)
    (figure,) = figures
    assert len(figure.axes) == 3  # no "max |e| for t >= 100 s" panel: no case ran that long
    assert "max |e| for t >= 100 s [m]" not in [ax.get_ylabel() for ax in figure.axes]
    for ax in figure.axes:
        assert ax.lines or ax.collections, ax.get_ylabel()
    assert legend_labels(figure.axes[0]) == ["successful cases"]


def test_sweep_parameter_units_come_from_the_fmus(fmu_dir):
    from cosim.spiral.scenario import spiral_system
    from cosim.studies.report import parameter_units

    units = parameter_units(spiral_system(fmu_dir), ["step", "reference.radius", "controller.K.x", "plant.m", "nope"])
    assert units == {"step": "s", "reference.radius": "m", "controller.K.x": "1/s", "plant.m": "kg"}


def test_insensitivity_figure_labels_units_and_every_marker(tmp_path, monkeypatch):
    from cosim.studies import insensitivity

    figures = []
    monkeypatch.setattr("cosim.spiral.figures.save_figure", lambda figure, path: figures.append(figure) or Path(path))
    rows = [{insensitivity.SCALE: s, "reference_max_error_m": 1e-3 * (3.3 * s + 1e-4),
             "cosim_max_error_m": 1e-3 * (33.5 + 0.1 * s), "predicted_cosim_max_error_m": 1e-3 * (33.5 + 0.1 * s),
             "sum_of_biases_m": 1e-3 * (33.5 + 3.3 * s)} for s in (0.0, 1.0, 3.0)]
    insensitivity.insensitivity_figure(rows, tmp_path / "insensitivity.png", 0.05)
    (figure,) = figures
    left, right = figure.axes
    for ax in (left, right):
        assert "[1]" in ax.get_xlabel() and ax.get_ylabel().endswith("[mm]")
        # every drawn line and marker has a legend entry
        assert len(legend_labels(ax)) == len(ax.lines) and all(legend_labels(ax))
    assert "docs/control.md" in legend_labels(left)[1]


def in_a_current(result: np.ndarray, v_n, v_e, estimate: bool = True) -> np.ndarray:
    """``result`` with the current component's columns (north, east; arrays or numbers) and,
    with ``estimate``, the controller's estimate lagging it by 10 %."""
    t = result["time"]
    columns = {name: result[name] for name in result.dtype.names[1:]}
    north, east = np.broadcast_to(v_n, t.shape).astype(float), np.broadcast_to(v_e, t.shape).astype(float)
    columns |= {"current.v_c.x": north, "current.v_c.y": east, "current.v_c.z": np.zeros_like(t)}
    if estimate:
        columns |= {"controller.v_c_hat.x": 0.9 * north, "controller.v_c_hat.y": 0.9 * east}
    return from_arrays(t, columns)


def test_the_plan_view_shows_the_current_and_its_estimate():
    """A current of 0.5 m/s toward the east: a field of arrows of the current, the estimate's on
    top, both pointing east with the estimate's 90 % as long, their speeds and headings in the
    legend; in still water (zero current columns) neither, and the figure keeps its size."""
    figure = trajectory_figure(in_a_current(spiral(), 0.0, 0.5))
    plan = figure.axes[1]
    current, estimate = plan.collections[-2:]
    assert current.N == estimate.N == 16  # a 4 x 4 field
    assert np.all(current.U > 0) and np.all(current.V == 0) and np.allclose(estimate.U, 0.9 * current.U)
    labels = legend_labels(plan)
    assert labels[-2] == "current v_c: mean 0.5 m/s toward 90 deg"
    assert labels[-1] == "controller's estimate v_c_hat: mean over t >= 100 s 0.45 m/s toward 90 deg"
    still = trajectory_figure(in_a_current(spiral(), 0.0, 0.0))
    assert legend_labels(still.axes[1]) == ["vehicle p", "reference p_d", "start (t = 0 s)", "end (t = 300 s)"]
    assert tuple(still.get_size_inches()) == (11.0, 5.2) and tuple(figure.get_size_inches()) == (11.0, 6.2)


def test_a_varying_current_gives_its_range_of_speeds():
    t = spiral()["time"]
    speed = 0.3 + 0.1 * np.sin(2 * np.pi * t / 300.0)
    figure = trajectory_figure(in_a_current(spiral(), speed * np.cos(t / 100.0), speed * np.sin(t / 100.0),
                                            estimate=False))
    (label,) = legend_labels(figure.axes[1])[-1:]
    assert label.startswith("current v_c: mean ") and "(speed 0.2 to 0.4 m/s)" in label


# ------------------------------------------------------------- fixed layouts, and what they cost


def layout_problems(figure) -> list[str]:
    """Axes (with their tick labels, labels, titles and legends) that leave the figure or overlap
    another's, and figure texts that overlap an axes: what a layout engine would have prevented."""
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    page = figure.bbox
    boxes = [(ax, ax.get_tightbbox(renderer)) for ax in figure.axes if ax.get_label() != "<colorbar>"]
    problems = []
    for ax, box in boxes:
        if box.x0 < page.x0 - 1 or box.y0 < page.y0 - 1 or box.x1 > page.x1 + 1 or box.y1 > page.y1 + 1:
            problems.append(f"{ax.get_ylabel() or ax.get_title()!r} leaves the figure: {box} in {page}")
    for i, (a, box_a) in enumerate(boxes):
        for b, box_b in boxes[i + 1:]:
            if a.name == b.name == "rectilinear" and box_a.overlaps(box_b):
                overlap = box_a.intersection(box_a, box_b)
                if overlap is not None and overlap.width > 2 and overlap.height > 2:
                    problems.append(f"{a.get_ylabel()!r} and {b.get_ylabel()!r} overlap by {overlap}")
    for text in {figure._suptitle, *figure.texts} - {None}:
        if not text.get_text():
            continue
        extent = text.get_window_extent(renderer)
        for ax in figure.axes:
            if extent.overlaps(ax.get_window_extent(renderer)):
                problems.append(f"the figure text {text.get_text()[:40]!r} covers an axes")
    return problems


@pytest.mark.parametrize("make", [trajectory_figure, errors_figure, controls_figure])
@pytest.mark.parametrize("stop", [300.0, 60.0])
def test_the_fixed_layouts_keep_every_text_inside_and_apart(make, stop):
    figure = make(with_roll_drift(spiral(stop=stop)), title="co-simulation, h = 0.05 s, gauss-seidel; plant.m = 250")
    assert figure.get_layout_engine() is None  # nothing to measure when it is drawn
    assert layout_problems(figure) == []


def test_the_fixed_layouts_hold_in_a_current_and_for_a_mission():
    from cosim.spiral.figures import mission_trajectory_figure

    assert layout_problems(trajectory_figure(in_a_current(spiral(), 0.1, 0.5))) == []
    waypoints = [(0.0, 20.0, 0.0), (20.0, 0.0, 10.0), (0.0, -20.0, 20.0)]
    assert layout_problems(mission_trajectory_figure(spiral(), waypoints=waypoints, title="mission")) == []


def test_log_axes_are_labelled_without_mathtext():
    figure = errors_figure(spiral())
    figure.canvas.draw()
    labels = [t.get_text() for t in figure.axes[0].get_yticklabels() if t.get_text()]
    assert "10⁻²" in labels and "10⁰" in labels and not any("$" in label for label in labels)
    zoom = figure.axes[2]  # the steady-state components of 0.0335 m: in mm, no offset text
    assert zoom.get_ylabel() == "e [mm]" and zoom.yaxis.get_offset_text().get_text() == ""


def random_sample_rows(n: int = 24) -> list[dict]:
    """Random samples of the plant's surge damping and mass: no two share a value."""
    generator = np.random.default_rng(1)
    rows = []
    for x_u, m in zip(generator.uniform(-80.0, -60.0, n), generator.uniform(150.0, 250.0, n)):
        rows.append({"status": "ok", "step_s": 0.05, "plant.X_u": x_u, "plant.m": m,
                     "final_error_m": 0.19 + 0.01 * (-60.0 - x_u), "max_error_after_100s_m": 0.2 + 0.01 * (-60.0 - x_u),
                     "settle_time_10cm_s": None, "peak_abs_tau.X": 600.0 + m})
    return rows


def sweep_figures_of(rows, names, tmp_path, monkeypatch, **kwargs):
    from cosim.spiral import figures as figure_module
    from cosim.studies import report as sweep_report

    figures = []
    monkeypatch.setattr(figure_module, "save_figure", lambda figure, path: figures.append(figure) or Path(path))
    sweep_report.sweep_figures(rows, names, tmp_path, **kwargs)
    return figures


def test_random_samples_are_one_series_on_linear_axes_coloured_by_the_other_parameter(tmp_path, monkeypatch):
    by_damping, _ = sweep_figures_of(random_sample_rows(), ["plant.X_u", "plant.m"], tmp_path, monkeypatch,
                                     units={"plant.X_u": "kg/s", "plant.m": "kg"})
    panels = [ax for ax in by_damping.axes if ax.get_label() != "<colorbar>"]
    bars = [ax for ax in by_damping.axes if ax.get_label() == "<colorbar>"]
    assert len(panels) == 3 == len(bars)  # no settle-time panel: no case settled below 10 cm
    assert all(ax.get_xscale() == ax.get_yscale() == "linear" for ax in panels)  # 0.19 to 0.39 m: linear
    assert all(len(ax.collections) == 1 for ax in panels)  # one set of points, not one colour per sample
    assert bars[0].get_ylabel() == "colour: plant.m [kg]"
    assert legend_labels(panels[0]) == ["successful cases"]
    [note] = [t.get_text() for t in by_damping.texts if t is not by_damping._suptitle]
    assert note == "no panel for |e| < 10 cm from: no case stays below 10 cm (settled: never)"
    assert layout_problems(by_damping) == []


def test_the_settle_time_panel_is_no_narrower_than_the_step_and_lines_stay_apart(tmp_path, monkeypatch):
    rows = [{**r, "step_s": r["step"], "settle_time_10cm_s": 20.55 + (0.05 if r["step"] == 0.2 else 0.0)}
            for r in sweep_rows(300.0)]
    by_step, _ = sweep_figures_of(rows, ["step", "reference.radius"], tmp_path, monkeypatch,
                                  units={"reference.radius": "m"}, subtitle="controller: default = the defaults")
    settle = by_step.axes[2]
    low, high = settle.get_ylim()
    assert high - low >= 2 * 0.2  # the largest step of the cases
    lines = by_step.axes[0].lines
    assert len({(line.get_marker(), line.get_linestyle()) for line in lines}) == len(lines) == 2
    assert by_step.get_suptitle().endswith("\ncontroller: default = the defaults")
    labels = legend_labels(by_step.axes[0])
    assert len(labels) == len(set(labels)) == 2
    assert all(ax.get_xscale() == "linear" for ax in by_step.axes)  # steps 0.02 to 0.2: a factor of 10
    assert [t for t in by_step.texts if t is not by_step._suptitle] == [] and layout_problems(by_step) == []


def test_sweep_table_says_never_and_n_a_as_run_does():
    from cosim.studies.report import summary_table

    rows = [{"status": "ok", "step": 0.05, "final_error_m": 1e-3, "max_error_after_100s_m": None,
             "settle_time_10cm_s": 20.5, "settle_time_1cm_s": None, "peak_abs_tau.X": 680.0},
            {"status": "failed", "step": 0.5, "error": "diverged", "case_id": "c1"}]
    lines = summary_table(rows, ["step"]).splitlines()
    ok, failed = lines[3].split(), lines[4].split()
    assert ok == ["0.05", "ok", "0.001", "n/a", "20.5", "never", "680"]
    assert failed == ["0.5", "failed", "-", "-", "-", "-", "-"]

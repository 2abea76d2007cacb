"""The committed figures of the README and the docs are the code's: ``docs/figures/figures.json``
records the numbers each one shows (``python docs/make_figures.py`` draws them and writes it),
and the default run made again here must give the same numbers."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / "docs" / "figures"


def _load_script():
    spec = importlib.util.spec_from_file_location("make_figures", ROOT / "docs" / "make_figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_figures = _load_script()


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads((FIGURES / make_figures.RECORD).read_text())


@pytest.fixture(scope="module")
def default_summary(spiral_ssp, tmp_path_factory) -> dict:
    """summary.json of ``auv-cosim run`` with the defaults, run by this code."""
    summary, _ = make_figures.default_run(tmp_path_factory.mktemp("default-run"), spiral_ssp, plot=False)
    return summary


def test_every_figure_the_docs_show_is_recorded_and_committed(recorded):
    shown = set()
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        shown |= {Path(link).name for link in re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", page.read_text())}
    assert shown == set(recorded["figures"]) == {path.name for path in FIGURES.glob("*.png")}
    assert shown == {"trajectory.png", "errors.png", "controls.png", "sampling.png"}


def test_the_committed_figures_show_what_the_default_run_gives(recorded, default_summary):
    produced = make_figures.shown_by_run(default_summary)
    for name, shows in produced.items():
        assert make_figures.differences(recorded["figures"][name]["shows"], shows, f"{name}: ") == [], (
            f"docs/figures/{name} is stale: run python docs/make_figures.py")


def test_the_sampling_figure_has_the_default_run_at_its_step(recorded, default_summary):
    """The study's case at the default step with the compensation on is the default run."""
    rows = recorded["figures"]["sampling.png"]["shows"]["rows"]
    [row] = [r for r in rows if r["step_s"] == default_summary["step_s"] and r["compensate_sampling"] is True]
    assert row["final_error_m"] == pytest.approx(default_summary["final_error_m"], rel=make_figures.TOLERANCE)
    assert {r["step_s"] for r in rows} == {None, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5}


def test_the_readme_prints_the_recorded_default_run(recorded):
    """The README's sample output of ``auv-cosim run`` is the run the figures show."""
    text = (ROOT / "README.md").read_text()
    start = text.index(make_figures.README_ANCHOR) + len(make_figures.README_ANCHOR)
    block = text[start:text.index("```", start)]
    errors = recorded["figures"]["errors.png"]["shows"]
    peak = recorded["figures"]["controls.png"]["shows"]["peak_abs_tau"]
    for label, value in (("final error", errors["final_error_m"]),
                         ("max error after 100 s", errors["max_error_after_100s_m"]),
                         ("settled below 10 cm at", errors["settle_time_10cm_s"]),
                         ("settled below 1 cm at", errors["settle_time_1cm_s"])):
        assert re.search(rf"{re.escape(label)}\s+{re.escape(format(value, '.6g'))} ", block), (label, block)
    assert f"{peak['X']:.4g} N, {peak['M']:.4g} N m, {peak['N']:.4g} N m" in block


def test_a_stale_figure_is_told_apart_from_rounding():
    recorded = {"final_error_m": 2.5941150431318008e-06, "settle_time_1cm_s": 32.1, "peak_abs_tau": {"X": 680.09}}
    assert make_figures.differences(recorded, json.loads(json.dumps(recorded))) == []
    assert make_figures.differences(recorded, {**recorded, "final_error_m": 2.5941150431318008e-06 * (1 + 1e-9)}) == []
    stale = {**recorded, "final_error_m": 0.0335, "peak_abs_tau": {"X": 680.09 * (1 + 1e-5)}}
    found = make_figures.differences(recorded, stale)
    assert len(found) == 2 and found[0].startswith("final_error_m: recorded 2.59") and "peak_abs_tau.X" in found[1]
    assert make_figures.differences({"settle_time_1cm_s": 32.1}, {"settle_time_1cm_s": None}) == [
        "settle_time_1cm_s: recorded 32.1, produced None"]


def test_the_script_says_what_it_does():
    done = subprocess.run([sys.executable, str(ROOT / "docs" / "make_figures.py"), "--help"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0 and "--system" in done.stdout and "docs/figures" in done.stdout

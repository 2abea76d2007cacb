"""Missions on the command line, end to end with the real FMUs: ``auv-cosim mission`` writes
tables, ``run``/``reference``/``sweep``/``study montecarlo --waypoints`` fly them; the summary's
legs/turns metrics, the provenance of the table, the figures, and every refusal."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import shutil

import numpy as np
import pytest

from controller.mission import MissionSettings, WaypointTrajectory, format_waypoints, read_waypoints
from controller.survey import LawnmowerSurvey, depth_profile, transect
from cosim.cli.commands import main
from cosim.engine.results import from_arrays, read_csv, write_csv
from cosim.spiral.build import build_cache_dir
from cosim.spiral.mission import START_OFFSET_M, WaypointTable, prepare_mission
from cosim.spiral.scenario import spiral_system
from cosim.spiral.summary import (MISSION_KEY, POSITION_COLUMNS, REFERENCE_COLUMNS, SEGMENT_COLUMN, TAU_COLUMNS,
                                  summarize, summarize_csv)
from cosim.ssp.archive import read_system, write_ssp

SURVEY = ["--lines", 4, "--length", 100, "--spacing", 20, "--depth", 10]
TRANSECT = ["--length", 200, "--depth", 20, "--surface-depth", 2, "--angle", 15]


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def cache(fmu_dir, tmp_path_factory):
    """A build cache holding the session's FMUs, so that ``run --waypoints`` without ``--system``
    finds this version's spiral.ssp and WaypointReference.fmu there."""
    root = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("AUV_COSIM_CACHE", str(root))
        shutil.copytree(fmu_dir, build_cache_dir())
        yield root


@pytest.fixture(scope="module")
def tables(tmp_path_factory) -> dict[str, object]:
    folder = tmp_path_factory.mktemp("tables")
    assert main(["mission", "survey", *map(str, SURVEY), "--out", str(folder / "survey.csv")]) == 0
    assert main(["mission", "transect", *map(str, TRANSECT), "--out", str(folder / "transect.csv")]) == 0
    return {"survey": folder / "survey.csv", "transect": folder / "transect.csv"}


@pytest.fixture(scope="module")
def survey_run(cache, tables, tmp_path_factory):
    """``auv-cosim run --waypoints survey.csv`` (the table of ``mission survey``): its folder and stdout."""
    out = tmp_path_factory.mktemp("survey_run")
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["run", "--waypoints", str(tables["survey"]), "--out", str(out)])
    assert code == 0, stderr.getvalue()
    return out, stdout.getvalue()


# ------------------------------------------------------------------ mission tables


def test_mission_survey_writes_the_survey_table(tables, tmp_path, capsys):
    want = LawnmowerSurvey(lines=4, line_length=100.0, spacing=20.0, depth=10.0).waypoints()
    assert read_waypoints(tables["survey"]) == want
    code, out, _ = run_cli(["mission", "survey", *SURVEY, "--origin", "50,-20", "--heading", 90, "--side", "left",
                            "--speed", 1.2, "--turn-radius", 9, "--out", tmp_path / "s.csv"], capsys)
    assert code == 0
    settings = MissionSettings(turn_radius=9.0)
    want = LawnmowerSurvey(lines=4, line_length=100.0, spacing=20.0, depth=10.0, origin=(50.0, -20.0),
                           heading=math.pi / 2, side="left", speed=1.2).waypoints(settings)
    got = read_waypoints(tmp_path / "s.csv")
    assert got == want and all(w.speed == 1.2 for w in got[:-1])
    duration = WaypointTrajectory(want, settings).end_time
    assert f"{duration:.6g} s from rest to the last waypoint" in out
    assert f"auv-cosim run --waypoints {tmp_path / 's.csv'} --param reference.turn_radius=9.0" in out


def test_mission_transect_and_profile_write_their_tables(tables, tmp_path, capsys):
    want = transect(length=200.0, depth=20.0, surface_depth=2.0, flight_path_angle=math.radians(15.0))
    assert read_waypoints(tables["transect"]) == want
    (tmp_path / "track.csv").write_text("x,y,z\n0,0,2\n300,0,30\n300,300,30\n")
    code, out, _ = run_cli(["mission", "profile", "--waypoints", tmp_path / "track.csv", "--angle", 10,
                            "--out", tmp_path / "p.csv"], capsys)
    assert code == 0, out
    rows = read_waypoints(tmp_path / "p.csv")
    assert rows == depth_profile([(0, 0, 2), (300, 0, 30), (300, 300, 30)], math.radians(10.0))
    assert len(rows) == 4 and rows[1].z == 30.0 and rows[1].x == pytest.approx(28.0 / math.tan(math.radians(10.0)))


@pytest.mark.parametrize("args, lines", [
    (["survey", "--lines", 3, "--length", 100, "--spacing", 15, "--depth", 10],
     ["the survey cannot be flown: 1 problem",
      "spacing 15 m is less than 2 turn_radius = 20 m: the U-turns between the lines do not fit"]),
    (["survey", *SURVEY, "--speed", 3.5],
     ["the survey cannot be flown: 10 problems",
      "leg 6 (waypoints 6 to 7): its speed 3.5 m/s is above the 3.06165 m/s the propeller holds",
      "turn at waypoints 5 to 6 (radius down to 8.557 m at 3.5 m/s) needs a yaw rate of 0.409 rad/s and "
      "|N| = 373.7 N m in the steady-turn balance, above tau_max.N = 100 N m"]),
    (["transect", "--length", 200, "--depth", 20, "--surface-depth", 2, "--angle", 65],
     ["the transect cannot be flown: 2 problems",
      "leg 0 (waypoints 0 to 1) dives at 65 deg, not less than the pitch limit theta_max = 60 deg",
      "leg 2 (waypoints 2 to 3) climbs at 65 deg, not less than the pitch limit theta_max = 60 deg"]),
    (["survey", *SURVEY, "--origin", "1,x"], ["--origin '1,x': expected two numbers X,Y (m)"]),
    (["survey", *SURVEY, "--turn-radius", -1], ["--turn-radius: mission parameter turn_radius must be > 0, got -1.0"]),
    (["survey", "--lines", 4, "--length", -5, "--spacing", 20, "--depth", 10],
     ["--length: survey parameter line_length must be > 0, got -5.0"]),
    (["transect", "--length", 200, "--depth", 20, "--surface-depth", 2, "--angle", 90],
     ["--angle: transect parameter flight_path_angle must be < pi/2 rad (90 deg)"]),
])
def test_a_table_that_cannot_be_flown_is_not_written(args, lines, tmp_path, capsys):
    code, out, err = run_cli(["mission", *args, "--out", tmp_path / "m.csv"], capsys)
    assert code == 1 and out == "" and not (tmp_path / "m.csv").exists()
    for line in lines:
        assert line in err
    first, *rest = err.splitlines()
    assert first.startswith("auv-cosim mission: error: ")
    assert all(r.startswith("    ") for r in rest)  # one line per problem


# ------------------------------------------------------------------- run --waypoints


@pytest.mark.slow
def test_run_waypoints_flies_the_survey_within_its_targets(survey_run, tables):
    """The survey through the FMUs (h = 0.05 s, Gauss-Seidel, default controller), started at
    rest 3 m to port of waypoint 0: 0.287 mm after 100 s (in the U-turns), 0.195 mm on the legs
    (without the command feed-forward 1.67 cm and 0.71 cm)."""
    out, stdout = survey_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    mission = summary[MISSION_KEY]
    legs, turns = mission["legs"], mission["turns"]
    assert summary["max_error_after_100s_m"] <= 0.03 and legs["max_error_after_100s_m"] <= 0.01
    assert summary["max_error_after_100s_m"] == pytest.approx(0.000287, abs=5e-6)
    assert turns["max_error_after_100s_m"] == summary["max_error_after_100s_m"]
    assert legs["max_error_after_100s_m"] == pytest.approx(0.000195, abs=5e-6)
    assert legs["rms_error_after_100s_m"] < legs["max_error_after_100s_m"] / 3
    assert turns["rms_error_after_100s_m"] == pytest.approx(0.000185, abs=5e-6)
    # the stop time is the mission's: the first step past the last waypoint (580.0456 s)
    trajectory = WaypointTrajectory(read_waypoints(tables["survey"]))
    assert summary["stop_time_s"] == 580.05 and summary["steps"] == 11601
    assert mission["last_waypoint_time_s"] == pytest.approx(580.05) and mission["last_waypoint_error_m"] < 1e-6
    record = summary["provenance"]["mission"]
    assert record["waypoints_file"] == {"path": str(tables["survey"].resolve()),
                                        "sha256": hashlib.sha256(tables["survey"].read_bytes()).hexdigest()}
    assert record["table"] == format_waypoints(trajectory.waypoints)
    assert record["duration_s"] == pytest.approx(trajectory.end_time, abs=1e-12)
    for line in ("co-simulated the mission", "11601 steps of 0.05 s",
                 "    on the legs (max, RMS)     0.000194", "    in the turns (max, RMS)    0.000286",
                 "  last waypoint passed at      580.05 s, |e| = "):
        assert line in stdout
    lines = stdout.splitlines()
    assert lines.index(next(l for l in lines if "on the legs" in l)) == 3  # right under the max error


def test_run_waypoints_starts_the_vehicle_at_rest_to_port_of_the_first_waypoint(survey_run):
    out, _ = survey_run
    result = read_csv(out / "results.csv", ["plant.eta.x", "plant.eta.y", "plant.eta.z", "plant.eta.psi",
                                            "plant.nu.u", SEGMENT_COLUMN])
    first = result[0]
    assert (first["plant.eta.x"], first["plant.eta.y"], first["plant.eta.z"]) == (0.0, -START_OFFSET_M, 10.0)
    assert first["plant.eta.psi"] == 0.0 and first["plant.nu.u"] == 0.0
    segment = result[SEGMENT_COLUMN]
    assert segment[0] == 0.0 and segment[-1] == 2.0 and np.count_nonzero(np.diff(segment) != 0) == 7


def test_run_waypoints_writes_the_mission_figures(survey_run, tables):
    """A mission's trajectory figure is the plan view and the depth profile with the waypoints
    numbered; its error figure shades the three U-turns and gives legs and turns in its title."""
    from matplotlib.patches import Polygon, Rectangle

    from cosim.spiral.figures import errors_figure, mission_trajectory_figure, trajectory_figure

    out, _ = survey_run
    for name in ("trajectory.png", "errors.png", "controls.png"):
        assert (out / name).stat().st_size > 10_000
    result = read_csv(out / "results.csv")
    rows = read_waypoints(tables["survey"])
    figure = mission_trajectory_figure(result, waypoints=rows)
    plan, depth = figure.axes
    assert [plan.get_title(), depth.get_title()] == ["plan view", "depth profile"]
    assert [t.get_text() for t in plan.texts] == [str(i) for i in range(len(rows))]
    assert depth.yaxis_inverted() and depth.get_xlabel() == "time t [s]"
    errors = errors_figure(result)
    assert "max |e| for t ≥ 100 s: legs 0.000195 m, turns 0.000287 m" in errors.axes[0].get_title()
    spans = [p for p in errors.axes[0].patches if isinstance(p, (Polygon, Rectangle))]
    assert len(spans) == 3  # the three U-turns
    spiral = trajectory_figure(result)  # the spiral's figure is not the mission's
    assert spiral.axes[0].name == "3d"


def test_run_system_flies_a_mission_ssp_like_run_waypoints(survey_run, fmu_dir, tables, tmp_path, capsys):
    """A user's system file whose reference is a WaypointReference (the table a String binding)
    runs with run --system: the same run as --waypoints, with the system's own stop time."""
    table = WaypointTable.read(tables["survey"])
    mission = prepare_mission(spiral_system(fmu_dir), table, (), fmu_dir / "WaypointReference.fmu")
    ssp = write_ssp(mission.system, tmp_path / "survey.ssp")
    assert read_system(ssp).component("reference").parameters["waypoints"] == table.text
    code, out, err = run_cli(["run", "--system", ssp, "--stop-time", 580.05, "--out", tmp_path / "r", "--no-plot"],
                             capsys)
    assert code == 0, err
    want = read_csv(survey_run[0] / "results.csv")
    got = read_csv(tmp_path / "r" / "results.csv")
    assert all(np.array_equal(got[c], want[c]) for c in want.dtype.names)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["provenance"]["mission"]["waypoints_file"] is None
    assert summary[MISSION_KEY]["legs"] == json.loads((survey_run[0] / "summary.json").read_text())[MISSION_KEY]["legs"]


@pytest.mark.slow
def test_a_mission_system_without_a_stop_time_runs_to_the_mission_end(fmu_dir, tables, tmp_path, capsys):
    from dataclasses import replace

    mission = prepare_mission(spiral_system(fmu_dir), WaypointTable.read(tables["transect"]), (),
                              fmu_dir / "WaypointReference.fmu")
    ssp = write_ssp(replace(mission.system, stop_time=None), tmp_path / "transect.ssp")
    code, out, err = run_cli(["run", "--system", ssp, "--out", tmp_path / "r", "--no-plot"], capsys)
    assert code == 0, err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["stop_time_s"] == 357.65  # the transect's end, 357.623 s, and one step
    assert summary["max_error_after_100s_m"] == pytest.approx(0.0000968, abs=3e-6)
    assert summary[MISSION_KEY]["legs"]["max_error_after_100s_m"] == pytest.approx(0.0000556, abs=3e-6)


@pytest.mark.slow
def test_reference_parameters_and_the_stop_time_change_the_run(fmu_dir, tables, tmp_path, capsys):
    """--param reference.speed=1.25 flies faster (the default stop time follows the mission),
    --stop-time overrides it; the spiral's parameter names are unknown to a mission."""
    code, out, err = run_cli(["run", "--system", fmu_dir / "spiral.ssp", "--replace",
                              f"reference={fmu_dir / 'WaypointReference.fmu'}", "--waypoints", tables["transect"],
                              "--param", "reference.speed=1.25", "--out", tmp_path / "fast", "--no-plot"], capsys)
    assert code == 0, err
    fast = WaypointTrajectory(read_waypoints(tables["transect"]), MissionSettings(speed=1.25))
    summary = json.loads((tmp_path / "fast" / "summary.json").read_text())
    assert summary["stop_time_s"] == pytest.approx(math.floor(fast.end_time / 0.05 + 1) * 0.05)
    assert summary["provenance"]["parameters"] == {"reference.speed": 1.25}
    code, out, err = run_cli(["run", "--system", fmu_dir / "spiral.ssp", "--replace",
                              f"reference={fmu_dir / 'WaypointReference.fmu'}", "--waypoints", tables["transect"],
                              "--stop-time", 50, "--out", tmp_path / "short", "--no-plot"], capsys)
    assert code == 0 and "last waypoint                not reached by the stop time" in out
    summary = json.loads((tmp_path / "short" / "summary.json").read_text())
    assert summary["stop_time_s"] == 50.0 and summary[MISSION_KEY]["last_waypoint_time_s"] is None
    code, _, err = run_cli(["run", "--system", fmu_dir / "spiral.ssp", "--replace",
                            f"reference={fmu_dir / 'WaypointReference.fmu'}", "--waypoints", tables["transect"],
                            "--param", "reference.radius=3", "--out", tmp_path / "x"], capsys)
    assert code == 1 and "unknown parameter 'radius' of 'reference'" in err and "reference.turn_radius" in err


@pytest.mark.parametrize("table, lines", [
    ("x,y,z,speed\n0,0,5,4.0\n100,0,5,1\n100,3,5\n200,3,80\n",
     ["auv-cosim run: error: the mission cannot be flown: 2 problems",
      "    leg 1 (waypoints 1 to 2) is 3 m long, but the turns at waypoint 1 (90 deg) and waypoint 2 (90 deg) need "
      "20 m of it with turn_radius = 10 m",
      "    leg 0 (waypoints 0 to 1): its speed 4 m/s is above the 3.06165 m/s the propeller holds"]),
    ("x,y,z\n0,0,5\n1,abc,5\n", ["m.csv: 1 problem", "    line 3: column y: 'abc' is not a number"]),
    ("x,y,z\n0,0,5\n", ["the mission cannot be flown: 1 problem", "    a mission needs at least two waypoints, got 1"]),
    (b"x,y,z\n0,0,\xff\n", ["not UTF-8 text (byte 10)"]),
    (b"x,y,z\n" + b"0,0,0\n" * (3 << 20), ["m.csv: 1 problem", "the waypoint table is larger than 16 MB"]),
])
def test_a_mission_that_cannot_be_flown_is_refused_before_anything_runs(table, lines, cache, tmp_path, capsys):
    path = tmp_path / "m.csv"
    path.write_bytes(table if isinstance(table, bytes) else table.encode())
    code, out, err = run_cli(["run", "--waypoints", path, "--out", tmp_path / "r"], capsys)
    assert code == 1 and out == "" and not (tmp_path / "r").exists()
    for line in lines:
        assert line in err


def test_the_mission_is_checked_against_the_controllers_limits(fmu_dir, tables, tmp_path, capsys):
    """controller.tau_max.N = 0.5 N m is below the 0.878 N m the survey's U-turns need: the
    reference takes the controller's limit unless its own is set."""
    base = ["run", "--system", fmu_dir / "spiral.ssp", "--replace", f"reference={fmu_dir / 'WaypointReference.fmu'}",
            "--waypoints", tables["survey"], "--param", "controller.tau_max.N=0.5", "--stop-time", 1, "--no-plot"]
    code, _, err = run_cli([*base, "--out", tmp_path / "a"], capsys)
    assert code == 1 and "the mission cannot be flown: 3 problems" in err
    assert "turn at waypoints 1 to 2 (radius down to 8.557 m at 1 m/s) needs a yaw rate of 0.05843 rad/s and " \
           "|N| = 0.8778 N m in the steady-turn balance, above tau_max.N = 0.5 N m" in err
    code, _, err = run_cli([*base, "--param", "reference.tau_max.N=100", "--out", tmp_path / "b"], capsys)
    assert code == 0, err


def test_a_reference_that_cannot_fly_tables_is_named(fmu_dir, tables, tmp_path, capsys):
    code, _, err = run_cli(["run", "--system", fmu_dir / "spiral.ssp", "--replace",
                            f"reference={fmu_dir / 'SpiralReference.fmu'}", "--waypoints", tables["survey"],
                            "--out", tmp_path / "r"], capsys)
    assert code == 1
    assert "the FMU of component 'reference' (SpiralReference.fmu) has no String parameter 'waypoints'" in err


# ------------------------------------------------- the continuous-time yardstick


@pytest.mark.slow
@pytest.mark.parametrize("name, worst, legs, agree", [("survey", 0.000215, 0.000184, 8e-5),
                                                      ("transect", 0.0000790, 0.0000521, 2e-5)])
def test_reference_waypoints_is_the_yardstick_of_run_waypoints(name, worst, legs, agree, cache, tables, tmp_path,
                                                               capsys):
    """The same mission in continuous time: survey 0.215 mm after 100 s, 0.184 mm on the legs;
    transect 0.079 and 0.052 mm. The co-simulation (the sampled controller at h = 0.05 s) is
    within ``agree`` of it, part by part: the sampling adds up to 0.072 mm in the survey's U-turns
    (0.287 mm), 0.018 mm to the transect (without the command feed-forward, when the errors were
    1.67 cm and 0.33 cm, the two agreed to 0.02 mm)."""
    summaries = {}
    for command in ("run", "reference"):
        code, out, err = run_cli([command, "--waypoints", tables[name], "--out", tmp_path / command, "--no-plot"],
                                 capsys)
        assert code == 0, err
        summaries[command] = json.loads((tmp_path / command / "summary.json").read_text())
    run, ref = summaries["run"], summaries["reference"]
    assert ref["algorithm"] == "reference" and ref["stop_time_s"] == run["stop_time_s"]
    assert ref["max_error_after_100s_m"] == pytest.approx(worst, abs=3e-6)
    assert ref[MISSION_KEY]["legs"]["max_error_after_100s_m"] == pytest.approx(legs, abs=3e-6)
    assert ref["max_error_after_100s_m"] < run["max_error_after_100s_m"] < ref["max_error_after_100s_m"] + agree
    for part in ("legs", "turns"):
        for key in ("max_error_after_100s_m", "rms_error_after_100s_m"):
            assert abs(ref[MISSION_KEY][part][key] - run[MISSION_KEY][part][key]) < agree, (part, key)
    assert ref[MISSION_KEY]["last_waypoint_time_s"] == run[MISSION_KEY]["last_waypoint_time_s"]
    assert ref["provenance"]["mission"]["table"] == run["provenance"]["mission"]["table"]


# ------------------------------------------------------------- sweeps and studies


@pytest.mark.slow
def test_sweep_and_montecarlo_fly_the_mission(cache, tables, tmp_path, capsys):
    from cosim.studies.store import read_cases

    code, out, err = run_cli(["sweep", "--waypoints", tables["transect"], "--vary", "reference.speed=0.9,1.1",
                              "--workers", 2, "--no-progress", "--no-plot", "--out", tmp_path / "sweep"], capsys)
    assert code == 0, err
    assert "mission.legs.max_error_after_100s_m" in out
    rows = {r["reference.speed"]: r for r in read_cases(tmp_path / "sweep")}
    assert all(r["status"] == "ok" and r["stop_time_s"] == 357.65 for r in rows.values())
    assert rows[0.9]["mission.last_waypoint_time_s"] is None  # slower: the nominal duration does not cover it
    assert rows[1.1]["mission.last_waypoint_time_s"] < 357.65
    assert rows[1.1]["mission.legs.max_error_after_100s_m"] < rows[1.1]["mission.turns.max_error_after_100s_m"] < 0.01
    code, out, err = run_cli(["study", "montecarlo", "--waypoints", tables["transect"], "--samples", 2,
                              "--workers", 2, "--no-progress", "--no-plot", "--out", tmp_path / "mc"], capsys)
    assert code == 0, err
    assert "max |e| on the legs, t >= 100 s" in out and "|e| at the last waypoint" in out
    cases = read_cases(tmp_path / "mc")
    start = WaypointTrajectory(read_waypoints(tables["transect"])).waypoints[0]
    for case in cases:  # drawn around the mission's start, 3 m to port of waypoint 0, within +-2 m
        assert abs(case["plant.eta0.y"] + 3.0) <= 2.0 and abs(case["plant.eta0.z"] - start.z) <= 2.0
        assert case["status"] == "ok" and case["mission.last_waypoint_time_s"] == pytest.approx(357.65)


# -------------------------------------------------------------------- the summary


def synthetic_mission(n: int = 401) -> np.ndarray:
    """200 s at 0.5 s: |e| = t/1000 m (along x), legs until 120 s, a turn to 160 s, a leg, and
    past the last waypoint from 190 s."""
    t = np.linspace(0.0, 200.0, n)
    segment = np.where(t < 120.0, 0.0, np.where(t < 160.0, 1.0, np.where(t < 190.0, 0.0, 2.0)))
    columns = {c: np.zeros(n) for c in POSITION_COLUMNS + REFERENCE_COLUMNS + TAU_COLUMNS}
    columns[POSITION_COLUMNS[0]] = t / 1000.0
    columns[SEGMENT_COLUMN] = segment
    return from_arrays(t, columns)


def test_the_mission_metrics_split_legs_and_turns_after_100_s(tmp_path):
    result = synthetic_mission()
    s = summarize(result, stop_time=200.0, step=0.5, algorithm="gauss-seidel", wall_time_s=0.0, steps=400)
    t = result["time"]
    legs = (t >= 100.0) & (result[SEGMENT_COLUMN] == 0.0)
    turns = (t >= 100.0) & (result[SEGMENT_COLUMN] == 1.0)
    m = s[MISSION_KEY]
    assert m["legs"]["max_error_after_100s_m"] == pytest.approx(0.1895)
    assert m["legs"]["rms_error_after_100s_m"] == pytest.approx(math.sqrt(np.mean((t[legs] / 1000) ** 2)))
    assert m["turns"]["max_error_after_100s_m"] == pytest.approx(0.1595)
    assert m["turns"]["rms_error_after_100s_m"] == pytest.approx(math.sqrt(np.mean((t[turns] / 1000) ** 2)))
    assert m["last_waypoint_time_s"] == 190.0 and m["last_waypoint_error_m"] == pytest.approx(0.19)
    write_csv(result, tmp_path / "r.csv")
    streamed = summarize_csv(tmp_path / "r.csv", block_rows=37, stop_time=200.0, step=0.5, algorithm="gauss-seidel",
                             wall_time_s=0.0, steps=400)
    assert streamed == s  # a run streamed to disk, summarised a block at a time, gets the same
    spiral = summarize(result[[n for n in result.dtype.names if n != SEGMENT_COLUMN]], stop_time=200.0, step=0.5,
                       algorithm="gauss-seidel", wall_time_s=0.0, steps=400)
    assert MISSION_KEY not in spiral and {k: v for k, v in s.items() if k != MISSION_KEY} == spiral


@pytest.mark.slow
def test_a_streamed_mission_run_has_the_same_mission_metrics(fmu_dir, tables, tmp_path, monkeypatch, capsys):
    """A run whose rows go to the disk as it runs is summarised from the file a block at a time,
    the segment column with it: the same metrics as in memory."""
    base = ["run", "--system", fmu_dir / "spiral.ssp", "--replace", f"reference={fmu_dir / 'WaypointReference.fmu'}",
            "--waypoints", tables["survey"], "--stop-time", 200, "--no-plot"]
    code, _, err = run_cli([*base, "--out", tmp_path / "memory"], capsys)
    assert code == 0, err
    monkeypatch.setenv("AUV_COSIM_MAX_MEMORY_MB", "0.5")
    code, out, err = run_cli([*base, "--out", tmp_path / "streamed"], capsys)
    assert code == 0 and "streaming the results" in err, err
    memory, streamed = (json.loads((tmp_path / f / "summary.json").read_text()) for f in ("memory", "streamed"))
    assert streamed[MISSION_KEY] == memory[MISSION_KEY]
    assert streamed[MISSION_KEY]["turns"]["max_error_after_100s_m"] == pytest.approx(0.000287, abs=5e-6)


# ------------------------------------------------------------------ in a current


EAST = math.pi / 2  # the survey's lines run north and south: a current toward the east crosses them
IN_CURRENT = ["--param", "current.speed=0.3", "--param", f"current.direction={EAST!r}"]


@pytest.mark.slow
def test_the_survey_in_a_cross_current_stays_within_5_cm(cache, tables, tmp_path, capsys):
    """0.3 m/s across the lines (toward the east), the default controller (current estimation,
    integral action, command feed-forward): 0.291 mm after 100 s, in the U-turns; 0.196 mm on the
    legs (without the feed-forward 1.95 cm and 0.74 cm)."""
    code, out, err = run_cli(["run", "--waypoints", tables["survey"], *IN_CURRENT, "--out", tmp_path / "r",
                              "--no-plot"], capsys)
    assert code == 0, err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    mission = summary[MISSION_KEY]
    assert summary["stop_time_s"] == 580.05 and summary["max_error_after_100s_m"] <= 0.05
    assert summary["max_error_after_100s_m"] == pytest.approx(0.000291, abs=5e-6)
    assert mission["legs"]["max_error_after_100s_m"] == pytest.approx(0.000196, abs=5e-6)
    assert mission["turns"]["max_error_after_100s_m"] == summary["max_error_after_100s_m"]
    assert mission["last_waypoint_time_s"] == pytest.approx(580.05)
    result = read_csv(tmp_path / "r" / "results.csv", ["current.v_c.x", "current.v_c.y"])
    assert np.all(result["current.v_c.y"] == 0.3) and np.all(np.abs(result["current.v_c.x"]) < 1e-15)


@pytest.mark.slow
def test_the_survey_in_a_cross_current_is_its_continuous_time_loops(cache, tables, tmp_path, capsys):
    """reference --waypoints in the same current: 0.332 mm after 100 s, 0.201 mm on the legs;
    the co-simulation's 0.04 mm below it overall and in the turns (0.291 mm) and within 0.01 mm
    of it on the legs (0.196 mm). Without the command feed-forward (1.95 cm) the two agreed
    to 0.1 %; at these errors the sampling at h = 0.05 s is a part of the error."""
    summaries = {}
    for command in ("run", "reference"):
        code, _, err = run_cli([command, "--waypoints", tables["survey"], *IN_CURRENT, "--out", tmp_path / command,
                                "--no-plot"], capsys)
        assert code == 0, err
        summaries[command] = json.loads((tmp_path / command / "summary.json").read_text())
    run, ref = summaries["run"], summaries["reference"]
    assert ref["max_error_after_100s_m"] == pytest.approx(0.000332, abs=5e-6)
    assert ref[MISSION_KEY]["legs"]["max_error_after_100s_m"] == pytest.approx(0.000201, abs=5e-6)
    assert run["max_error_after_100s_m"] == pytest.approx(ref["max_error_after_100s_m"] - 0.000041, abs=5e-6)
    assert run[MISSION_KEY]["turns"]["max_error_after_100s_m"] == run["max_error_after_100s_m"]
    assert run[MISSION_KEY]["legs"]["max_error_after_100s_m"] == pytest.approx(
        ref[MISSION_KEY]["legs"]["max_error_after_100s_m"], abs=1e-5)

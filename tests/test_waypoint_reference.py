"""The WaypointReference FMU (FMI 2.0 and 3.0): standalone against the pure trajectory, its
refusals, and the missions co-simulated with the plant and controller FMUs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from auv_model import CANONICAL, AUVModel
from auv_model import parameter_table as vehicle_table
from controller import NOMINAL, BacksteppingController, ClosedLoop, simulate_sampled
from controller.mission import (DEFAULT_WAYPOINTS, MissionSettings, Waypoint, WaypointTrajectory, format_waypoints,
                                mission_parameter_table, parse_waypoints)
from controller.survey import LawnmowerSurvey, transect
from cosim.engine.master import RunSettings, run_system
from cosim.engine.system import Component, Connection, System
from cosim.errors import FMUError
from fmu_src import interface as io
from cosim.build.python_fmus import build_fmu

from fmi_helpers import Standalone

MIXED = (
    Waypoint(0.0, 0.0, 5.0, 1.0), Waypoint(80.0, 0.0, 5.0, 1.3), Waypoint(150.0, 60.0, 15.0, 0.8),
    Waypoint(150.0, 160.0, 15.0, None), Waypoint(70.0, 210.0, 30.0, 1.2), Waypoint(0.0, 150.0, 30.0, 1.0),
    Waypoint(-60.0, 170.0, 22.0, None),
)
TRANSECT = transect(length=200.0, depth=20.0, surface_depth=2.0, flight_path_angle=math.radians(15.0))


@pytest.fixture(scope="module")
def mission_fmus(tmp_path_factory) -> dict[int, object]:
    """FMI version -> WaypointReference.fmu (default table: the survey)."""
    return {v: build_fmu("WaypointReference", tmp_path_factory.mktemp(f"mission_fmi{v}"), fmi_version=v) for v in (2, 3)}


@pytest.mark.parametrize("version", [2, 3])
def test_validate_fmu_reports_no_problem(mission_fmus, version):
    assert validate_fmu(str(mission_fmus[version])) == []


@pytest.mark.parametrize("version", [2, 3])
def test_parameters_are_the_tables_and_the_outputs_depend_on_no_input(mission_fmus, version):
    md = read_model_description(str(mission_fmus[version]))
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    rows = mission_parameter_table() + vehicle_table()
    assert list(params) == [r[0] for r in rows]
    for name, default, _, _ in rows:
        var = params[name]
        if isinstance(default, str):
            assert var.type == "String" and var.start == DEFAULT_WAYPOINTS
        else:
            assert float(var.start) == default, name
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert [v.name for v in outputs] == list(io.WAYPOINT_REFERENCE_OUTPUTS)
    assert all(not u.dependencies for u in md.outputs)
    assert params["speed"].unit == "m/s" and params["acceleration"].unit == "m/s2"


def outputs_over(fmu, start_values, stop, h=0.05):
    ref = Standalone(fmu, "reference", start_values)
    ref.initialize()
    rows = []
    for k in range(int(round(stop / h)) + 1):
        rows.append(ref.get(io.WAYPOINT_REFERENCE_OUTPUTS))
        ref.step(k * h, h)
    ref.free()
    return np.array(rows)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("mission", ["default", "mixed"])
def test_the_fmu_outputs_the_pure_trajectory(mission_fmus, version, mission):
    """Same code, same numbers: the outputs at t_k = k h equal the pure object's to 1e-12 (the
    FMU's time is the sum of its steps, k h to the last bit or so)."""
    if mission == "default":
        table, settings, start = parse_waypoints(DEFAULT_WAYPOINTS), MissionSettings(), {}
    else:
        settings = MissionSettings(speed=1.1, turn_radius=12.0, transition_length=10.0, acceleration=0.04)
        table = MIXED
        start = {"waypoints": format_waypoints(MIXED, separator=";"), "speed": 1.1, "turn_radius": 12.0,
                 "transition_length": 10.0, "acceleration": 0.04}
    pure = WaypointTrajectory(table, settings)
    stop = math.ceil(pure.end_time) + 20.0
    got = outputs_over(mission_fmus[version], start, stop)
    h = 0.05
    want = []
    for k in range(len(got)):
        t = k * h
        seg = pure.segment_at(t)
        want.append([*np.concatenate(pure.evaluate(t)), {"leg": 0, "turn": 1, "after": 2}[seg.kind]])
    want = np.array(want)
    assert np.abs(got[:, :9] - want[:, :9]).max() < 1e-12
    # the segment column agrees except where a junction falls between k h and the FMU's time
    assert (got[:, 9] != want[:, 9]).sum() <= len(pure.segments)
    assert set(got[:, 9]) == {0.0, 1.0, 2.0}


@pytest.mark.parametrize("version", [2, 3])
def test_an_infeasible_mission_is_refused_at_initialization_naming_every_problem(mission_fmus, version):
    rows = "x,y,z,speed;0,0,5,4.0;100,0,5,1;100,3,5;200,3,80"
    fmu = Standalone(mission_fmus[version], "bad", {"waypoints": rows, "theta_max": 0.5})
    fmu.inst.enter_initialization_mode()
    with pytest.raises(FMUError) as info:
        fmu.inst.exit_initialization_mode()
    fmu.free()
    message = str(info.value)
    assert info.value.function == f"fmi{version}ExitInitializationMode"
    assert "the mission cannot be flown: 3 problems" in message
    assert "leg 0 (waypoints 0 to 1): its speed 4 m/s is above the 3.06165 m/s the propeller holds" in message
    assert ("leg 1 (waypoints 1 to 2) is 3 m long, but the turns at waypoint 1 (90 deg) and waypoint 2 (90 deg) "
            "need 20 m of it with turn_radius = 10 m") in message
    assert "leg 2 (waypoints 2 to 3) dives at 36.87 deg, not less than the pitch limit theta_max = 28.65 deg" in message


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("start, match", [
    ({"waypoints": "x,y,z\n0,0,5\n1,abc,5\n"}, "parameter waypoints: 1 problem\n  line 3: column y: 'abc' is not a number"),
    ({"waypoints": "x,y\n0,0\n"}, "line 1: the header must name the columns x, y, z"),
    ({"speed": -1.0}, "mission parameter speed must be > 0, got -1.0"),
    ({"tau_max.N": 0.0}, "controller parameter tau_max.N must be > 0, got 0.0"),
    ({"m": -1.0}, "vehicle parameter m must be > 0, got -1.0"),
])
def test_a_bad_parameter_is_refused_when_it_is_set(mission_fmus, version, start, match):
    with pytest.raises(FMUError) as info:
        Standalone(mission_fmus[version], "bad", start)
    assert match in str(info.value)


def test_a_table_bound_at_build_time_is_the_fmus_default(tmp_path):
    """``build_fmu(..., start_values={"waypoints": ...})`` bakes a mission into the FMU: its
    start value, so that a host that sets nothing flies it."""
    text = format_waypoints(TRANSECT)
    fmu = build_fmu("WaypointReference", tmp_path, {"waypoints": text, "speed": 1.2}, fmi_version=2)
    var = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    assert var["waypoints"].start == text and float(var["speed"].start) == 1.2
    result = simulate_fmu(str(fmu), stop_time=400.0, output_interval=0.5, output=["p_d.x", "p_d.z", "mission.segment"])
    pure = WaypointTrajectory(TRANSECT, MissionSettings(speed=1.2))
    assert result["p_d.x"][-1] == pytest.approx(pure.evaluate(400.0)[0][0], abs=1e-9)
    past = result["time"] > pure.end_time + 0.5
    assert np.all(result["mission.segment"][past] == 2.0) and np.all(result["mission.segment"][~past][:-1] < 2.0)


# ------------------------------------------------------------ co-simulated missions


def mission_system(fmu_dir, reference_fmu, rows, stop, offset=(0.0, -3.0, 0.0)) -> tuple[System, WaypointTrajectory]:
    """Plant, controller and WaypointReference wired by name, the plant at rest ``offset`` from
    the first waypoint heading along the first leg; the table bound as a String parameter."""
    pure = WaypointTrajectory(rows)
    w0 = pure.waypoints[0]
    plant = {"eta0.x": w0.x + offset[0], "eta0.y": w0.y + offset[1], "eta0.z": w0.z + offset[2],
             "eta0.psi": pure.start_heading}
    components = (
        Component("plant", fmu_dir / "AUVPlant.fmu", plant),
        Component("controller", fmu_dir / "BacksteppingController.fmu", {}),
        Component("reference", reference_fmu, {"waypoints": format_waypoints(rows)}),
    )
    connections = (
        tuple(Connection("plant", n, "controller", n) for n in io.PLANT_OUTPUTS)
        + tuple(Connection("reference", n, "controller", n) for n in io.REFERENCE_OUTPUTS)
        + tuple(Connection("controller", n, "plant", n) for n in io.TAU)
    )
    return System("mission", components, connections, 0.0, stop, base_dir=fmu_dir), pure


def errors(result, pure):
    t = result["time"]
    p = np.column_stack([result[f"plant.eta.{c}"] for c in "xyz"])
    p_d = np.column_stack([result[f"reference.p_d.{c}"] for c in "xyz"])
    e = np.linalg.norm(p - p_d, axis=1)
    segment = result["reference.mission.segment"]
    late = t >= 100.0
    return e, e[late].max(), e[late & (segment == 0)].max()


def sampled_errors(pure, eta0):
    loop = ClosedLoop(AUVModel(CANONICAL), BacksteppingController(NOMINAL, CANONICAL), pure)
    stop = math.ceil(pure.end_time / 0.05) * 0.05
    return simulate_sampled(loop, eta0, [0.0] * 6, stop_time=stop, step=0.05).position_error


@pytest.mark.slow
@pytest.mark.parametrize("name", ["survey", "transect"])
def test_the_missions_co_simulated_through_the_fmus_meet_their_targets(fmu_dir, mission_fmus, name):
    """h = 0.05 s, Gauss-Seidel, the default controller (command feed-forward on): the errors of
    the pure sampled loop to 1e-9 m (survey 0.287 mm after 100 s, 0.195 mm on the lines; transect
    0.097 mm, 0.056 mm on the legs)."""
    rows = LawnmowerSurvey(lines=4, line_length=100.0, spacing=20.0, depth=10.0).waypoints() if name == "survey" else TRANSECT
    pure = WaypointTrajectory(rows)
    stop = math.ceil(pure.end_time / 0.05) * 0.05
    system, pure = mission_system(fmu_dir, mission_fmus[2], rows, stop)
    run = run_system(system, RunSettings(step=0.05, stop_time=stop))
    assert run.completed, run.error
    e, worst, legs = errors(run.result, pure)
    plant = system.component("plant").parameters
    eta0 = [plant["eta0.x"], plant["eta0.y"], plant["eta0.z"], 0.0, 0.0, plant["eta0.psi"]]
    assert np.abs(e - sampled_errors(pure, eta0)).max() < 1e-9
    assert run.result["reference.mission.segment"][-1] == 2.0  # past the last waypoint at the end
    if name == "survey":
        assert worst <= 0.03 and legs <= 0.01
        assert worst == pytest.approx(0.000287, abs=5e-6) and legs == pytest.approx(0.000195, abs=5e-6)
    else:
        assert worst <= 0.01 and legs <= 0.01
        assert worst == pytest.approx(0.0000968, abs=3e-6) and legs == pytest.approx(0.0000556, abs=3e-6)


def test_the_fmi3_reference_flies_the_survey_like_the_fmi2_one(fmu_dir, mission_fmus):
    rows = LawnmowerSurvey(lines=4, line_length=100.0, spacing=20.0, depth=10.0).waypoints()
    pure = WaypointTrajectory(rows)
    stop = 200.0
    runs = [run_system(mission_system(fmu_dir, mission_fmus[v], rows, stop)[0], RunSettings(step=0.05, stop_time=stop))
            for v in (2, 3)]
    columns = [c for c in runs[0].result.dtype.names if c.startswith(("plant.", "reference.p_d"))]
    assert all(np.array_equal(runs[0].result[c], runs[1].result[c]) for c in columns)
    assert pure.segment_at(150.0).kind == "turn"


def test_the_table_reaches_the_fmu_as_a_string_binding_of_an_ssp(fmu_dir, mission_fmus, tmp_path):
    """The mission system written to an .ssp (the table a String parameter binding) and read
    back runs the mission of the table: the transect, not the FMU's default survey."""
    from cosim.ssp.archive import read_system, write_ssp

    pure = WaypointTrajectory(TRANSECT)
    system, _ = mission_system(fmu_dir, mission_fmus[2], TRANSECT, 120.0)
    write_ssp(system, tmp_path / "mission.ssp")
    back = read_system(tmp_path / "mission.ssp")
    assert back.component("reference").parameters["waypoints"] == format_waypoints(TRANSECT)
    run = run_system(back, RunSettings(step=0.05, stop_time=120.0))
    assert run.completed, run.error
    p_d = np.column_stack([run.result[f"reference.p_d.{c}"] for c in "xyz"])
    want = np.array([pure.evaluate(t)[0] for t in run.result["time"]])
    assert np.abs(p_d - want).max() < 1e-9


@pytest.mark.parametrize("version", [2, 3])
def test_state_round_trip_and_reset(mission_fmus, version):
    """A state saved mid-mission (also serialized) steps on to the same outputs; after a reset
    the table and settings are back at their start values and the next run is a new instance's."""
    outputs = list(io.WAYPOINT_REFERENCE_OUTPUTS)
    changed = {"waypoints": format_waypoints(TRANSECT), "speed": 1.3}

    def run(fmu, values=None, steps=40, h=2.0):
        if values:
            fmu.inst.set_start_values(values)
        fmu.inst.setup_experiment(0.0)
        fmu.initialize()
        trace = []
        for k in range(steps):
            fmu.step(k * h, h)
            trace.append(fmu.get(outputs))
        return np.array(trace)

    fmu = Standalone(mission_fmus[version], "x")
    changed_run = run(fmu, changed)
    raw = fmu.inst.fmu
    get, put, serialize, deserialize = (("getFMUstate", "setFMUstate", "serializeFMUstate", "deSerializeFMUstate")
                                        if version == 2 else
                                        ("getFMUState", "setFMUState", "serializeFMUState", "deserializeFMUState"))
    state = getattr(raw, get)()
    serialized = getattr(raw, serialize)(state)
    first = [fmu.step(80.0 + k, 1.0) or fmu.get(outputs) for k in range(3)]
    getattr(raw, put)(state)
    second = [fmu.step(80.0 + k, 1.0) or fmu.get(outputs) for k in range(3)]
    getattr(raw, put)(getattr(raw, deserialize)(serialized))
    third = [fmu.step(80.0 + k, 1.0) or fmu.get(outputs) for k in range(3)]
    assert np.array_equal(first, second) and np.array_equal(first, third)
    fmu.inst.reset()
    default_run = run(fmu)
    fmu.free()
    fresh = Standalone(mission_fmus[version], "fresh")
    fresh_run = run(fresh)
    fresh.free()
    assert np.array_equal(default_run, fresh_run) and not np.array_equal(default_run, changed_run)
    pure = WaypointTrajectory(TRANSECT, MissionSettings(speed=1.3))
    assert np.allclose(changed_run[:, :3], [pure.evaluate(2.0 * (k + 1))[0] for k in range(40)], atol=1e-9)

"""Missions without FMI: waypoint tables, the trajectory's continuity and geometry, feasibility,
the survey generators, and the targets through the closed loops of controller.closed_loop."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy.integrate import quad

from auv_model import CANONICAL, AUVModel, ParameterError
from controller import NOMINAL, BacksteppingController, ClosedLoop, simulate_continuous, simulate_sampled
from controller.mission import (DEFAULT_WAYPOINTS, MissionError, MissionSettings, UnitBump, VehicleLimits, Waypoint,
                                WaypointTrajectory, check_mission, format_waypoints, parse_waypoints, read_waypoints,
                                smootherstep_integral, write_waypoints)
from controller.survey import LawnmowerSurvey, depth_profile, transect

SETTINGS = MissionSettings()

#: The survey of the targets: 4 lines of 100 m, 20 m apart, at 10 m depth, 1 m/s, turn radius 10 m.
SURVEY = LawnmowerSurvey(lines=4, line_length=100.0, spacing=20.0, depth=10.0).waypoints()
#: The transect of the targets: 2 m -> 20 m on a 15 deg path, 200 m at 20 m, back up to 2 m.
TRANSECT = transect(length=200.0, depth=20.0, surface_depth=2.0, flight_path_angle=math.radians(15.0))
#: A 3-D mission with per-leg speeds, climbs and dives, turns in inclined planes.
MIXED = (
    Waypoint(0.0, 0.0, 5.0, 1.0), Waypoint(80.0, 0.0, 5.0, 1.3), Waypoint(150.0, 60.0, 15.0, 0.8),
    Waypoint(150.0, 160.0, 15.0, None), Waypoint(70.0, 210.0, 30.0, 1.2), Waypoint(0.0, 150.0, 30.0, 1.0),
    Waypoint(-60.0, 170.0, 22.0, None),
)
MISSIONS = {"survey": SURVEY, "transect": TRANSECT, "mixed": MIXED}


def trajectory(name: str) -> WaypointTrajectory:
    return WaypointTrajectory(MISSIONS[name], SETTINGS)


def evaluate(tr: WaypointTrajectory, t: float) -> np.ndarray:
    return np.array(tr.evaluate(t))  # rows p, p_dot, p_ddot


def design_bounds(tr: WaypointTrajectory) -> tuple[float, float, float]:
    """Upper bounds of |p_dot|, |p_ddot| and |p_dddot| from the design: in a turn at speed V,
    p_ddot = V^2 kappa n and p_dddot = V^3 (kappa' n - kappa^2 t) with kappa <= delta / L and
    kappa' <= 1.875 delta / L^2; on a speed change of dv over T, |a| <= 1.875 |dv| / T and
    |jerk| <= (10 / sqrt 3) |dv| / T^2 (the smootherstep's first and second derivatives)."""
    v_max = max(max(w.speed or SETTINGS.speed for w in tr.waypoints), SETTINGS.speed)
    a_max = SETTINGS.acceleration
    j_max = 10.0 / math.sqrt(3.0) * SETTINGS.acceleration**2 / (1.875**2 * 1e-3)  # |dv| >= 1e-3 below
    for piece in tr._pieces:
        dv, T = piece[3], piece[4]
        if T:
            j_max = max(j_max, 10.0 / math.sqrt(3.0) * abs(dv) / T**2)
    for turn in tr.turns:
        V, k = turn.speed, turn.peak_curvature
        a_max = max(a_max, V * V * k)
        j_max = max(j_max, V**3 * (1.875 * turn.angle / turn.half_length**2 + k * k))
    return v_max, a_max, j_max


# ------------------------------------------------------------------------- tables


def test_a_table_survives_writing_and_reading(tmp_path):
    rows = (Waypoint(0.0, 0.0, 10.0, 1.2), Waypoint(100.1, -3.25, 10.0, None), Waypoint(1 / 3, 2e-7, 12.5, 0.7))
    path = tmp_path / "mission.csv"
    write_waypoints(path, rows)
    assert path.read_text().splitlines()[0] == "x,y,z,speed"
    assert read_waypoints(path) == rows
    assert parse_waypoints(format_waypoints(rows, separator=";")) == rows
    plain = tuple(Waypoint(*w[:3]) for w in rows)
    assert format_waypoints(plain).splitlines()[0] == "x,y,z"  # no speed column when no row has a speed
    # columns in any order and case, comments and blank rows skipped
    assert parse_waypoints("Z, x ,y\n# a comment\n\n10,0,0\n10,5,0\n") == (Waypoint(0, 0, 10), Waypoint(5, 0, 10))
    # a last speed column may be left out of a row
    assert parse_waypoints("x,y,z,speed;0,0,5,1.5;9,0,5") == (Waypoint(0, 0, 5, 1.5), Waypoint(9, 0, 5, None))


@pytest.mark.parametrize("text, match", [
    ("", "the table is empty"),
    ("x,y\n0,0\n1,1\n", r"line 1: the header must name the columns x, y, z .*missing z"),
    ("x,y,z,depth\n0,0,0\n", r"line 1: .*unknown 'depth'"),
    ("x,y,z,x\n0,0,0,0\n", r"line 1: .*repeated x"),
    ("x,y,z\n0,0,0\n1,abc,0\n", r"line 3: column y: 'abc' is not a number"),
    ("x,y,z\n0,0,0\n1,2\n3,4,5,6\n", r"line 3: expected 3 values \(x,y,z\), got 2\n  line 4: expected 3 values"),
    ("x,y,z;0,0,0;1,,0", r"line 3: column y: '' is not a number"),
])
def test_a_malformed_table_names_its_lines(text, match):
    with pytest.raises(MissionError, match=match):
        parse_waypoints(text)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(MissionError, match=r"nowhere.csv: 1 problem\n  cannot read the waypoint table"):
        read_waypoints(tmp_path / "nowhere.csv")


@pytest.mark.parametrize("name, value, match", [
    ("speed", 0.0, "speed must be > 0"), ("turn_radius", -1.0, "turn_radius must be > 0"),
    ("transition_length", -0.1, "transition_length must be >= 0 m"),
    ("acceleration", math.nan, "acceleration must be a finite number, got nan"),
    ("speed", True, "speed must be a finite number, got True"),
])
def test_settings_out_of_range_are_refused(name, value, match):
    with pytest.raises(ParameterError, match=f"mission parameter {match}"):
        MissionSettings(**{name: value})


# ---------------------------------------------------------------- continuity and geometry


@pytest.mark.parametrize("name", MISSIONS)
def test_position_velocity_and_acceleration_are_continuous_at_every_junction(name):
    """At every junction (start, speed changes, leg/turn boundaries, the end), the differences
    across 2 delta are no more than the smooth variation allowed by the design bounds of the
    next derivative: |p+ - p-| <= 2 delta v_max, |v+ - v-| <= 2 delta a_max,
    |a+ - a-| <= 2 delta j_max (plus 1e-11 for rounding: |p| < 1e3 m, 16 digits); a jump of
    1e-8 in any of them would fail."""
    tr = trajectory(name)
    v_max, a_max, j_max = design_bounds(tr)
    delta = 1e-7
    junctions = tr._starts[1:]
    assert len(junctions) >= 2 * len(tr.turns) + 2
    for tb in junctions:
        before, after = evaluate(tr, tb - delta), evaluate(tr, tb + delta)
        jump = np.linalg.norm(after - before, axis=1)
        assert jump[0] <= 2 * delta * v_max + 1e-11, (tb, jump)
        assert jump[1] <= 2 * delta * a_max + 1e-11, (tb, jump)
        assert jump[2] <= 2 * delta * j_max + 1e-11, (tb, jump)


@pytest.mark.parametrize("name", MISSIONS)
def test_velocity_and_acceleration_are_the_derivatives_of_the_position(name):
    """Central differences over +-delta: truncation <= delta^2 j_max / 6 (velocity from
    position) and <= delta^2 j'_max / 6 (acceleration from velocity, bounded here by
    j_max / delta_ref with the turns' scale), plus the position table's interpolation error
    eps <= 2e-12 L (test below) divided by delta."""
    tr = trajectory(name)
    _, a_max, j_max = design_bounds(tr)
    L = max([t.half_length for t in tr.turns] + [1.0])
    delta = 1e-3
    eps = 2e-12 * L
    rng = np.random.default_rng(3)
    for t in rng.uniform(-5.0, tr.end_time + 20.0, 400):
        m, c, p = evaluate(tr, t - delta), evaluate(tr, t), evaluate(tr, t + delta)
        dp = (p[0] - m[0]) / (2 * delta)
        dv = (p[1] - m[1]) / (2 * delta)
        assert np.linalg.norm(dp - c[1]) <= delta**2 * j_max / 6 + 2 * eps / delta + 1e-12, t
        assert np.linalg.norm(dv - c[2]) <= 2 * delta * j_max + 1e-10, t


@pytest.mark.parametrize("angle", [1e-3, 0.26, math.pi / 2, math.pi])
def test_the_turn_table_matches_an_independent_quadrature(angle):
    """The unit bump's position from the quintic Hermite table against scipy's adaptive
    quadrature of (cos theta, sin theta): within 2e-12 (the position of a turn of half-length L
    is L times this)."""
    bump = UnitBump(angle)
    worst = 0.0
    for u in np.linspace(0.0, 1.0, 257):
        exact = [quad(lambda w: f(angle * smootherstep_integral(w)), 0.0, u, epsabs=1e-15, epsrel=1e-15, limit=200)[0]
                 for f in (math.cos, math.sin)]
        worst = max(worst, max(abs(a - b) for a, b in zip(bump.position(u), exact)))
    assert worst <= 2e-12
    # the bump turns through the angle and its end is the mirror image of its start
    assert math.atan2(bump.end[1], bump.end[0]) == pytest.approx(angle / 2, abs=1e-14)


@pytest.mark.parametrize("name", MISSIONS)
def test_the_path_passes_within_turn_radius_of_every_interior_waypoint_and_ends_at_the_last(name):
    tr = trajectory(name)
    times = np.arange(0.0, tr.end_time, 0.02)
    path = np.array([tr.evaluate(t)[0] for t in times])
    for i, w in enumerate(tr.waypoints[1:-1], start=1):
        miss = np.linalg.norm(path - np.array(w[:3]), axis=1).min()
        assert miss <= SETTINGS.turn_radius, (i, miss)
    last = np.array(tr.waypoints[-1][:3])
    assert np.linalg.norm(evaluate(tr, tr.end_time)[0] - last) < 1e-9
    assert tr.segment_at(tr.end_time).kind == "after" and tr.segment_at(tr.end_time - 1e-6).kind != "after"


def test_before_the_start_the_reference_rests_and_after_the_end_it_runs_on_along_the_last_leg():
    tr = trajectory("mixed")
    p, v, a = evaluate(tr, -7.0)
    assert np.array_equal(p, np.array(MIXED[0][:3])) and not v.any() and not a.any()
    w5, w6 = np.array(MIXED[5][:3]), np.array(MIXED[6][:3])
    direction = (w6 - w5) / np.linalg.norm(w6 - w5)
    speed = MIXED[5].speed
    p, v, a = evaluate(tr, tr.end_time + 40.0)
    assert np.allclose(p, w6 + 40.0 * speed * direction, atol=1e-9)
    assert np.allclose(v, speed * direction, atol=1e-12) and np.allclose(a, 0.0, atol=1e-15)


def test_the_state_is_the_reference_and_its_segment():
    tr = trajectory("mixed")
    for t in np.linspace(-3.0, tr.end_time + 5.0, 997):
        state = tr.state(t)
        assert state[:9] == sum(tr.evaluate(t), ()) and tr.segments[state[9]] == tr.segment_at(t)


def test_segments_cover_the_mission_in_order():
    tr = trajectory("mixed")
    kinds = [s.kind for s in tr.segments]
    assert kinds[0] == "leg" and kinds[-1] == "after" and kinds.count("turn") == len(tr.turns) == 5
    for a, b in zip(tr.segments, tr.segments[1:]):
        assert b.start_time == a.end_time and b.start_distance == pytest.approx(a.end_distance, abs=1e-9)
    assert tr.segments[-1].start_time == tr.end_time and tr.segments[-1].start_distance == pytest.approx(tr.length)
    for seg in tr.segments[:-1]:
        assert tr.segment_at(0.5 * (seg.start_time + seg.end_time)) == seg


def test_turns_are_flown_at_constant_speed_with_the_curvature_continuous_and_zero_at_their_ends():
    tr = trajectory("mixed")
    for seg, turn in zip([s for s in tr.segments if s.kind == "turn"], tr.turns):
        assert turn.speed == min(tr.waypoints[k].speed or SETTINGS.speed for k in range(turn.first - 1, turn.last + 1))
        ts = np.linspace(seg.start_time, seg.end_time, 201)
        states = np.array([tr.evaluate(t) for t in ts])
        speeds = np.linalg.norm(states[:, 1], axis=1)
        assert np.allclose(speeds, turn.speed, rtol=1e-12)
        curvature = np.linalg.norm(states[:, 2], axis=1) / turn.speed**2
        assert curvature[0] < 1e-12 and curvature[-1] < 1e-12
        assert curvature.max() == pytest.approx(turn.peak_curvature, rel=1e-12)  # at the apex, ts[100]
        # the turn leaves and joins its legs tangentially
        into = np.array(tr.waypoints[turn.first][:3]) - np.array(tr.waypoints[turn.first - 1][:3])
        out = np.array(tr.waypoints[turn.last + 1][:3]) - np.array(tr.waypoints[turn.last][:3])
        assert np.allclose(states[0, 1] / turn.speed, into / np.linalg.norm(into), atol=1e-12)
        assert np.allclose(states[-1, 1] / turn.speed, out / np.linalg.norm(out), atol=1e-12)


def test_a_survey_u_turn_is_one_turn_and_a_small_change_of_direction_starts_early():
    survey = trajectory("survey")
    assert [(t.first, t.last) for t in survey.turns] == [(1, 2), (3, 4), (5, 6)]
    u = survey.turns[0]
    assert u.angle == pytest.approx(math.pi) and u.lead == pytest.approx(0.0, abs=1e-9)
    assert u.start == pytest.approx((100.0, 0.0, 10.0)) and u.end == pytest.approx((100.0, 20.0, 10.0))
    # a U-turn between legs 20 m apart: the curvature peaks above 1 / turn_radius
    assert 1 / u.peak_curvature == pytest.approx(8.557, abs=1e-3)
    descent = trajectory("transect").turns[0]
    assert descent.angle == pytest.approx(math.radians(15.0))
    assert descent.lead == pytest.approx(SETTINGS.transition_length * math.cos(math.radians(7.5)))
    assert 1 / descent.peak_curvature > 60.0  # a gentle pull-out


def test_the_speed_profile_starts_from_rest_and_changes_speed_on_the_legs():
    tr = trajectory("mixed")
    accel = SETTINGS.acceleration
    ts = np.arange(0.0, tr.end_time, 0.01)
    states = np.array([tr.evaluate(t) for t in ts])
    speed = np.linalg.norm(states[:, 1], axis=1)
    along = np.einsum("ij,ij->i", states[:, 2], states[:, 1]) / np.maximum(speed, 1e-12)
    assert speed[0] == 0.0 and speed.max() == pytest.approx(1.3, rel=1e-12)
    assert np.abs(along).max() <= accel * (1 + 1e-9) and np.abs(along).max() >= accel * (1 - 1e-3)
    # the start: 1.875 v / a seconds to the first leg's speed
    reach = 1.875 * 1.0 / accel
    assert speed[ts.searchsorted(reach)] == pytest.approx(1.0, abs=1e-6)
    assert speed[ts.searchsorted(reach) - 200] < 1.0 - 1e-6


# --------------------------------------------------------------------- feasibility


def problems_of(rows, **settings):
    problems = check_mission(rows, SETTINGS.replace(**settings))
    with pytest.raises(MissionError) as info:
        WaypointTrajectory(rows, SETTINGS.replace(**settings))
    assert info.value.problems == tuple(problems)
    assert str(info.value).splitlines()[1:] == ["  " + p for p in problems]
    return problems


SQUARE = [(0, 0, 5), (100, 0, 5), (100, 100, 5), (0, 100, 5)]


@pytest.mark.parametrize("rows, settings, expected", [
    ([(0, 0, 5)], {}, [r"a mission needs at least two waypoints, got 1"]),
    ([(0, 0, 5), (1, math.nan, 5), (2, 0, 5, math.inf)], {},
     [r"waypoint 1: y = nan is not a finite number", r"waypoint 2: speed = inf is not a finite number"]),
    ([(0, 0, 5), (50, 0, 5), (50, 0, 5), (100, 0, 5)], {},
     [r"waypoints 1 and 2 are the same point \(x = 50, y = 0, z = 5 m\)"]),
    ([(0, 0, 5), (100, 0, 5), (50, 0, 5)], {}, [r"waypoint 1: the path reverses there"]),
    ([(0, 0, 5), (100, 0, 5), (105, 5, 5), (200, 5, 5)], {},
     [r"leg 1 \(waypoints 1 to 2\) is 7.07107 m long, but the turns at waypoint 1 \(45 deg\) and waypoint 2 "
      r"\(45 deg\) need 8.28427 m of it with turn_radius = 10 m"]),
    ([(0, 0, 5, 4.0), (100, 0, 5)], {},
     [r"leg 0 \(waypoints 0 to 1\): its speed 4 m/s is above the 3.06165 m/s the propeller holds "
      r"\(steady surge balance with \|X\| <= tau_max.X = 300 N\)"]),
    ([(0, 0, 5), (100, 0, 5)], {"speed": 0.04},
     [r"leg 0 \(waypoints 0 to 1\): the cruise speed 0.04 m/s is not above the guidance's floor u_min = 0.05 m/s"]),
    ([(0, 0, 5), (20, 0, 80), (100, 0, 80)], {},
     [r"leg 0 \(waypoints 0 to 1\) dives at 75.07 deg, not less than the pitch limit theta_max = 60 deg"]),
    ([(0, 0, 5), (5, 0, 5), (100, 0, 5)], {},
     [r"leg 0 \(waypoints 0 to 1\): its straight part is 5 m long, but the start from rest to 1 m/s needs 18.75 m"]),
    ([(0, 0, 5), (100, 0, 5)], {"acceleration": 2.0},
     [r"leg 0 \(waypoints 0 to 1\): the speed change from 0 to 1 m/s at acceleration = 2 m/s2 needs \|X\| = 4\d\d\.?\d* N, "
      r"above tau_max.X = 300 N"]),
    ([(0, 0, 5, 1.5), (100, 0, 5, 1.5), (100, 3, 5)], {"turn_radius": 0.2, "transition_length": 0.0},
     [r"turn at waypoint 1 \(radius down to 0.1096 m at 1.5 m/s\) needs a yaw rate of 13.68 rad/s and \|N\| = "
      r"1.587e\+04 N m in the steady-turn balance, above tau_max.N = 100 N m: at 1.5 m/s the vehicle turns no "
      r"tighter than a radius of 1.168 m \(yaw rate 1.285 rad/s\)"]),
    ([(0, 0, 5, 1.5), (100, 0, 5, 1.5), (200, 0, 55)], {"turn_radius": 0.2, "transition_length": 0.0},
     [r"turn at waypoint 1 \(radius down to 0.\d+ m at 1.5 m/s\) needs a pitch rate of [\d.]+ rad/s and \|M\| = "
      r"[\d.e+]+ N m in the steady-turn balance, above tau_max.M = 100 N m"]),
])
def test_every_problem_is_one_line_naming_the_waypoint_or_leg_and_the_limit(rows, settings, expected):
    problems = problems_of(rows, **settings)
    assert len(problems) == len(expected), problems
    for line, pattern in zip(problems, expected):
        assert re.fullmatch(pattern, line) or re.match(pattern + ".*", line), (line, pattern)


def test_a_turn_steeper_than_its_legs_is_named():
    """A climb at 50 deg to the north, then a climb at 50 deg back to the south: the turn between
    them, in the vertical plane of the two legs, passes through straight up (90 deg), above
    theta_max, while both legs are within it."""
    rows = [(0, 0, 200), (100, 0, 200 - 100 * math.tan(math.radians(50))), (0, 0, 200 - 200 * math.tan(math.radians(50)))]
    problems = check_mission(rows, SETTINGS.replace(turn_radius=5.0, transition_length=0.0))
    assert any(re.match(r"turn at waypoint 1: the path is 90 deg steep in the turn, not less than the pitch limit "
                        r"theta_max = 60 deg", p) for p in problems), problems
    assert not any(p.startswith("leg") for p in problems), problems


def test_all_problems_of_a_mission_come_in_one_error():
    rows = [(0, 0, 5, 0.01), (100, 0, 5, 5.0), (110, 2, 90), (200, 2, 90), (200, 2, 90)]
    problems = problems_of(rows)
    assert len(problems) == 1 and "waypoints 3 and 4 are the same point" in problems[0]
    problems = problems_of(rows[:-1])
    assert problems == [
        "leg 0 (waypoints 0 to 1): its speed 0.01 m/s is not above the guidance's floor u_min = 0.05 m/s "
        "(the vehicle only moves forward)",
        "leg 1 (waypoints 1 to 2): its speed 5 m/s is above the 3.06165 m/s the propeller holds "
        "(steady surge balance with |X| <= tau_max.X = 300 N)",
        "leg 1 (waypoints 1 to 2) dives at 83.16 deg, not less than the pitch limit theta_max = 60 deg",
    ]


def test_the_limits_are_the_vehicles_and_the_controllers():
    """A tighter tau_max.N, or a vehicle with less yaw damping, makes the survey's U-turns infeasible."""
    assert check_mission(SURVEY) == []
    weak = NOMINAL.replace(tau_max_N=0.1)
    problems = check_mission(SURVEY, SETTINGS, controller=weak)
    assert len(problems) == 3 and all("above tau_max.N = 0.1 N m" in p for p in problems)
    assert problems[0].startswith("turn at waypoints 1 to 2 (radius down to 8.557 m at 1 m/s) needs a yaw rate of ")
    assert check_mission(SURVEY, SETTINGS, vehicle=CANONICAL.replace(N_r=-1.0, N_rr=0.0),
                         controller=NOMINAL.replace(tau_max_N=5.0)) != []


def test_the_steady_balances_of_the_vehicle():
    limits = VehicleLimits.of()
    # straight: X = -X_u u - X_uu u^2 = 300 N at u_max
    u_max = (-49.0 + math.sqrt(49.0**2 + 4 * 16.0 * 300.0)) / 32.0
    assert limits.max_speed() == pytest.approx(u_max, rel=1e-12)
    assert limits.steady_forces(0.0) == (0.0, 0.0, 0.0)
    # a steady yaw rate: the sway settles where the sway force vanishes, N balances the rest
    u, r = 1.0, 0.3
    X, M, N = limits.steady_forces(u, r=r)
    model = AUVModel(CANONICAL)
    v = np.roots([542.0, 243.0, -196.0 * u * r])  # m11 u r = -(Y_v v + Y_vv |v| v), v < 0
    v = -max(v.real)
    f = model.hydrodynamic_forces([u, v, 0.0, 0.0, 0.0, r])
    assert abs(f[1]) < 1e-9 and N == pytest.approx(-f[5], rel=1e-9) and X == pytest.approx(-f[0], rel=1e-9)
    # the yaw-rate limit: |N| reaches tau_max.N there, and not before
    r_max = limits.max_rate(1.0, "r")
    assert abs(limits.steady_forces(1.0, r=r_max)[2]) == pytest.approx(100.0, rel=1e-6)
    assert all(abs(limits.steady_forces(1.0, r=x)[2]) <= 100.0 for x in np.linspace(0, r_max, 50))


# -------------------------------------------------------------------------- surveys


def test_the_survey_table():
    """Corners one turn_radius beyond the lines' ends: each U-turn then starts where its line ends."""
    expected = [(0, 0), (110, 0), (110, 20), (-10, 20), (-10, 40), (110, 40), (110, 60), (0, 60)]
    assert np.allclose([(w.x, w.y) for w in SURVEY], expected, rtol=0, atol=1e-12)
    assert all(w.z == 10.0 and w.speed is None for w in SURVEY)
    assert parse_waypoints(DEFAULT_WAYPOINTS) == SURVEY


@pytest.mark.parametrize("survey", [
    LawnmowerSurvey(lines=4, line_length=100.0, spacing=20.0, depth=10.0),
    LawnmowerSurvey(lines=3, line_length=80.0, spacing=50.0, depth=5.0, heading=math.radians(30), side="left"),
    LawnmowerSurvey(lines=4, line_length=100.0, spacing=20.0, depth=10.0, speed=1.0, turn_speed=0.8, run_in=20.0),
    LawnmowerSurvey(lines=2, line_length=60.0, spacing=30.0, depth=8.0, origin=(5.0, -7.0), speed=1.2),
])
def test_every_survey_line_is_flown_straight_at_the_line_speed(survey):
    rows = survey.waypoints(SETTINGS)
    tr = WaypointTrajectory(rows, SETTINGS)
    line_speed = survey.speed or SETTINGS.speed
    for k, (start, end) in enumerate(survey.line_ends()):
        a, b = np.array([*start, survey.depth]), np.array([*end, survey.depth])
        u = (b - a) / np.linalg.norm(b - a)
        leg = next(s for s in tr.segments if s.kind == "leg" and s.first == 2 * k)  # rows 2k, 2k + 1
        ts = np.linspace(leg.start_time, leg.end_time, 2001)
        states = np.array([tr.evaluate(t) for t in ts])
        along = (states[:, 0] - a) @ u
        on_line = (along >= 0.0) & (along <= np.linalg.norm(b - a))
        assert along.min() <= 1e-9 and along.max() >= np.linalg.norm(b - a) - 1e-9  # the leg covers the line
        off = states[:, 0] - a - np.outer(along, u)
        assert np.abs(off).max() < 1e-9
        speeds = np.linalg.norm(states[on_line, 1], axis=1)
        if k > 0 or survey.run_in > 18.75 * line_speed**2:
            assert np.allclose(speeds, line_speed, rtol=1e-12)
    if survey.turn_speed:
        assert all(t.speed == survey.turn_speed for t in tr.turns)


def test_a_survey_whose_u_turns_do_not_fit_is_refused():
    with pytest.raises(MissionError, match=r"survey: 1 problem\n  spacing 15 m is less than 2 turn_radius = 20 m: "
                                           r"the U-turns between the lines do not fit"):
        LawnmowerSurvey(lines=4, line_length=100.0, spacing=15.0, depth=10.0).waypoints()
    with pytest.raises(ParameterError, match="survey parameter spacing must be > 0"):
        LawnmowerSurvey(lines=4, line_length=100.0, spacing=0.0, depth=10.0)
    with pytest.raises(ParameterError, match="survey parameter lines must be a whole number >= 1"):
        LawnmowerSurvey(lines=2.5, line_length=100.0, spacing=20.0, depth=10.0)
    with pytest.raises(ParameterError, match="survey parameter side must be one of right, left"):
        LawnmowerSurvey(lines=2, line_length=100.0, spacing=20.0, depth=10.0, side="up")


def test_transect_and_depth_profile():
    run = 18.0 / math.tan(math.radians(15.0))
    assert np.allclose([w[:3] for w in TRANSECT], [(0, 0, 2), (run, 0, 20), (run + 200, 0, 20), (2 * run + 200, 0, 2)],
                       rtol=0, atol=1e-12)
    gamma = math.radians(15.0)
    profile = depth_profile([(0, 0, 2, 1.0), (300, 0, 20, 1.0), (300, 100, 20)], gamma)
    assert np.allclose([w[:3] for w in profile], [(0, 0, 2), (run, 0, 20), (300, 0, 20), (300, 100, 20)],
                       rtol=0, atol=1e-12)
    assert profile[1].speed == 1.0
    with pytest.raises(MissionError, match=r"leg 0 \(waypoints 0 to 1\): a depth change of 18 m at 15 deg needs "
                                           r"67.17\d* m, the leg is 50 m long"):
        depth_profile([(0, 0, 2), (50, 0, 20)], gamma)


def test_the_mission_modules_run_without_numpy():
    """The WaypointReference FMU runs them: standard library only."""
    code = textwrap.dedent(
        """
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in ('numpy', 'scipy', 'fmpy'):
                    raise ImportError('blocked: ' + name)
        sys.meta_path.insert(0, Block())
        from controller.mission import WaypointTrajectory
        from controller.survey import LawnmowerSurvey
        tr = WaypointTrajectory(LawnmowerSurvey(lines=4, line_length=100, spacing=20, depth=10).waypoints())
        print(round(tr.end_time, 6), tr.evaluate(150.0)[0][0] > 100.0)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["580.045568", "True"]


# ------------------------------------------------------------------ the targets


def fly(rows, *, continuous=False, offset=(0.0, -3.0, 0.0), settings=SETTINGS, step=0.05, controller=NOMINAL):
    """The mission through the closed loop without FMI, starting at rest ``offset`` from the
    first waypoint, heading along the first leg; (max |e| after 100 s, on legs, in turns)."""
    tr = WaypointTrajectory(rows, settings)
    loop = ClosedLoop(AUVModel(CANONICAL), BacksteppingController(controller, CANONICAL), tr)
    w0 = tr.waypoints[0]
    eta0 = [w0.x + offset[0], w0.y + offset[1], w0.z + offset[2], 0.0, 0.0, tr.start_heading]
    stop = math.ceil(tr.end_time / 0.05) * 0.05
    if continuous:
        record = simulate_continuous(loop, eta0, [0.0] * 6, stop_time=stop, output_step=0.05)
    else:
        record = simulate_sampled(loop, eta0, [0.0] * 6, stop_time=stop, step=step)
    assert record.completed, record.error
    e, t = record.position_error, record.time
    kind = np.array([tr.segment_at(x).kind for x in t])
    late = t >= 100.0
    return e[late].max(), e[late & (kind == "leg")].max(), e[late & (kind == "turn")].max()


WITHOUT_FEEDFORWARD = NOMINAL.replace(command_feedforward=False)


@pytest.mark.parametrize("continuous, controller, worst_m, legs_m", [
    (False, NOMINAL, 0.000287, 0.000195),
    pytest.param(True, NOMINAL, 0.000215, 0.000184, marks=pytest.mark.slow),
    (False, WITHOUT_FEEDFORWARD, 0.01670, 0.00713),
    pytest.param(True, WITHOUT_FEEDFORWARD, 0.01670, 0.00712, marks=pytest.mark.slow),
], ids=["sampled", "continuous", "sampled-no-feedforward", "continuous-no-feedforward"])
def test_the_survey_is_flown_within_3_cm_and_its_lines_within_1_cm(continuous, controller, worst_m, legs_m):
    """Measured with the default controller (command feed-forward on): 0.29 mm after 100 s (in
    the U-turns), 0.20 mm on the lines through the sampled loop at h = 0.05 s, 0.22 and 0.18 mm in
    continuous time (the sampled loop's extra 0.07 mm falls with the step, below). Without the
    feed-forward the filters' lag sets the error: 1.67 cm and 0.71 cm, both loops to 0.01 mm."""
    worst, legs, turns = fly(SURVEY, continuous=continuous, controller=controller)
    assert worst <= 0.03 and legs <= 0.01
    tolerance = 5e-5 if controller is WITHOUT_FEEDFORWARD else 5e-6
    assert worst == pytest.approx(worst_m, abs=tolerance) and legs == pytest.approx(legs_m, abs=tolerance)
    assert turns == worst


@pytest.mark.slow
def test_the_sampled_loops_extra_error_on_the_survey_falls_with_the_step():
    """The sampled loop's error converges to the continuous loop's (0.2149 mm, the same at rtol
    1e-8 and at 1e-10): 0.287, 0.244, 0.228 and 0.221 mm at h = 0.05, 0.025, 0.0125 and 0.00625 s,
    0.072, 0.029, 0.013 and 0.006 mm above it, first order in h as h falls (the gap shrinks 2.5,
    2.2 and 2.1 times per halving), and largest in the middle of the U-turns, not at their ends.
    Without the command feed-forward the two loops agree to 0.01 mm."""
    continuous = 0.0002149
    worst, legs, _ = fly(SURVEY, step=0.025)
    assert worst == pytest.approx(0.000244, abs=3e-6) and legs == pytest.approx(0.000196, abs=3e-6)
    assert (worst - continuous) / (0.000287 - continuous) == pytest.approx(0.40, abs=0.06)
    finer, _, _ = fly(SURVEY, step=0.0125)
    assert finer == pytest.approx(0.000228, abs=3e-6)
    assert (finer - continuous) / (worst - continuous) == pytest.approx(0.45, abs=0.08)


@pytest.mark.parametrize("continuous, worst_m, legs_m", [
    (False, 0.0000968, 0.0000556), pytest.param(True, 0.0000790, 0.0000521, marks=pytest.mark.slow)])
def test_the_transect_is_flown_within_1_cm(continuous, worst_m, legs_m):
    """0.097 mm after 100 s (0.079 mm in continuous time), 0.056 mm on the legs (0.052 mm); without the
    command feed-forward 0.33 cm and 0.20 cm."""
    worst, legs, _ = fly(TRANSECT, continuous=continuous)
    assert worst <= 0.01 and legs <= 0.01
    assert worst == pytest.approx(worst_m, abs=3e-6) and legs == pytest.approx(legs_m, abs=3e-6)


def test_slower_u_turns_lower_the_surveys_error():
    """U-turns at 0.8 m/s: 0.13 mm after 100 s, 0.08 mm on the lines (at 1 m/s 0.29 and 0.20 mm;
    without the command feed-forward 0.90 and 0.35 cm)."""
    rows = LawnmowerSurvey(lines=4, line_length=100.0, spacing=20.0, depth=10.0, speed=1.0, turn_speed=0.8).waypoints()
    worst, legs, _ = fly(rows)
    assert worst <= 0.01 and legs <= 0.005
    assert worst == pytest.approx(0.000128, abs=4e-6) and legs == pytest.approx(0.000082, abs=4e-6)


def test_the_fmus_parameters_make_the_same_trajectory():
    """trajectory_from_parameters is what the WaypointReference FMU flies for its parameters."""
    from controller.mission import trajectory_from_parameters

    values = {"waypoints": format_waypoints(MIXED, separator=";"), "speed": 1.1, "turn_radius": 12.0, "tau_max.N": 90.0}
    got = trajectory_from_parameters(values)
    want = WaypointTrajectory(MIXED, MissionSettings(speed=1.1, turn_radius=12.0), controller=NOMINAL.replace(tau_max_N=90.0))
    assert all(got.evaluate(t) == want.evaluate(t) for t in np.linspace(0.0, want.end_time, 501))
    assert trajectory_from_parameters({}).end_time == WaypointTrajectory(SURVEY).end_time  # the default table
    with pytest.raises(ParameterError, match=r"unknown WaypointReference parameter\(s\) \['radius'\]"):
        trajectory_from_parameters({"radius": 3.0})
    with pytest.raises(ParameterError, match="controller parameter u_min must be > 0"):
        trajectory_from_parameters({"u_min": -1.0})
    with pytest.raises(MissionError, match=r"^the mission cannot be flown: 3 problems\n  turn at waypoints 1 to 2"):
        trajectory_from_parameters({"tau_max.N": 0.1})


def test_a_lead_gives_way_to_the_start_from_rest():
    """A first leg of 30 m holds the start from rest to 1 m/s (18.75 m) and the right angle's arc
    (10 m) but not the full lead before the arc (10.6 m): the lead shrinks to the 1.25 m left."""
    tr = WaypointTrajectory([(0, 0, 5), (30, 0, 5), (30, 100, 5)], SETTINGS)
    assert tr.turns[0].lead == pytest.approx(1.25, abs=1e-9)
    assert tr.segments[0].end_distance == pytest.approx(18.75, abs=1e-9)

"""The ocean current: the OceanCurrent model and FMU, and the plant FMU in a current (FMI 2.0
and 3.0)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from auv_model import AUVModel, ParameterError, ned_to_body, relative_velocity
from auv_model.current import CurrentParameters, GaussMarkovPair, OceanCurrent, current_table
from fmu_src import interface as io

from fmi_helpers import Standalone


def folder(request, version):
    return request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")


@pytest.mark.parametrize("version", [2, 3])
def test_a_plant_at_rest_in_the_water_drifts_with_the_current(request, version):
    """tau = 0, nu_r(0) = 0 in a constant current: p(t) = p(0) + v_c t, nu_r = 0 throughout,
    and nu_r at the start comes from the current inputs of initialization."""
    eta0 = [4.0, -2.0, 10.0, 0.1, -0.2, 2.5]
    v_c = (0.3, -0.4, 0.05)
    nu0 = [*ned_to_body(*eta0[3:], *v_c), 0.0, 0.0, 0.0]
    starts = {**dict(zip(io.ETA0, eta0)), **dict(zip(io.NU0, nu0))}
    plant = Standalone(folder(request, version) / "AUVPlant.fmu", "plant", starts)
    plant.initialize(dict(zip(io.V_C, v_c)))
    assert np.abs(plant.get(io.NU_R)).max() < 1e-15
    h = 0.05
    for k in range(400):
        plant.step(k * h, h)
    out = plant.get(io.PLANT_OUTPUTS)
    plant.free()
    assert np.allclose(out[:3], np.array(eta0[:3]) + 20.0 * np.array(v_c), rtol=0, atol=1e-11)
    assert np.abs(out[12:15]).max() < 1e-14


@pytest.mark.parametrize("version", [2, 3])
def test_the_plant_in_a_varying_current_is_the_pure_model(request, version):
    """With current and its rate as inputs (a first-order hold over each step), the FMU's state
    is the pure model's bit for bit and nu_r is that of the state in the current at the step's
    end; at the start, nu_r comes from the current inputs of initialization."""
    plant = Standalone(folder(request, version) / "AUVPlant.fmu", "plant", {"eta0.x": 1.0, "nu0.u": 1.0})
    v_c0 = (0.2, 0.1, 0.0)
    plant.initialize(dict(zip(io.V_C, v_c0)))
    assert np.array_equal(plant.get(io.NU_R), [1.0 - 0.2, -0.1, 0.0])
    model = AUVModel()
    x = [1.0, 0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0]
    h = 0.05
    for k in range(100):
        t = k * h
        tau = (60.0, 5.0 * np.sin(0.1 * t), -3.0)
        v_c = (0.3 * np.cos(0.01 * t), 0.3 * np.sin(0.01 * t), 0.02)
        a_c = (-0.003 * np.sin(0.01 * t), 0.003 * np.cos(0.01 * t), 0.0)
        plant.set(dict(zip(io.PLANT_INPUTS, (*tau, *v_c, *a_c))))
        plant.step(t, h)
        x = model.advance(x, tau, h, 0.05, t, v_c, a_c)
        out = plant.get(io.PLANT_OUTPUTS)
        assert out[:12].tolist() == x
        end = [c + a * h for c, a in zip(v_c, a_c)]
        assert out[12:].tolist() == list(relative_velocity(x, x[6:], end))
    plant.free()
    assert 0.1 < abs(out[12] - out[6]) < 0.4  # the current showed in nu_r


# -- the OceanCurrent FMU ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def current_fmus(tmp_path_factory) -> dict[int, Path]:
    """OceanCurrent.fmu, FMI 2.0 and 3.0, with the native layer where gcc is present."""
    from cosim.build.python_fmus import build_fmu

    return {v: build_fmu("OceanCurrent", tmp_path_factory.mktemp(f"current{v}"), fmi_version=v) for v in (2, 3)}


def run_current(fmu, params: dict, h: float, stop: float, state_at: float | None = None) -> np.ndarray:
    """[t, v_c, v_c_dot] at every communication point of a standalone run."""
    current = Standalone(fmu, "current", params)
    current.initialize()
    n = round(stop / h)
    rows = [[0.0, *current.get(io.CURRENT)]]
    for k in range(n):
        current.step(k * h, h)
        rows.append([(k + 1) * h, *current.get(io.CURRENT)])
    current.free()
    return np.array(rows)


def test_the_current_parameters_are_validated_naming_the_range():
    cases = [
        ({"speed": -0.1}, "current parameter speed must be >= 0, got -0.1"),
        ({"time_constant": 0.0}, "current parameter time_constant must be > 0 s, got 0.0"),
        ({"seed": -1}, "current parameter seed must be a whole number from 0 to 2147483647, got -1"),
        ({"seed": 1.5}, "current parameter seed must be a whole number from 0 to 2147483647, got 1.5"),
        ({"direction": math.inf}, "current parameter direction must be a finite number, got inf"),
        ({"knot_interval": 40.0}, "current parameter knot_interval must be at most time_constant / 10 = 30 s"),
        ({"speed_sigma": -1.0}, "current parameter speed_sigma must be >= 0, got -1.0"),
    ]
    for changes, message in cases:
        with pytest.raises(ParameterError) as info:
            CurrentParameters(**changes)
        assert message in str(info.value)


@pytest.mark.parametrize("version", [2, 3])
def test_the_current_fmu_declares_its_interface(current_fmus, version):
    fmu = current_fmus[version]
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    variables = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "output"] == list(io.CURRENT)
    assert variables["seed"].type == ("Integer" if version == 2 else "Int32")
    assert [(n, variables[n].start) for n, *_ in current_table()] == [
        (n, str(d) if isinstance(d, int) else repr(d)) for n, d, *_ in current_table()]
    assert variables["v_c_dot.x"].unit == "m/s2" and variables["direction"].unit == "rad"
    assert all(u.dependencies == [] for u in md.outputs)


@pytest.mark.parametrize("version", [2, 3])
def test_constant_and_rotating_currents_are_exact(current_fmus, version):
    fmu = current_fmus[version]
    rows = run_current(fmu, {"speed": 0.5, "direction": 1.57, "vertical": 0.05}, 0.5, 10.0)
    assert np.array_equal(rows[:, 1:], np.tile([0.5 * math.cos(1.57), 0.5 * math.sin(1.57), 0.05, 0, 0, 0],
                                               (len(rows), 1)))
    rows = run_current(fmu, {"speed": 0.3, "rotation_period": 600.0}, 1.0, 600.0)
    t, w = rows[:, 0], 2 * math.pi / 600.0
    expected = np.column_stack((0.3 * np.cos(w * t), 0.3 * np.sin(w * t), 0 * t,
                                -0.3 * w * np.sin(w * t), 0.3 * w * np.cos(w * t), 0 * t))
    assert np.allclose(rows[:, 1:], expected, rtol=0, atol=1e-15)


GM = {"speed": 0.3, "speed_sigma": 0.1, "direction": 0.5, "direction_sigma": 0.2, "time_constant": 300.0, "seed": 11}


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_the_gauss_markov_current_is_the_same_at_any_step(current_fmus, version):
    """The realization depends on the seed and the time only: h = 0.01 and 0.1 give the same
    values at their common times, those of the pure model; another seed another realization;
    v_c_dot is the derivative of v_c."""
    fmu = current_fmus[version]
    fine = run_current(fmu, GM, 0.01, 600.0)
    coarse = run_current(fmu, GM, 0.1, 600.0)
    assert np.allclose(fine[::10, 1:], coarse[:, 1:], rtol=0, atol=1e-13)
    pure = OceanCurrent(CurrentParameters(**GM))
    assert np.allclose(coarse[:, 1:], [[*a, *b] for a, b in map(pure.evaluate, coarse[:, 0])], rtol=0, atol=1e-13)
    other = run_current(fmu, {**GM, "seed": 12}, 0.1, 600.0)
    assert np.abs(other[:, 1:3] - coarse[:, 1:3]).max() > 0.05
    # the rate is the derivative of the velocity: central differences on the fine run agree to
    # 0.1 % of its largest value (their error is largest where the spline's curvature jumps, at knots)
    numeric = (fine[2:, 1:4] - fine[:-2, 1:4]) / 0.02
    largest = np.abs(fine[:, 4:7]).max()
    assert largest > 1e-3 and np.abs(numeric - fine[1:-1, 4:7]).max() < 1e-3 * largest


def _autocorrelation_time(x: np.ndarray, dt: float, lag: float) -> float:
    """T from the normalized autocovariance at ``lag``: rho(lag) = exp(-lag / T)."""
    k = round(lag / dt)
    x = x - x.mean()
    rho = (x[k:] * x[:-k]).mean() / x.var()
    return -lag / math.log(rho)


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_the_gauss_markov_current_has_its_statistics(current_fmus, version):
    """20 seeds of 30 000 s (2000 correlation times in all), sampled every 5 s through the FMU:
    the speed's and direction's means, standard deviations and correlation times are the
    parameters within four standard errors of such a record (mean: sigma sqrt(2 T / L); the
    variance and the correlation time at lag T: a relative sqrt(2 T / L), about 3 %)."""
    fmu = current_fmus[version]
    speeds, directions = [], []
    for seed in range(20):  # a mean speed of 10 sigma: the speed stays positive (its direction is atan2's)
        rows = run_current(fmu, {**GM, "speed": 1.0, "seed": seed}, 5.0, 30000.0)
        speeds.append(np.hypot(rows[:, 1], rows[:, 2]))
        directions.append(np.arctan2(rows[:, 2], rows[:, 1]))
    s, d = np.concatenate(speeds), np.concatenate(directions)
    rel = 4 * math.sqrt(2 * 300.0 / (20 * 30000.0))  # 0.127 relative on the variance
    assert abs(s.mean() - 1.0) < 4 * 0.1 * math.sqrt(2 * 300.0 / 600000.0)
    assert abs(d.mean() - 0.5) < 4 * 0.2 * math.sqrt(2 * 300.0 / 600000.0)
    assert abs(s.var() / 0.1**2 - 1) < rel and abs(d.var() / 0.2**2 - 1) < rel
    for series in (speeds, directions):
        times = [_autocorrelation_time(x, 5.0, 300.0) for x in series]
        assert abs(np.mean(times) / 300.0 - 1) < rel


def test_the_knots_are_the_exact_discretization():
    """On the knots the process is the AR(1) y_{j+1} = phi y_j + sqrt(1 - phi^2) n_j: 200 000
    knots have mean 0, variance 1 and lag-one coefficient phi = exp(-dt / T) within four
    standard errors; the spline passes through the knots."""
    process = GaussMarkovPair(300.0, 10.0, 3)
    knots = np.array(process.knots(200_000))
    phi, n = math.exp(-10.0 / 300.0), len(knots)
    se = math.sqrt((1 + phi) / (1 - phi) / n)  # of the mean of an AR(1)
    assert np.all(np.abs(knots.mean(axis=0)) < 4 * se)
    assert np.all(np.abs(knots.var(axis=0) - 1) < 4 * math.sqrt(2 * (1 + phi**2) / (1 - phi**2) / n))
    lag1 = (knots[1:] * knots[:-1]).sum(axis=0) / (knots[:-1] ** 2).sum(axis=0)
    assert np.all(np.abs(lag1 - phi) < 4 * math.sqrt((1 - phi**2) / n))
    on_knots = np.array([process.evaluate(10.0 * j)[:2] for j in range(0, 500)])
    assert np.array_equal(on_knots, knots[1:501])


@pytest.mark.parametrize("version", [2, 3])
def test_the_current_state_round_trip_restores_the_generator(current_fmus, version):
    """get state -> steps -> set state -> the same steps, also serialized: the generator and
    its knots are part of the state (the run goes past more knots than are kept)."""
    current = Standalone(current_fmus[version], "current", {**GM, "time_constant": 60.0})
    current.initialize()
    h = 1.0
    for k in range(300):
        current.step(k * h, h)
    raw = current.inst.fmu
    if version == 2:
        get, set_, serialize, deserialize = (raw.getFMUstate, raw.setFMUstate, raw.serializeFMUstate,
                                             raw.deSerializeFMUstate)
    else:
        get, set_, serialize, deserialize = (raw.getFMUState, raw.setFMUState, raw.serializeFMUState,
                                             raw.deserializeFMUState)
    state = get()
    serialized = serialize(state)
    runs = []
    for restore in (None, state, deserialize(serialized)):
        if restore is not None:
            set_(restore)
        out = []
        for k in range(300, 700):
            current.step(k * h, h)
            out.append(current.get(io.CURRENT))
        runs.append(np.array(out))
    current.free()
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


@pytest.mark.parametrize("version", [2, 3])
def test_a_bad_current_parameter_is_refused_naming_it(current_fmus, version):
    from cosim.errors import FMUError

    setter = "fmi2SetInteger" if version == 2 else "fmi3SetInt32"
    with pytest.raises(FMUError) as info:
        Standalone(current_fmus[version], "current", {"seed": -3})
    assert info.value.log.startswith(f"OceanCurrent 'current': {setter}: current parameter seed must be a whole "
                                     "number from 0 to 2147483647, got -3")
    current = Standalone(current_fmus[version], "current", {"knot_interval": 31.0})
    with pytest.raises(FMUError) as info:
        current.initialize()
    assert "knot_interval must be at most time_constant / 10 = 30 s" in info.value.log

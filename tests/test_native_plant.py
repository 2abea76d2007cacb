"""The native C plant FMU AUVPlantC: built for real, run through fmpy, checked against auv_model."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from ctypes import byref

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy
from fmpy.validation import validate_fmu

from auv_model import CANONICAL, AUVModel, parameter_table, relative_velocity, rk4_integrate, settings_table
from fmu_src.interface import ETA, ETA0, NU, NU0, NU_R, TAU, V_C, V_C_DOT
from cosim.build.native_plant import (
    MODEL_IDENTIFIER,
    NativeBuildError,
    build_native_plant,
    native_compiler_available,
)

pytestmark = pytest.mark.skipif(not native_compiler_available(), reason="no C compiler (gcc) on the PATH")

STEP = 0.05
STOP_TIME = 300.0
STATE = ETA + NU
INITIAL_STATE = ETA0 + NU0
#: A non-trivial initial state (rolled, pitched, yawed, moving); the 5-DOF plant needs phi = p = 0.
X0 = (1.0, -2.0, 3.0, 0.1, 0.05, 0.3, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0)
X0_5DOF = (1.0, -2.0, 3.0, 0.0, 0.05, 0.3, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory) -> Path:
    return build_native_plant(tmp_path_factory.mktemp("native_plant"))


@pytest.fixture(scope="module")
def unpacked(fmu_path):
    model_description = read_model_description(str(fmu_path))
    return model_description, extract(str(fmu_path))


class Plant:
    """A thin driver of one AUVPlantC instance through fmpy, wired by variable name."""

    def __init__(self, unpacked, messages: list[tuple[int, str]] | None = None, instance_name: str = "plant"):
        model_description, unzipdir = unpacked
        self.vr = {v.name: v.valueReference for v in model_description.modelVariables}
        self.messages = [] if messages is None else messages

        def logger(component, name, status, category, message):
            self.messages.append((status, message.decode("utf-8")))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(callbacks))  # formats the printf-style message before it reaches Python
        self.fmu = FMU2Slave(guid=model_description.guid, unzipDirectory=unzipdir,
                             modelIdentifier=model_description.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate(callbacks=callbacks)
        self.state_vrs = [self.vr[n] for n in STATE]
        self.tau_vrs = [self.vr[n] for n in TAU]

    def initialize(self, parameters: dict[str, float] | None = None, x0=None, five_dof: bool = False) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        parameters = dict(parameters or {})
        if x0 is not None:
            parameters.update(zip(INITIAL_STATE, x0))
        if parameters:
            self.fmu.setReal([self.vr[n] for n in parameters], [float(v) for v in parameters.values()])
        self.fmu.setBoolean([self.vr["five_dof"]], [five_dof])
        self.fmu.exitInitializationMode()

    def state(self) -> np.ndarray:
        return np.array(self.fmu.getReal(self.state_vrs))

    def step(self, t: float, h: float, tau) -> None:
        self.fmu.setReal(self.tau_vrs, [float(x) for x in tau])
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def free(self) -> None:
        try:  # after a call that returned an error, only freeing is allowed
            self.fmu.terminate()
        except FMICallException:
            pass
        self.fmu.freeInstance()


def error_messages(messages) -> str:
    return "\n".join(text for status, text in messages if status >= 3)


def stabilised_tau(t: float, x) -> tuple[float, float, float]:
    """A deterministic varying input: sinusoids in X, M, N plus a sampled pitch and yaw-rate damper.

    The open-loop vehicle is pitch-unstable (the Munk moment); without the damper it tumbles
    through theta = +-90 deg within a few minutes.
    """
    theta, q, r = x[4], x[10], x[11]
    X = 66.2 + 40.0 * math.sin(0.1 * t)
    M = 20.0 * (0.1 * math.sin(0.05 * t) - theta) - 40.0 * q + 0.5 * math.sin(0.23 * t)
    N = 2.0 * math.sin(0.03 * t) - 30.0 * r + 0.5 * math.sin(0.17 * t)
    return X, M, N


def python_reference(params, five_dof: bool, x0, steps: int, h: float = STEP):
    """The pure plant stepped like the FMU: tau from the state at t_k, held over [t_k, t_k + h]."""
    model = AUVModel(params, five_dof=five_dof)
    x = np.array(x0, dtype=float)
    states, taus = [x], []
    for k in range(steps):
        t = k * h
        tau = stabilised_tau(t, x)
        x = rk4_integrate(lambda _t, xi, tau=tau: model.derivative(xi, tau), t, x, h, 0.05)
        states.append(x)
        taus.append(tau)
    return np.array(states), taus


def run_native(unpacked, params, five_dof: bool, x0, taus, h: float = STEP) -> np.ndarray:
    plant = Plant(unpacked)
    try:
        plant.initialize(params.as_dict(), x0=x0, five_dof=five_dof)
        states = [plant.state()]
        for k, tau in enumerate(taus):
            plant.step(k * h, h, tau)
            states.append(plant.state())
    finally:
        plant.free()
    return np.array(states)


# -- the FMU file ---------------------------------------------------------------------------


def test_fmu_validates_and_contains_the_library_and_sources(fmu_path):
    assert validate_fmu(str(fmu_path)) == []
    names = set(zipfile.ZipFile(fmu_path).namelist())
    assert {"modelDescription.xml", f"binaries/linux64/{MODEL_IDENTIFIER}.so", "sources/auv_plant.c",
            "sources/auv_plant_variables.h"} <= names


def test_interface_matches_the_python_tables(fmu_path):
    md = read_model_description(str(fmu_path))
    variables = {v.name: v for v in md.modelVariables}
    index = {v.name: i for i, v in enumerate(md.modelVariables, start=1)}
    assert md.coSimulation.modelIdentifier == MODEL_IDENTIFIER
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    for name in STATE:
        v = variables[name]
        assert (v.causality, v.variability, v.initial, v.type, v.start) == (
            "output", "continuous", "calculated", "Real", None)
    for name in TAU:
        v = variables[name]
        assert (v.causality, v.variability, v.type, float(v.start)) == ("input", "continuous", "Real", 0.0)
    for name, default, unit, description in parameter_table():
        v = variables[name]
        assert (v.causality, v.variability, v.type) == ("parameter", "fixed", "Real")
        assert float(v.start) == default and v.unit == unit.replace(" ", ".")
        assert v.description == f"{description} [{unit}]"
    assert len(parameter_table()) == 30
    for name in INITIAL_STATE:
        assert variables[name].causality == "parameter" and float(variables[name].start) == 0.0
    settings = {name: default for name, default, *_ in settings_table()}
    assert variables["five_dof"].type == "Boolean" and variables["five_dof"].start == "false"
    assert settings["five_dof"] is False
    assert variables["max_substep"].unit == "s" and float(variables["max_substep"].start) == settings["max_substep"]
    assert variables["m"].description == "mass [kg]"
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert (units["N.m"].kg, units["N.m"].m, units["N.m"].s) == (1, 2, -2)
    assert (units["kg.m2/s"].kg, units["kg.m2/s"].m, units["kg.m2/s"].s) == (1, 2, -1)
    # the state outputs depend on no input; nu_r = nu_1 - R^T v_c on the current input (in model
    # exchange; conservative for a co-simulation step) and the states it takes; at initialization each
    # state output on its x0 parameter, nu_r on its x0 parameters and the current inputs of initialization
    assert {u.variable.name for u in md.outputs} == set(STATE + NU_R)
    dependencies = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert all(dependencies[name] == [] for name in STATE)
    assert dependencies["nu_r.u"] == ["eta.theta", "eta.psi", "nu.u", "v_c.x", "v_c.y", "v_c.z"]
    initial = [(u.variable.name, [d.name for d in u.dependencies or ()]) for u in md.initialUnknowns]
    assert initial[:12] == [(name, [name0]) for name, name0 in zip(STATE, INITIAL_STATE)]
    assert initial[12] == ("nu_r.u", ["eta0.theta", "eta0.psi", "nu0.u", "v_c.x", "v_c.y", "v_c.z"])
    derivatives = [f"der({name})" for name in STATE]
    assert sorted(index[n] for n in [*STATE, *NU_R, *derivatives]) == [index[u.variable.name] for u in md.initialUnknowns]


def test_interface_is_that_of_the_python_plant_fmu(fmu_path, tmp_path):
    """Drop-in replacement: the same names, causalities, variabilities, types, initial, units and starts."""
    pytest.importorskip("pythonfmu")
    from cosim.build.python_fmus import build_fmu

    def start(text):
        if text in (None, "true", "false"):
            return text
        return float(text)

    def interface(path):
        md = read_model_description(str(path))
        table = {
            v.name: (v.causality, v.variability, v.type, v.initial, v.unit, v.description, start(v.start))
            for v in md.modelVariables
        }
        structure = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
        initial = {u.variable.name: None if u.dependencies is None else [d.name for d in u.dependencies]
                   for u in md.initialUnknowns}
        return table, structure, initial

    native, python = interface(fmu_path), interface(build_fmu("AUVPlant", tmp_path))
    assert native[0] == python[0]
    assert native[1] == python[1] and native[2] == python[2]


def test_missing_compiler_is_a_clear_error(tmp_path):
    assert not native_compiler_available("no-such-cc-xyz")
    with pytest.raises(NativeBuildError, match="no C compiler found.*no-such-cc-xyz"):
        build_native_plant(tmp_path, compiler="no-such-cc-xyz")


# -- physics against the closed form and the pure model -----------------------------------


def test_constant_thrust_reaches_the_steady_surge_speed(unpacked):
    """X = 66.2 N from rest: 66.2 = 49 u + 16 u^2 after 300 s (time constant 196/49 = 4 s)."""
    plant = Plant(unpacked)
    try:
        plant.initialize()
        for k in range(round(STOP_TIME / STEP)):
            plant.step(k * STEP, STEP, (66.2, 0.0, 0.0))
        x = plant.state()
    finally:
        plant.free()
    u_steady = (-49.0 + math.sqrt(49.0**2 + 64.0 * 66.2)) / 32.0
    assert x[6] == pytest.approx(u_steady, abs=1e-6)
    assert x[0] == pytest.approx(u_steady * STOP_TIME, rel=0.05)
    assert np.all(x[[1, 2, 3, 4, 5, 7, 8, 9, 10, 11]] == 0.0)


@pytest.mark.parametrize(
    "params, five_dof",
    [(CANONICAL, False), (CANONICAL.with_couplings(), False), (CANONICAL, True)],
    ids=["6dof-diagonal", "6dof-couplings", "5dof"],
)
def test_matches_the_pure_python_plant_over_300_s(unpacked, params, five_dof):
    steps = round(STOP_TIME / STEP)
    x0 = X0_5DOF if five_dof else X0
    reference, taus = python_reference(params, five_dof, x0, steps)
    native = run_native(unpacked, params, five_dof, x0, taus)
    assert native.shape == reference.shape == (steps + 1, 12)
    error = np.abs(native - reference)
    assert error[:, :3].max() <= 1e-9  # position [m]
    assert error[:, 3:].max() <= 1e-9  # angles [rad], velocities [m/s, rad/s]
    # the run is not trivial: it turns, pitches and (in 6-DOF) rolls
    assert np.abs(reference[:, 5]).max() > 1.0 and np.abs(reference[:, 4]).max() > 0.05
    if five_dof:
        assert np.all(native[:, 3] == 0.0) and np.all(native[:, 9] == 0.0)
    else:
        assert np.abs(native[:, 3] - X0[3]).max() > 0.1


def test_substeps_follow_max_substep(unpacked):
    """One step of h = 0.2 with max_substep 0.05 is four RK4 substeps of 0.05, as in rk4_integrate."""
    tau = (100.0, 1.0, -2.0)
    model = AUVModel(CANONICAL)
    expected = rk4_integrate(lambda _t, x: model.derivative(x, tau), 0.0, np.array(X0), 0.2, 0.05)
    one_substep = rk4_integrate(lambda _t, x: model.derivative(x, tau), 0.0, np.array(X0), 0.2, 0.2)
    plant = Plant(unpacked)
    try:
        plant.initialize(x0=X0)
        plant.step(0.0, 0.2, tau)
        x = plant.state()
    finally:
        plant.free()
    assert np.abs(x - expected).max() <= 1e-14
    assert np.abs(x - one_substep).max() > 1e-9


# -- in an ocean current ---------------------------------------------------------------------


def current_at(t: float) -> tuple[list[float], list[float]]:
    """A current that turns and changes speed: (v_c, v_c_dot) at t, NED, with a vertical part."""
    speed, heading = 0.4 + 0.1 * math.sin(0.02 * t), 0.3 + 0.01 * t
    v_c = [speed * math.cos(heading), speed * math.sin(heading), 0.05 * math.sin(0.05 * t)]
    speed_dot = 0.002 * math.cos(0.02 * t)
    v_c_dot = [speed_dot * math.cos(heading) - 0.01 * speed * math.sin(heading),
               speed_dot * math.sin(heading) + 0.01 * speed * math.cos(heading), 0.0025 * math.cos(0.05 * t)]
    return v_c, v_c_dot


CURRENTS = {
    "constant": lambda t: ([0.5, -0.2, 0.0], [0.0, 0.0, 0.0]),
    "turning": current_at,
    "rate-only": lambda t: ([0.0, 0.0, 0.0], [0.01, 0.0, -0.002]),
}


def python_in_current(params, five_dof, x0, steps, current, h=STEP):
    """The pure plant in the current (AUVModel.advance, relative_velocity), stepped like the FMU."""
    model = AUVModel(params, five_dof=five_dof)
    x = list(map(float, x0))
    v_c, _ = current(0.0)
    states, inputs = [[*x, *relative_velocity(x, x[6:], v_c)]], []
    for k in range(steps):
        t = k * h
        tau = stabilised_tau(t, x)
        v_c, v_c_dot = current(t)
        x = model.advance(x, tau, h, 0.05, t, v_c, v_c_dot)
        held = v_c if not any(v_c_dot) else [c + a * h for c, a in zip(v_c, v_c_dot)]
        states.append([*x, *relative_velocity(x, x[6:], held)])
        inputs.append((tau, v_c, v_c_dot))
    return np.array(states), inputs


def native_in_current(unpacked, params, five_dof, x0, inputs, v_c0, h=STEP) -> np.ndarray:
    plant = Plant(unpacked)
    names = STATE + NU_R
    try:
        plant.fmu.setupExperiment(startTime=0.0)
        plant.fmu.enterInitializationMode()
        values = {**params.as_dict(), **dict(zip(INITIAL_STATE, x0)), **dict(zip(V_C, v_c0))}
        plant.fmu.setReal([plant.vr[n] for n in values], list(values.values()))
        plant.fmu.setBoolean([plant.vr["five_dof"]], [five_dof])
        plant.fmu.exitInitializationMode()
        states = [plant.fmu.getReal([plant.vr[n] for n in names])]
        for k, (tau, v_c, v_c_dot) in enumerate(inputs):
            plant.fmu.setReal([plant.vr[n] for n in TAU + V_C + V_C_DOT], [*tau, *v_c, *v_c_dot])
            plant.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            states.append(plant.fmu.getReal([plant.vr[n] for n in names]))
    finally:
        plant.free()
    return np.array(states)


@pytest.mark.parametrize("current", list(CURRENTS))
@pytest.mark.parametrize(
    "params, five_dof", [(CANONICAL, False), (CANONICAL.with_couplings(), False), (CANONICAL, True)],
    ids=["6dof-diagonal", "6dof-couplings", "5dof"],
)
def test_in_a_current_the_native_plant_is_the_python_plant_to_the_last_bit(unpacked, params, five_dof, current):
    """The state and nu_r over 300 s in a constant, a turning and a starting current (first-order
    hold of v_c over each step): the C plant's operations are the Python plant's, in its order."""
    steps = round(STOP_TIME / STEP)
    x0 = X0_5DOF if five_dof else X0
    reference, inputs = python_in_current(params, five_dof, x0, steps, CURRENTS[current])
    native = native_in_current(unpacked, params, five_dof, x0, inputs, CURRENTS[current](0.0)[0])
    assert native.shape == reference.shape == (steps + 1, 15)
    assert np.array_equal(native, reference)
    # the current moved the vehicle: the track differs from the still-water one by metres
    still, _ = python_reference(params, five_dof, x0, steps)
    assert np.abs(native[:, :2] - still[:, :2]).max() > 1.0
    # nu_r differs from nu by the current (of the rate-only one: v_c_dot h after each step)
    assert np.abs(native[:, 12:] - native[:, 6:9]).max() > (4e-4 if current == "rate-only" else 0.1)


def test_the_current_is_part_of_the_fmu_state(unpacked):
    """nu_r after restoring a state saved in another current is that state's (the current the
    plant integrated with travels in the FMU state)."""
    plant = Plant(unpacked)
    vrs = [plant.vr[n] for n in TAU + V_C + V_C_DOT]
    try:
        plant.initialize()
        plant.fmu.setReal(vrs, [66.2, 0.0, 0.0, 0.5, 0.0, 0.0, 0.01, 0.0, 0.0])
        plant.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=STEP)
        saved, at_save = plant.fmu.getFMUstate(), plant.fmu.getReal([plant.vr[n] for n in NU_R])
        plant.fmu.setReal(vrs, [66.2, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
        plant.fmu.doStep(currentCommunicationPoint=STEP, communicationStepSize=STEP)
        assert plant.fmu.getReal([plant.vr[n] for n in NU_R]) != at_save
        plant.fmu.setFMUstate(saved)
        assert plant.fmu.getReal([plant.vr[n] for n in NU_R]) == at_save
        assert at_save[0] == pytest.approx(plant.state()[6] - (0.5 + 0.01 * STEP), abs=1e-15)
        plant.fmu.freeFMUstate(saved)
    finally:
        plant.free()


def test_a_current_that_is_not_finite_is_an_error_naming_it(unpacked):
    messages: list[tuple[int, str]] = []
    plant = Plant(unpacked, messages)
    try:
        plant.fmu.setupExperiment(startTime=0.0)
        plant.fmu.enterInitializationMode()
        plant.fmu.setReal([plant.vr["v_c.y"]], [math.inf])
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
            plant.fmu.exitInitializationMode()
        assert "input v_c.y is not finite at t = 0 s: got inf" in error_messages(messages)
    finally:
        plant.fmu.freeInstance()
    plant = Plant(unpacked, messages)
    try:
        plant.initialize()
        plant.fmu.setReal([plant.vr["v_c_dot.z"]], [math.nan])
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            plant.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=STEP)
        assert "input v_c_dot.z is not finite at t = 0 s: got nan" in error_messages(messages)
        assert np.array_equal(plant.state(), np.zeros(12))
    finally:
        plant.fmu.freeInstance()


# -- errors ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, named",
    [
        ({"m": -1.0}, "vehicle parameter m must be > 0, got -1"),
        ({"M_qq": 1.0}, "vehicle parameter M_qq must be <= 0"),
        ({"Y_rdot": -20.0}, "Y_rdot == N_vdot"),
        ({"Y_r": -1000.0, "N_v": -1000.0}, "linear damping matrix must be positive semidefinite"),
        ({"X_udot": 1e6}, "the mass matrix M = M_RB + M_A must be positive definite"),
        ({"I_y": math.nan}, "vehicle parameter I_y must be a finite number, got nan"),
        ({"max_substep": 0.0}, "plant setting max_substep must be a finite number > 0 s, got 0"),
    ],
    ids=["negative-mass", "positive-quadratic-damping", "non-symmetric-coupling", "active-damping",
         "indefinite-mass", "nan-parameter", "zero-substep"],
)
def test_invalid_parameters_fail_initialization_with_a_message(unpacked, changes, named):
    messages: list[tuple[int, str]] = []
    plant = Plant(unpacked, messages)
    try:
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
            plant.initialize(changes)
        assert named in error_messages(messages)
        assert np.isfinite(plant.state()).all()
    finally:
        plant.fmu.freeInstance()


def test_five_dof_needs_zero_initial_roll(unpacked):
    messages: list[tuple[int, str]] = []
    plant = Plant(unpacked, messages)
    try:
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode"):
            plant.initialize(x0=X0, five_dof=True)
        assert "with five_dof = true, eta0.phi and nu0.p must be 0 (got 0.1 and 0)" in error_messages(messages)
    finally:
        plant.fmu.freeInstance()


def test_nan_input_is_an_error_and_outputs_stay_finite(unpacked):
    messages: list[tuple[int, str]] = []
    plant = Plant(unpacked, messages)
    try:
        plant.initialize(x0=X0)
        plant.step(0.0, STEP, (66.2, 0.0, 0.0))
        before = plant.state()
        with pytest.raises(FMICallException, match="fmi2DoStep.*status 3"):
            plant.step(STEP, STEP, (66.2, math.nan, 0.0))
        assert "input tau.M is not finite at t = 0.05 s" in error_messages(messages)
        after = plant.state()
        assert np.isfinite(after).all() and np.array_equal(after, before)
    finally:
        plant.fmu.freeInstance()


def test_pitch_singularity_is_an_error_naming_theta(unpacked):
    messages: list[tuple[int, str]] = []
    plant = Plant(unpacked, messages)
    try:
        plant.initialize(x0=(0.0, 0.0, 0.0, 0.0, math.pi / 2, 0.0) + (0.0,) * 6)
        with pytest.raises(FMICallException, match="fmi2DoStep"):
            plant.step(0.0, STEP, (0.0, 0.0, 0.0))
        text = error_messages(messages)
        assert "pitch angle theta = 90 deg at t = 0 s" in text and "singularity" in text
        assert np.isfinite(plant.state()).all()
    finally:
        plant.fmu.freeInstance()


def test_parameters_are_fixed_after_initialization(unpacked):
    messages: list[tuple[int, str]] = []
    plant = Plant(unpacked, messages)
    try:
        plant.initialize()
        with pytest.raises(FMICallException, match="fmi2SetReal"):
            plant.fmu.setReal([plant.vr["m"]], [200.0])
        assert "parameter m" in error_messages(messages)
    finally:
        plant.free()


# -- FMU state, instances, reset, process lifetime ----------------------------------------


def test_state_get_set_and_serialization_round_trip(unpacked):
    plant = Plant(unpacked)
    taus = [stabilised_tau(k * STEP, X0) for k in range(200)]
    try:
        plant.initialize(CANONICAL.with_couplings().as_dict(), x0=X0)
        for k in range(100):
            plant.step(k * STEP, STEP, taus[k])
        saved = plant.fmu.getFMUstate()
        serialized = plant.fmu.serializeFMUstate(saved)

        def continue_run():
            for k in range(100, 200):
                plant.step(k * STEP, STEP, taus[k])
            return plant.state()

        first = continue_run()
        plant.fmu.setFMUstate(saved)
        second = continue_run()
        restored = plant.fmu.deSerializeFMUstate(serialized)
        plant.fmu.setFMUstate(restored)
        third = continue_run()
        plant.fmu.freeFMUstate(saved)
        plant.fmu.freeFMUstate(restored)
    finally:
        plant.free()
    assert not np.array_equal(first, np.array(X0))
    assert np.array_equal(first, second) and np.array_equal(first, third)


def test_two_instances_are_independent(unpacked):
    def alone(params, x0, X):
        plant = Plant(unpacked)
        try:
            plant.initialize(params, x0=x0)
            for k in range(200):
                plant.step(k * STEP, STEP, (X, 0.5, -0.5))
            return plant.state()
        finally:
            plant.free()

    heavy = {"m": 250.0}
    a, b = Plant(unpacked, instance_name="a"), Plant(unpacked, instance_name="b")
    try:
        a.initialize(heavy, x0=X0)
        b.initialize({}, x0=None)
        for k in range(200):
            a.step(k * STEP, STEP, (66.2, 0.5, -0.5))
            b.step(k * STEP, STEP, (120.0, 0.5, -0.5))
        xa, xb = a.state(), b.state()
    finally:
        a.free()
        b.free()
    assert np.array_equal(xa, alone(heavy, X0, 66.2))
    assert np.array_equal(xb, alone({}, None, 120.0))
    assert not np.array_equal(xa, xb)


def test_reset_restores_the_defaults(unpacked):
    plant = Plant(unpacked)
    try:
        plant.initialize({"m": 250.0}, x0=X0)
        plant.step(0.0, STEP, (66.2, 0.0, 0.0))
        plant.fmu.reset()
        plant.fmu.setupExperiment(startTime=0.0)
        plant.fmu.enterInitializationMode()
        assert plant.fmu.getReal([plant.vr["m"]]) == [183.0]
        plant.fmu.reset()
        plant.initialize()
        assert np.array_equal(plant.state(), np.zeros(12))
        plant.step(0.0, STEP, (66.2, 0.0, 0.0))
        assert plant.state()[6] > 0.0
    finally:
        plant.free()


def test_a_process_that_simulates_and_frees_the_fmu_exits_cleanly(fmu_path):
    script = textwrap.dedent(
        f"""
        import fmpy
        result = fmpy.simulate_fmu({str(fmu_path)!r}, stop_time=10.0, output_interval=0.05,
                                   start_values={{"tau.X": 66.2, "nu0.u": 0.5}})
        u = result["nu.u"][-1]
        assert 0.9 < u < 1.1, u
        print("u", u)
        """
    )
    completed = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.startswith("u ")


# -- other importers -------------------------------------------------------------------------

_IMPORTER_SCRIPTS = {
    "libcosimpy": """
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave
        execution = CosimExecution.from_step_size(step_size=50_000_000)  # ns
        index = execution.add_local_slave(CosimLocalSlave(fmu_path={fmu!r}, instance_name="plant"))
        refs = {{v.name.decode(): v.reference for v in execution.slave_variables(index)}}
        execution.real_initial_value(index, refs["tau.X"], 66.2)
        execution.real_initial_value(index, refs["eta0.z"], 2.0)
        execution.boolean_initial_value(index, refs["five_dof"], True)
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer)
        execution.simulate_until(300_000_000_000)
        print("RESULT", *observer.last_real_values(index, [refs["nu.u"], refs["eta.z"]]))
    """,
    "ecospy": """
        from ecospy.EcosSimulation import EcosSimulation
        from ecospy.EcosSimulationStructure import EcosSimulationStructure
        structure = EcosSimulationStructure()
        structure.add_model("plant", {fmu!r})
        structure.add_parameter_set("init", {{"plant::tau.X": 66.2, "plant::eta0.z": 2.0, "plant::five_dof": True}})
        with EcosSimulation(structure=structure, step_size=0.05) as sim:
            sim.init(parameter_set="init")
            sim.step_until(300.0)
            print("RESULT", sim.get_real("plant::nu.u"), sim.get_real("plant::eta.z"))
            sim.terminate()
    """,
}


@pytest.mark.parametrize("importer", sorted(_IMPORTER_SCRIPTS))
def test_runs_in_other_importers(fmu_path, importer):
    """libcosim and ecos load the FMU, apply start values by name and step it like fmpy does."""
    pytest.importorskip(importer)
    script = textwrap.dedent(_IMPORTER_SCRIPTS[importer]).format(fmu=str(fmu_path))
    completed = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr[-2000:]
    line = next(line for line in completed.stdout.splitlines() if line.startswith("RESULT"))
    u, z = map(float, line.split()[1:])
    assert u == pytest.approx((-49.0 + math.sqrt(49.0**2 + 64.0 * 66.2)) / 32.0, abs=1e-9)
    assert z == 2.0


@pytest.mark.slow
def test_replaces_the_python_plant_in_the_spiral_system(tmp_path):
    """The closed spiral loop (project master, Gauss-Seidel, h = 0.05 s, 300 s) with AUVPlantC as
    ``plant`` gives the same plant trajectory as with the pythonfmu AUVPlant."""
    pytest.importorskip("pythonfmu")
    script = textwrap.dedent(
        f"""
        from pathlib import Path
        import numpy as np
        from cosim.engine.master import RunSettings, run_system
        from cosim.spiral.scenario import spiral_system
        from cosim.build.python_fmus import build_all
        from cosim.build.native_plant import build_native_plant
        folder = Path({str(tmp_path)!r})
        build_all(folder)
        native = build_native_plant(folder)
        python = run_system(spiral_system(folder), RunSettings()).result
        c = run_system(spiral_system(folder).replace_component("plant", native), RunSettings()).result
        error = np.sqrt(sum((c[f"plant.eta.{{k}}"] - c[f"reference.p_d.{{k}}"]) ** 2 for k in "xyz"))
        names = [n for n in python.dtype.names if n.startswith("plant.")]
        print("RESULT", len(c), max(float(np.abs(python[n] - c[n]).max()) for n in names), float(error[-1]))
        """
    )
    completed = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    lines = [line for line in completed.stdout.splitlines() if line.startswith("RESULT")]
    assert lines, f"exit status {completed.returncode}: {completed.stderr[-3000:]}"
    rows, difference, final_error = map(float, lines[0].split()[1:])
    assert rows == round(STOP_TIME / STEP) + 1
    assert difference <= 1e-9
    assert final_error == pytest.approx(2.59e-6, rel=0.05)  # compensated, h = 0.05 s, the default controller


# -- build-time parameter defaults --------------------------------------------------------


def test_build_param_is_applied_to_the_native_plant_and_invalid_defaults_are_refused(tmp_path):
    """``build --param plant.m=250``: the native plant's model description and compiled defaults
    say 250, so a run that sets nothing steps as the Python plant built with m = 250, to the last
    bit; a default the plant would refuse is refused before anything is built, with its message."""
    from cosim.build.native_plant import NativeBuildError, build_native_plant
    from cosim.build.python_fmus import build_fmu
    from fmi_helpers import Standalone

    native = build_native_plant(tmp_path / "c", start_values={"m": 250.0, "eta0.z": 3.0})
    variables = {v.name: v for v in read_model_description(str(native)).modelVariables}
    assert float(variables["m"].start) == 250.0 and float(variables["eta0.z"].start) == 3.0
    python = build_fmu("AUVPlant", tmp_path / "py", {"m": 250.0, "eta0.z": 3.0})
    trajectories = []
    for fmu in (native, python):
        plant = Standalone(fmu, "plant")
        plant.initialize()
        for k in range(100):
            plant.set({"tau.X": 66.2, "tau.N": 3.0})
            plant.step(k * STEP, STEP)
        trajectories.append(plant.get(STATE))
        plant.free()
    assert np.array_equal(*trajectories) and trajectories[0][2] != 0.0
    with pytest.raises(NativeBuildError, match=r"^AUVPlant: vehicle parameter m must be > 0, got -1.0$"):
        build_native_plant(tmp_path / "bad", start_values={"m": -1.0})
    with pytest.raises(NativeBuildError, match="with five_dof = true, eta0.phi and nu0.p must be 0"):
        build_native_plant(tmp_path / "bad", start_values={"five_dof": True, "eta0.phi": 0.5})
    assert not (tmp_path / "bad").exists()


def test_validate_refuses_an_fmu_whose_defaults_the_fmu_refuses(tmp_path, fmu_path):
    """An AUVPlantC.fmu whose model description says m = -1 (the binary's default is 183): an
    importer that applies the start values gets a refusal, so validate says so for both
    interfaces; the FMU as built is valid."""
    import re
    import zipfile

    from cosim.engine.preflight import initialization_problems

    bad = tmp_path / "AUVPlantC.fmu"
    with zipfile.ZipFile(fmu_path) as source, zipfile.ZipFile(bad, "w") as target:
        for item in source.infolist():
            data = source.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb'(name="m"[^>]*>\s*<Real[^>]*start=")183.0(")', rb"\g<1>-1.0\2", data)
            target.writestr(item, data)
    assert initialization_problems(fmu_path) == []
    problems = initialization_problems(bad)
    assert [p.split(":")[0] for p in problems] == ["co-simulation with the FMU's own start values",
                                                   "model exchange with the FMU's own start values"]
    assert all("vehicle parameter m must be > 0, got -1" in p for p in problems)

"""The native plant in its other forms: FMI 3.0 (``fmi3/AUVPlantC.fmu``) and model exchange (the
same FMU, FMI 2.0 and 3.0), built for real, validated by fmpy, integrated by FMPy's own solvers
against the co-simulation plant under the tau of a recorded spiral co-simulation, and the FMI 3.0
plant in mixed FMI 2.0/3.0 systems."""

from __future__ import annotations

import ctypes
import math
import zipfile
from ctypes import byref, c_double

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Model, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Model
from fmpy.logging import addLoggerProxy
from fmpy.validation import validate_fmu

from auv_model import CANONICAL, AUVModel, relative_velocity
from cosim.build.native_plant import MODEL_IDENTIFIER, build_native_plant, native_compiler_available
from cosim.build.python_fmus import build_fmu
from cosim.engine.master import Master, RunSettings
from cosim.spiral.scenario import spiral_system
from fmi_helpers import Standalone
from fmu_src.interface import ETA, NU, NU_R, TAU, V_C, V_C_DOT

pytestmark = pytest.mark.skipif(not native_compiler_available(), reason="no C compiler (gcc) on the PATH")

H = 0.05
WINDOW = 20.0  # s of the recorded tau: the open-loop plant is pitch-unstable, errors grow as about e^(0.14 t)
STEPS = round(WINDOW / H)
STATE = ETA + NU


@pytest.fixture(scope="module")
def plants(tmp_path_factory) -> dict[int, object]:
    """FMI version -> AUVPlantC.fmu (co-simulation and model exchange)."""
    root = tmp_path_factory.mktemp("native_forms")
    return {v: build_native_plant(root / f"fmi{v}", fmi_version=v) for v in (2, 3)}


@pytest.fixture(scope="module")
def spiral_run(fmu_dir):
    """The spiral co-simulated with the pythonfmu FMUs (FMI 2.0), 300 s."""
    return Master(spiral_system(fmu_dir), RunSettings(step=H, stop_time=300.0)).run()


@pytest.fixture(scope="module")
def recorded_tau(spiral_run) -> np.ndarray:
    """tau of the spiral co-simulation: row k is the plant's input over [t_k, t_k+1]."""
    return np.column_stack([spiral_run.result[f"controller.tau.{c}"] for c in "XMN"])[:-1]


def steady_current(t: float) -> tuple[list[float], list[float]]:
    """A current of 0.4 m/s toward north-north-east, sinking at 0.05 m/s: (v_c, v_c_dot) at t."""
    return [0.4 * math.cos(0.3), 0.4 * math.sin(0.3), 0.05], [0.0, 0.0, 0.0]


def still(t: float) -> tuple[list[float], list[float]]:
    return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]


def co_simulate(fmu, tau, steps=STEPS, max_substep=None, current=still) -> np.ndarray:
    """The states at t_0 ... t_steps of a co-simulation plant stepped under ``tau`` (held) in
    ``current`` (its value and rate at each t_k, held first-order)."""
    plant = Standalone(fmu, start_values={"max_substep": max_substep} if max_substep else None)
    plant.initialize(dict(zip(V_C, current(0.0)[0])))
    states = [plant.get(STATE)]
    for k in range(steps):
        v_c, v_c_dot = current(k * H)
        plant.set(dict(zip(TAU + V_C + V_C_DOT, [*tau[k], *v_c, *v_c_dot])))
        plant.step(k * H, H)
        states.append(plant.get(STATE))
    plant.free()
    return np.array(states)


def held(tau, steps=STEPS, current=still) -> np.ndarray:
    """``tau`` as fmpy input signals, held over each step (a discontinuity at every t_k), and the
    current as the co-simulation plant sees it: v_c(t_k) + v_c_dot(t_k) (t - t_k) over each step."""
    rows = []
    for k in range(steps):
        v_c, v_c_dot = current(k * H)
        rows.append((k * H, *tau[k], *v_c, *v_c_dot))
        rows.append(((k + 1) * H, *tau[k], *(c + a * H for c, a in zip(v_c, v_c_dot)), *v_c_dot))
    return np.array(rows, dtype=[("time", float)] + [(name, float) for name in TAU + V_C + V_C_DOT])


def integrate(fmu, tau, solver, steps=STEPS, current=still, **options) -> np.ndarray:
    """The states at t_0 ... t_steps of the model-exchange plant integrated by FMPy's ``solver``."""
    result = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver=solver, stop_time=steps * H,
                          input=held(tau, steps, current), output=list(STATE), **options)
    at = [np.flatnonzero(np.abs(result["time"] - k * H) < 1e-9)[-1] for k in range(steps + 1)]
    return np.column_stack([result[name] for name in STATE])[at]


@pytest.fixture(scope="module")
def references(plants, recorded_tau) -> dict[str, np.ndarray]:
    """The co-simulation plant over the window (its RK4 substep 0.05 s) and a fine solution
    (substep 0.0005 s, RK4 error below 1e-10 m)."""
    fmu = plants[2]
    return {"cs": co_simulate(fmu, recorded_tau), "fine": co_simulate(fmu, recorded_tau, max_substep=0.0005)}


def position_error(a, b) -> float:
    return float(np.abs(a[:, :3] - b[:, :3]).max())


# ------------------------------------------------------------------------------- the FMUs


@pytest.mark.parametrize("version", [2, 3])
def test_the_native_plant_offers_both_interfaces_and_passes_fmpy_validation(plants, version):
    assert validate_fmu(str(plants[version])) == []
    md = read_model_description(str(plants[version]))
    assert md.fmiVersion == f"{version}.0"
    assert md.coSimulation.modelIdentifier == md.modelExchange.modelIdentifier == MODEL_IDENTIFIER
    platform = "linux64" if version == 2 else "x86_64-linux"
    members = set(zipfile.ZipFile(plants[version]).namelist())
    assert {f"binaries/{platform}/{MODEL_IDENTIFIER}.so", "sources/auv_plant.c", "sources/plant_fmu.c",
            f"sources/fmi{version}_functions.c", "sources/auv_plant_rules.h"} <= members


def _interface(path):
    md = read_model_description(str(path))
    table = {v.name: (v.causality, v.variability, v.type, v.initial, v.unit, v.description,
                      None if v.start is None else str(v.start)) for v in md.modelVariables}
    outputs = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    initial = {u.variable.name: None if u.dependencies is None else [d.name for d in u.dependencies]
               for u in md.initialUnknowns}
    return table, outputs, initial


def test_the_fmi3_plant_has_the_interface_of_the_python_fmi3_plant(plants, tmp_path):
    native, python = _interface(plants[3]), _interface(build_fmu("AUVPlant", tmp_path, fmi_version=3))
    def start(row):  # "0" and "0.0" are the same start
        return row[:6] + (row[6] if row[6] in (None, "true", "false") else float(row[6]),)

    assert {n: start(r) for n, r in native[0].items()} == {n: start(r) for n, r in python[0].items()}
    assert native[1] == python[1] and native[2] == python[2]


def test_the_plant_has_the_derivatives_of_its_states_for_model_exchange(plants):
    for version in (2, 3):
        me_md = read_model_description(str(plants[version]))
        me = {v.name: v for v in me_md.modelVariables}
        assert {name for name, v in me.items() if v.causality == "local"} == {f"der({name})" for name in STATE}
        assert [d.variable.name for d in me_md.derivatives] == [f"der({name})" for name in STATE]
        assert [d.variable.derivative.name for d in me_md.derivatives] == list(STATE)
        assert (me["der(eta.x)"].unit, me["der(nu.u)"].unit, me["der(nu.r)"].unit) == ("m/s", "m/s2", "rad/s2")
        assert me_md.numberOfContinuousStates == 12 and me_md.numberOfEventIndicators == 0
        outputs = {u.variable.name: [d.name for d in u.dependencies] for u in me_md.outputs}
        assert all(outputs[name] == [] for name in STATE)  # the states
        # nu_r = nu_1 - R^T v_c of the states, in the current input as it is now
        assert outputs["nu_r.v"] == ["eta.phi", "eta.theta", "eta.psi", "nu.v", "v_c.x", "v_c.y", "v_c.z"]


# ------------------------------------------------------------------- model exchange


class ModelExchange:
    """One instance of a model-exchange plant through fmpy, initialized and in continuous-time
    mode, its log messages kept."""

    def __init__(self, fmu, parameters=None, five_dof=False):
        md = read_model_description(str(fmu))
        self.fmi3 = md.fmiVersion.startswith("3.")
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[str] = []
        common = dict(unzipDirectory=extract(str(fmu)), modelIdentifier=md.modelExchange.modelIdentifier,
                      instanceName="plant")
        if self.fmi3:
            self.fmu = FMU3Model(guid=md.instantiationToken, **common)
            self._log3 = lambda env, status, category, message: self.messages.append(message.decode())
            self.fmu.instantiate(logMessage=self._log3)
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu = FMU2Model(guid=md.guid, **common)
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(lambda c, name, status, category, message:
                                                      self.messages.append(message.decode()))
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(callbacks))
            self._callbacks = callbacks
            self.fmu.instantiate(callbacks=callbacks)
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        if parameters:
            self.set(parameters)
        if five_dof:
            self.fmu.setBoolean([self.vr["five_dof"]], [True])
        self.fmu.exitInitializationMode()
        (self.fmu.updateDiscreteStates if self.fmi3 else self.fmu.newDiscreteStates)()
        self.fmu.enterContinuousTimeMode()

    def set(self, values):
        (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)([self.vr[n] for n in values],
                                                                  [float(v) for v in values.values()])

    def get(self, names) -> list[float]:
        return list((self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal)([self.vr[n] for n in names]))

    def derivatives(self, x, tau) -> list[float]:
        self.fmu.setContinuousStates((c_double * 12)(*x), 12)
        self.set(dict(zip(TAU, tau)))
        dx = (c_double * 12)()
        (self.fmu.getContinuousStateDerivatives if self.fmi3 else self.fmu.getDerivatives)(dx, 12)
        return list(dx)

    def free(self):
        try:  # after a call that returned an error, only freeing is allowed
            self.fmu.terminate()
        except FMICallException:
            pass
        self.fmu.freeInstance()


@pytest.mark.parametrize("version", [2, 3])
def test_the_derivatives_and_nu_r_are_those_of_the_python_model_to_the_last_bit(plants, version):
    """At random states, inputs and currents (and in still water): der(x) is
    AUVModel.derivative_list or derivative_in_current, nu_r is relative_velocity of the states in
    the current input (model exchange: feedthrough)."""
    rng = np.random.default_rng(24)
    for params, five_dof in ((CANONICAL, False), (CANONICAL.with_couplings(), False), (CANONICAL, True)):
        model = AUVModel(params, five_dof=five_dof)
        plant = ModelExchange(plants[version], params.as_dict(), five_dof)
        try:
            for k in range(60):
                x = [*rng.uniform(-50, 50, 3), *rng.uniform(-1.2, 1.2, 3), *rng.uniform(-2, 2, 6)]
                if five_dof:
                    x[3] = x[9] = 0.0
                tau = list(rng.uniform(-500, 500, 3))
                v_c, a_c = (list(rng.uniform(-1, 1, 3)), list(rng.uniform(-0.1, 0.1, 3))) if k % 3 else ([0.0] * 3,) * 2
                plant.set(dict(zip(V_C + V_C_DOT, v_c + a_c)))
                expected = model.derivative_in_current(x, tau, v_c, a_c) if k % 3 else model.derivative_list(x, tau)
                assert plant.derivatives(x, tau) == expected
                assert plant.get(NU_R) == list(relative_velocity(x, x[6:], v_c))
        finally:
            plant.free()


def test_cvode_integrates_the_model_exchange_plant_to_its_tolerance(plants, recorded_tau, references):
    """FMPy's CVode over the first 20 s of the spiral's tau, the input held over each step (an
    input event at every t_k). Measured (position, m): against the fine solution 2.3e-2 (rtol
    1e-5, FMPy's default), 3.7e-4 (1e-8), 1.5e-6 (1e-10), 9.2e-8 (1e-12); against the
    co-simulation plant at 1e-12 the RK4 error of its 0.05 s substeps (1.2e-5)."""
    fmu = plants[2]
    errors = {rtol: position_error(integrate(fmu, recorded_tau, "CVode", relative_tolerance=rtol, output_interval=H),
                                   references["fine"]) for rtol in (1e-8, 1e-12)}
    assert 1e-5 < errors[1e-8] < 1e-3 and errors[1e-12] < 5e-7
    assert errors[1e-12] < errors[1e-8] / 100  # the error follows the tolerance
    rk4 = position_error(references["cs"], references["fine"])
    assert 2e-6 < rk4 < 3e-5  # the co-simulation plant's own error
    assert abs(position_error(integrate(fmu, recorded_tau, "CVode", relative_tolerance=1e-12, output_interval=H),
                              references["cs"]) - rk4) < 1e-6


def test_cvode_integrates_the_model_exchange_plant_in_a_current(plants, recorded_tau):
    """The same in a constant current with a vertical part: at rtol 1e-12 within 5e-7 m of the
    fine co-simulation solution (measured 6.0e-9 m), and the current moved the vehicle by metres.
    (FMPy's CVode applies the inputs at the output points only, its right-hand side does not
    interpolate them: a current that changes reaches the model-exchange plant as a staircase.)"""
    fine = co_simulate(plants[2], recorded_tau, max_substep=0.0005, current=steady_current)
    me = integrate(plants[2], recorded_tau, "CVode", current=steady_current,
                   relative_tolerance=1e-12, output_interval=H)
    assert position_error(me, fine) < 5e-7
    assert position_error(fine, co_simulate(plants[2], recorded_tau, max_substep=0.0005)) > 1.0


def test_euler_converges_at_first_order_to_the_co_simulation_plant(plants, recorded_tau, references):
    """FMPy's forward Euler (its step is the output interval). Measured (position, m, 20 s):
    1.3e-2 at 1e-3 s, 1.3e-3 at 1e-4 s; asserted on 2e-3 s and 1e-3 s (half the error)."""
    fmu = plants[2]
    coarse, fine = (position_error(integrate(fmu, recorded_tau, "Euler", output_interval=dt, step_size=dt),
                                   references["fine"]) for dt in (2e-3, 1e-3))
    assert 5e-3 < fine < 3e-2
    assert 1.8 < coarse / fine < 2.2


def test_fmi3_model_exchange_integrates_like_fmi2(plants, recorded_tau):
    two, three = (integrate(plants[v], recorded_tau, "CVode", relative_tolerance=1e-8,
                            output_interval=H) for v in (2, 3))
    assert np.array_equal(two, three)


@pytest.mark.parametrize("version", [2, 3])
def test_model_exchange_errors_name_the_cause(plants, version):
    """Each error puts its instance into the error state: every case on a new instance."""
    def refused(call) -> str:
        plant = ModelExchange(plants[version])
        try:
            with pytest.raises(FMICallException):
                call(plant)
            return plant.messages[-1]
        finally:
            plant.free()

    assert "pitch angle theta = 90 deg at t = 0 s is at the +-90 deg singularity" in refused(
        lambda plant: plant.derivatives([0, 0, 0, 0, math.pi / 2, 0] + [0] * 6, [0, 0, 0]))
    assert refused(lambda plant: plant.derivatives([0] * 12, [0, math.nan, 0])) == (
        "input tau.M is not finite at t = 0 s: got nan")

    def eleven_states(plant):
        plant.fmu.setTime(1.5)
        plant.fmu.setContinuousStates((c_double * 11)(), 11)
    assert refused(eleven_states).endswith("11 continuous states given, the FMU has 12")

    # a co-simulation function on a model-exchange instance is refused by the state machine
    plant = ModelExchange(plants[version])
    try:
        do_step = getattr(plant.fmu.dll, f"fmi{version}DoStep")
        do_step.restype = ctypes.c_int
        arguments = (c_double(0.0), c_double(0.05), 1) if version == 2 else (
            c_double(0.0), c_double(0.05), True, *(ctypes.byref(ctypes.c_bool()) for _ in range(3)),
            ctypes.byref(c_double()))
        assert do_step(ctypes.c_void_p(plant.fmu.component), *arguments) == 3
        assert plant.messages[-1] == (f"fmi{version}DoStep is not allowed: it is a co-simulation function and the "
                                      "instance was instantiated for model exchange")
    finally:
        plant.free()


# --------------------------------------------------------------- FMI 3.0 co-simulation


def test_the_fmi3_plant_steps_like_the_fmi2_plant_to_the_last_bit(plants, recorded_tau):
    two, three = (co_simulate(plants[v], recorded_tau, steps=len(recorded_tau)) for v in (2, 3))
    assert two.shape == (6001, 12) and np.array_equal(two, three)


def _positions(run):
    return np.column_stack([run.result[f"plant.eta.{c}"] for c in "xyz"])


def test_the_fmi3_plant_in_a_mixed_system_retraces_the_python_plants_spiral(fmu_dir, fmi3_dir, plants, spiral_run):
    """The FMI 3.0 AUVPlantC in the FMI 2.0 spiral system (and the FMI 2.0 one in the FMI 3.0
    system): the native plant computes what the Python plant computes, so the co-simulations are
    the same to the last bit."""
    for folder, plant in ((fmu_dir, plants[3]), (fmi3_dir, plants[2])):
        mixed = spiral_system(folder).replace_component("plant", plant)
        versions = {read_model_description(str(mixed.source_path(c.name))).fmiVersion for c in mixed.components}
        assert versions == {"2.0", "3.0"}
        run = Master(mixed, RunSettings(step=H, stop_time=300.0)).run()
        assert run.completed and run.steps == 6000
        assert np.array_equal(_positions(run), _positions(spiral_run))

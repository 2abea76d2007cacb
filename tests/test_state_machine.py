"""One FMI state machine for every FMU the project builds: the Python FMUs (through the native
layer) and the native plant, FMI 2.0 and 3.0, co-simulation and model exchange. Each call out of
the standards' order is refused with an error naming the call and the state, and the instance
stays where it was; a step must start at the instance's own time; a saved FMU state carries the
state and the time; after an error only freeing, a reset or a saved state may follow."""

from __future__ import annotations

import ctypes

import pytest
from fmpy import read_model_description

from cosim.build.native_plant import build_native_plant, native_compiler_available
from cosim.engine.fmi import RealBuffer, instance_for
from cosim.engine.model_exchange import model_exchange_instance
from cosim.errors import FMUError
from fmu_src.interface import ETA, TAU

pytestmark = pytest.mark.skipif(not native_compiler_available(), reason="no C compiler (gcc) on the PATH")

H = 0.05


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    root = tmp_path_factory.mktemp("state_machine")
    return {v: build_native_plant(root / f"fmi{v}", fmi_version=v) for v in (2, 3)}


@pytest.fixture(params=[(kind, v) for kind in ("python", "native") for v in (2, 3)],
                ids=lambda p: f"{p[0]}-fmi{p[1]}")
def plant(request, native):
    """(FMI version, the plant's FMU) for the Python plant and the native plant."""
    kind, version = request.param
    if kind == "native":
        return version, native[version]
    folder = request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")
    return version, folder / "AUVPlant.fmu"


def new(fmu, name="plant"):
    inst = instance_for(name, fmu)
    inst.instantiate()
    return inst


def refused(call, *args) -> str:
    """The message of the error ``call(*args)`` raises."""
    with pytest.raises(FMUError) as info:
        call(*args)
    return str(info.value)


def outputs(inst, names=ETA) -> RealBuffer:
    return RealBuffer([inst.variables[n].valueReference for n in names])


def initialized(fmu):
    inst = new(fmu)
    inst.setup_experiment(0.0)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    return inst


def thrust(inst, x: float) -> None:
    """Set tau.X."""
    tau = RealBuffer([inst.variables["tau.X"].valueReference])
    tau.values[0] = x
    inst.set(tau)


def test_exit_initialization_without_enter_is_refused_and_the_instance_stays_instantiated(plant):
    version, fmu = plant
    inst = new(fmu)
    try:
        message = refused(inst.exit_initialization_mode)
        assert (f"fmi{version}ExitInitializationMode is not allowed in instantiated (allowed in: "
                "initialization mode)") in message
        inst.setup_experiment(0.0)  # the refusal changed nothing: the FMI order still works
        inst.enter_initialization_mode()
        inst.exit_initialization_mode()
        inst.do_step(0.0, H)
    finally:
        inst.free()


def test_enter_initialization_twice_is_refused(plant):
    version, fmu = plant
    inst = new(fmu)
    try:
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        assert (f"fmi{version}EnterInitializationMode is not allowed in initialization mode (allowed in: "
                "instantiated)") in refused(inst.enter_initialization_mode)
        inst.exit_initialization_mode()
        assert f"fmi{version}EnterInitializationMode is not allowed in step" in refused(inst.enter_initialization_mode)
    finally:
        inst.free()


@pytest.mark.parametrize("kind", ["python", "native"])
def test_setup_experiment_after_initialization_is_refused(kind, native, fmu_dir):
    fmu = native[2] if kind == "native" else fmu_dir / "AUVPlant.fmu"
    inst = new(fmu)
    try:
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        assert ("fmi2SetupExperiment is not allowed in initialization mode (allowed in: instantiated)"
                in refused(inst.setup_experiment, 0.0))
        inst.exit_initialization_mode()
        assert "fmi2SetupExperiment is not allowed in step complete" in refused(inst.setup_experiment, 0.0)
    finally:
        inst.free()


def test_a_step_starts_at_the_instances_own_time(plant):
    version, fmu = plant
    inst = initialized(fmu)
    try:
        message = refused(inst.do_step, 5.0, H)
        assert (f"fmi{version}DoStep: the step starts at t = 5 s, but the instance is at t = 0 s (a step starts "
                "where the last one ended, or at the start time; to go back, set a saved FMU state)") in message
        # a refused call leaves the state: the instance is not in the error state
        for k in range(3):
            inst.do_step(k * H, H)
        # t_k = t0 + k h and t_(k-1) + h differ in the last bits only: both are the instance's time
        inst.do_step(3 * 0.05, H)
        assert "but the instance is at t = 0.2 s" in refused(inst.do_step, 0.25, H)
    finally:
        inst.free()


def test_a_step_after_terminate_or_before_initialization_is_refused(plant):
    version, fmu = plant
    inst = new(fmu)
    try:
        assert f"fmi{version}DoStep is not allowed in instantiated" in refused(inst.do_step, 0.0, H)
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        assert f"fmi{version}DoStep is not allowed in initialization mode" in refused(inst.do_step, 0.0, H)
        inst.exit_initialization_mode()
        inst.fmu.terminate()  # (the engine's instance stops at the first error; the FMU goes on)
        assert f"fmi{version}DoStep is not allowed in terminated" in refused(inst.do_step, 0.0, H)
    finally:
        inst.free()


def test_outputs_have_no_value_before_initialization_mode(plant):
    """FMI 2.0 allows no get before initialization mode; FMI 3.0 allows gets there, but an output
    has no value yet (a parameter has its start value)."""
    version, fmu = plant
    inst = new(fmu)
    try:
        if version == 2:
            assert "fmi2GetReal is not allowed in instantiated (allowed in: initialization mode" in refused(
                inst.get, outputs(inst))
        else:
            parameter = outputs(inst, ["m"])
            inst.get(parameter)
            assert parameter.values[0] == 183.0
            message = refused(inst.get, outputs(inst))
            assert "eta.x" in message and "has no value before initialization mode" in message
    finally:
        inst.free()


def test_after_an_error_only_free_reset_or_a_saved_state_follow(plant):
    version, fmu = plant
    inst = initialized(fmu)
    try:
        thrust(inst, 66.2)
        inst.do_step(0.0, H)
        saved = inst.fmu.getFMUState() if version == 3 else inst.fmu.getFMUstate()
        with pytest.raises(FMUError):  # a parameter cannot change after initialization: an error
            inst.set_start_values({"m": 200.0})
        # the engine would stop here (its instance is in its error state); ask the FMU what it allows
        assert f"fmi{version}DoStep is not allowed in the error state" in refused(inst.do_step, H, H)
        (inst.fmu.setFMUState if version == 3 else inst.fmu.setFMUstate)(saved)  # back to t = 0.05 s
        inst.do_step(H, H)
        buffer = outputs(inst, ["nu.u"])
        inst.get(buffer)
        assert buffer.values[0] > 0.0  # two steps under the thrust
    finally:
        inst.free()


def test_a_saved_state_carries_the_time_and_the_state_and_serializes(plant):
    version, fmu = plant
    inst, other = initialized(fmu), new(fmu, "other")
    get_state = inst.fmu.getFMUState if version == 3 else inst.fmu.getFMUstate
    set_state = inst.fmu.setFMUState if version == 3 else inst.fmu.setFMUstate
    try:
        tau = RealBuffer([inst.variables[n].valueReference for n in TAU])
        tau.values[:] = (66.2, 1.0, -2.0)
        inst.set(tau)
        inst.do_step(0.0, H)
        saved = get_state()
        serialized = (inst.fmu.serializeFMUState if version == 3 else inst.fmu.serializeFMUstate)(saved)
        inst.do_step(H, H)
        after = outputs(inst)
        inst.get(after)
        set_state(saved)  # back to t = 0.05 s in step mode
        assert "but the instance is at t = 0.05 s" in refused(inst.do_step, 2 * H, H)
        inst.do_step(H, H)
        again = outputs(inst)
        inst.get(again)
        assert list(again.values) == list(after.values)
        # into an instance that was never initialized: it takes the state, the mode and the time
        restored = (other.fmu.deserializeFMUState if version == 3 else other.fmu.deSerializeFMUstate)(serialized)
        (other.fmu.setFMUState if version == 3 else other.fmu.setFMUstate)(restored)
        other.set(tau)
        other.do_step(H, H)
        third = outputs(other)
        other.get(third)
        assert list(third.values) == list(after.values)
    finally:
        inst.free()
        other.free()


@pytest.mark.parametrize("version", [2, 3])
def test_the_native_plants_model_exchange_follows_the_standards_modes(native, version):
    fmu = native[version]
    md = read_model_description(str(fmu))
    inst = model_exchange_instance("plant", fmu, md)
    inst.instantiate()
    try:
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        inst.exit_initialization_mode(event_iteration=False)  # in event mode
        x = (ctypes.c_double * 12)()
        with pytest.raises(FMUError) as info:
            inst._check(inst._set_states_name, inst._set_states(inst._c, x, 12))
        assert (f"fmi{version}SetContinuousStates is not allowed in event mode (allowed in: continuous-time mode)"
                in str(info.value))
    finally:
        inst.free()


# ------------------------------------------------------------------ bounded work, named inputs


def test_a_step_that_needs_more_substeps_than_max_substeps_is_refused_with_the_figures(plant):
    """doStep(h = 1e6): 2e7 RK4 substeps of 0.05 s, more than the default max_substeps = 1e5 (the
    native plant took 11.9 s for them, the Python plant did not return in 120 s); a parameter raises
    the limit."""
    version, fmu = plant
    inst = initialized(fmu)
    try:
        message = refused(inst.do_step, 0.0, 1e6)
        assert ("a step of h = 1000000" in message and "needs 20000000 RK4 substeps of max_substep = 0.05 s, more "
                "than max_substeps = 100000" in message and "(raise the plant setting max_substeps, or max_substep, "
                "to take it)" in message), message
    finally:
        inst.free()
    inst = new(fmu)
    try:
        inst.set_start_values({"max_substeps": 200.0})
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        inst.exit_initialization_mode()
        inst.do_step(0.0, 10.0)  # 200 substeps: allowed
        assert "needs 201 RK4 substeps" in refused(inst.do_step, 10.0, 10.05)
    finally:
        inst.free()


def test_a_state_driven_out_of_range_names_the_inputs(plant):
    version, fmu = plant
    inst = initialized(fmu)
    try:
        thrust(inst, 1e308)
        message = refused(inst.do_step, 0.0, H)
        assert "the inputs not 0: tau.X = 1e+308" in message, message
    finally:
        inst.free()

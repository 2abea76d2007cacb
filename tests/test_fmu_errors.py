"""Errors reach the importer with their cause: a bad parameter is refused by the set that
brings it (naming the variable and its valid range), an access to a value reference the FMU
does not have or of the wrong type is refused naming the reference and the FMU, for FMI 2.0
and 3.0, through the real FMUs and through the command line."""

from __future__ import annotations

import ctypes
import math

import pytest

from cosim.cli.commands import main
from cosim.errors import FMUError

from fmi_helpers import Standalone

#: FMI version -> the name of the Real setter.
SET_REAL = {2: "fmi2SetReal", 3: "fmi3SetFloat64"}

BAD_PARAMETERS = [
    ("BacksteppingController", "k_theta", -1.0, "controller parameter k_theta must be > 0, got -1.0"),
    ("BacksteppingController", "omega_f", 0.0, "controller parameter omega_f must be > 0, got 0.0"),
    ("BacksteppingController", "K.x", math.inf, "controller parameter K.x must be a finite number, got inf"),
    ("BacksteppingController", "theta_max", 2.0, "controller parameter theta_max must be < pi/2 rad"),
    ("BacksteppingController", "m", 0.0, "vehicle parameter m must be > 0, got 0.0"),
    ("SpiralReference", "radius", -1.0, "reference parameter radius must be >= 0 m, got -1.0"),
    ("SpiralReference", "omega", math.nan, "reference parameter omega must be a finite number, got nan"),
    ("AUVPlant", "M_qq", 1.0, "vehicle parameter M_qq must be <= 0"),
    ("AUVPlant", "eta0.z", math.nan, "initial state eta0.z must be a finite number, got nan"),
    ("AUVPlant", "max_substep", -0.1, "plant setting max_substep must be a finite number > 0 s, got -0.1"),
]


def folder(request, version):
    return request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")


def first_error(inst) -> str:
    """The first message of error status or worse the FMU logged."""
    return next(text for status, text in inst.log if status >= 3)


@pytest.mark.parametrize("model, name, value, message", BAD_PARAMETERS,
                         ids=[f"{m}.{n}" for m, n, _, _ in BAD_PARAMETERS])
@pytest.mark.parametrize("version", [2, 3])
def test_a_bad_parameter_is_refused_by_its_set_naming_it_and_its_range(request, version, model, name, value, message):
    with pytest.raises(FMUError) as info:
        Standalone(folder(request, version) / f"{model}.fmu", "bad", {name: value})
    err = info.value
    assert err.function == SET_REAL[version] and err.component == "bad"
    assert message in str(err)
    # the FMU's own message comes first, one line: FMU, instance, function, cause
    assert err.log.startswith(f"{model} 'bad': {SET_REAL[version]}: {message}")


def _call(inst, version: int, function: str, vrs: list[int], values: list | None = None) -> int:
    """The status of a raw typed get (``values`` None) or set of ``vrs``."""
    fn = getattr(inst.fmu.dll, function)
    fn.restype = ctypes.c_int
    refs = (ctypes.c_uint * len(vrs))(*vrs)
    ctype = {"Real": ctypes.c_double, "Float64": ctypes.c_double, "Integer": ctypes.c_int, "Int32": ctypes.c_int32,
             "Boolean": ctypes.c_int if version == 2 else ctypes.c_bool}[function.split("Get")[-1].split("Set")[-1]]
    buffer = (ctype * len(vrs))(*(values or []))
    if version == 2:
        return fn(inst._c, refs, len(vrs), buffer)
    return fn(inst._c, refs, len(vrs), buffer, len(vrs))


ACCESS_CASES = [  # (function without prefix, variable name or a value reference, set values, expected message)
    ("GetBoolean", 99999, None, "no variable has value reference 99999 (the value references of this FMU are 0 to {last})"),
    ("SetBoolean", 99999, [1], "no variable has value reference 99999"),
    ("GetBoolean", "tau.X", None, "value reference {vr} (tau.X) is a {real} variable, not a Boolean"),
    ("GetReal", "five_dof", None, "value reference {vr} (five_dof) is a Boolean variable, not a {real}"),
    ("GetReal", 99999, None, "no variable has value reference 99999"),
    ("SetReal", "tau.X", [1.0], "tau.X (value reference {vr}) is an output and cannot be set"),
    ("GetInteger", "k_u", None, "value reference {vr} (k_u) is a {real} variable, not an {integer}"),
]


@pytest.mark.parametrize("function, variable, values, message", ACCESS_CASES,
                         ids=[f"{f}-{v}" for f, v, _, _ in ACCESS_CASES])
@pytest.mark.parametrize("version", [2, 3])
def test_typed_access_to_a_wrong_reference_gives_an_error_status_naming_it(request, version, function, variable,
                                                                           values, message):
    fmu = Standalone(folder(request, version) / "BacksteppingController.fmu", "ctrl")
    inst = fmu.inst
    real, integer = ("Real", "Integer") if version == 2 else ("Float64", "Int32")
    function = f"fmi{version}" + function.replace("Real", real).replace("Integer", integer)
    vr = variable if isinstance(variable, int) else inst.variables[variable].valueReference
    last = max(v.valueReference for v in inst.md.modelVariables)
    if version == 2 and "Get" in function:  # FMI 2.0 allows no get before initialization mode
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
    status = _call(inst, version, function, [vr], values)
    assert status >= 3  # fmi2Error / fmi3Error or worse, never OK with garbage
    expected = message.format(vr=vr, last=last, real=real, integer=integer)
    assert first_error(inst).startswith(f"BacksteppingController 'ctrl': {function}: {expected}")
    if status == 3:
        fmu.free()


def test_a_parameter_cannot_change_after_initialization(fmu_dir):
    fmu = Standalone(fmu_dir / "SpiralReference.fmu", "ref")
    fmu.initialize()
    with pytest.raises(FMUError) as info:
        fmu.set({"radius": 5.0})
    assert "parameter radius (value reference" in str(info.value) and "is fixed after initialization" in str(info.value)


CLI_CASES = [
    ("controller.k_theta=-1", "SetReal", "controller parameter k_theta must be > 0, got -1.0"),
    ("reference.radius=-1", "SetReal", "reference parameter radius must be >= 0 m, got -1.0"),
    ("controller.omega_f=0", "SetReal", "controller parameter omega_f must be > 0, got 0.0"),
]


@pytest.mark.parametrize("param, function, message", CLI_CASES, ids=[c[0] for c in CLI_CASES])
@pytest.mark.parametrize("version", [2, 3])
def test_cli_names_the_bad_parameter_and_its_range(request, tmp_path, capsys, version, param, function, message):
    ssp = folder(request, version) / "spiral.ssp"
    code = main(["run", "--system", str(ssp), "--stop-time", "1", "--param", param, "--out", str(tmp_path), "--no-plot"])
    err = capsys.readouterr().err
    component = param.split(".")[0]
    function = f"fmi{version}" + function.replace("Real", "Real" if version == 2 else "Float64")
    assert code != 0
    assert f"component '{component}'" in err and f"{function} returned" in err
    assert f"last log message: {'BacksteppingController' if component == 'controller' else 'SpiralReference'} " \
           f"'{component}': {function}: {message}" in err


@pytest.mark.parametrize("version", [2, 3])
def test_cli_divergence_from_a_huge_gain_says_so_in_its_first_line(request, tmp_path, capsys, version):
    """K.x = 1e12 is a valid gain that makes the loop diverge: the controller's divergence watch
    refuses the step, and the first line of the message says so once, with the step to blame."""
    ssp = folder(request, version) / "spiral.ssp"
    code = main(["run", "--system", str(ssp), "--stop-time", "1", "--param", "controller.K.x=1e12",
                 "--out", str(tmp_path), "--no-plot"])
    first = capsys.readouterr().err.splitlines()[0]
    assert code != 0
    assert (f"component 'controller' (BacksteppingController.fmu): fmi{version}DoStep returned "
            f"fmi{version}Discard at t = 0.05 s") in first
    assert first.count("the closed loop diverged: at t = 0.05 s the position error is ") == 1
    assert "the step h = 0.05 s is likely too large for the controller's gains and filters" in first
    assert len(first) < 700


@pytest.mark.parametrize("version", [2, 3])
def test_cli_divergence_without_the_watch_is_refused_by_the_controller_not_handed_on(request, tmp_path, capsys,
                                                                                    version):
    """With the divergence watch off the law overflows within a step: the controller refuses to
    hand on non-finite forces (it steps before the plant it drives), and the first line says so
    in a few numbers."""
    ssp = folder(request, version) / "spiral.ssp"
    code = main(["run", "--system", str(ssp), "--stop-time", "1", "--param", "controller.K.x=1e12",
                 "--param", "controller.divergence_speed=0", "--param", "controller.compensate_sampling=false",
                 "--out", str(tmp_path), "--no-plot"])
    first = capsys.readouterr().err.splitlines()[0]
    assert code != 0
    assert (f"component 'controller' (BacksteppingController.fmu): fmi{version}DoStep returned "
            f"fmi{version}Discard at t = 0.05 s") in first
    assert "the law's outputs are not finite (tau.X = nan" in first and "divergence_speed, is off" in first
    assert len(first) < 600


@pytest.mark.parametrize("version", [2, 3])
def test_a_plant_driven_out_of_any_range_names_its_state_and_inputs(request, version):
    """A finite but enormous force (tau.X = 1e200) takes the plant's state out of the floats within
    one step: the step fails, and the log names the largest states and the inputs by their
    variables."""
    fmu = Standalone(folder(request, version) / "AUVPlant.fmu", "plant")
    fmu.initialize()
    fmu.set({"tau.X": 1e200})
    with pytest.raises(FMUError) as info:
        fmu.step(0.0, 0.05)
    log = info.value.log
    assert "state derivative is not finite: the state has left any physical range (largest: " in log, log
    assert "(the inputs not 0: tau.X = 1e+200)" in log


@pytest.mark.parametrize("version", [2, 3])
def test_a_get_in_initialization_mode_is_refused_with_the_cause(request, version):
    """Parameters each valid but inconsistent (an asymmetric mass matrix of the controller's
    model): the provisional law of initialization mode cannot be built, so the get says why."""
    fmu = Standalone(folder(request, version) / "BacksteppingController.fmu", "ctrl", {"Z_qdot": 20.0})
    fmu.inst.enter_initialization_mode()
    with pytest.raises(FMUError) as info:
        fmu.get(["tau.X"])
    get = "fmi2GetReal" if version == 2 else "fmi3GetFloat64"
    assert info.value.function == get
    assert info.value.log.startswith(
        f"BacksteppingController 'ctrl': {get}: the outputs cannot be computed in initialization mode: "
        "the mass matrix must be symmetric")


@pytest.mark.parametrize("version", [2, 3])
def test_a_non_finite_controller_input_refuses_the_step_naming_it(request, version):
    fmu = Standalone(folder(request, version) / "BacksteppingController.fmu", "ctrl")
    fmu.initialize()
    fmu.step(0.0, 0.05)
    fmu.set({"eta.x": math.nan, "nu.r": math.inf})
    with pytest.raises(FMUError) as info:
        fmu.step(0.05, 0.05)
    assert info.value.function == f"fmi{version}DoStep" and info.value.status == f"fmi{version}Discard"
    first_line = info.value.log.splitlines()[0]
    assert first_line == ("BacksteppingController 'ctrl': step from t = 0.05 s over 0.05 s failed: controller "
                          "input(s) eta.x = nan, nu.r = inf: each must be a finite number")
    fmu.free()

"""Integer and String variables in the adapters, both bindings and the native FMI layer.

An adapter's variable takes the type of its start value (float, bool, int, str). The test
FMU ``TypedEcho`` (tests/fmus/typed_echo_adapter.py) has a parameter and an output of each
type; it is driven through its slave classes directly and, built with pythonfmu and
pythonfmu3 and the native layer, through FMPy.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

import auv_model
import controller
import fmu_src
from fmu_src.adapters import START_VALUES_FILE
from cosim.build.python_fmus import FMU_SRC_RUNTIME, AdapterSpec, BuildError, checked_start_values, complete_fmu
from cosim.build.native_layer import install_layer

FMUS = Path(__file__).parent / "fmus"
SCRIPTS = {2: "typed_echo.py", 3: "typed_echo_fmi3.py"}
BUILT_STARTS = {"count": 3, "label": "built"}


def slave(version: int):
    import typed_echo
    import typed_echo_fmi3

    return (typed_echo if version == 2 else typed_echo_fmi3).TypedEcho(instance_name="echo", resources=None)


# -- the slave classes, without an FMU -----------------------------------------------------

ACCESSORS = {2: {"Integer": "integer", "String": "string", "Real": "real"},
             3: {"Integer": "int32", "String": "string", "Real": "float64"}}


def access(s, version, kind):
    name = ACCESSORS[version][kind]
    return getattr(s, "get_" + name), getattr(s, "set_" + name)


@pytest.mark.parametrize("version", [2, 3])
def test_integer_and_string_parameters_and_outputs(version):
    s = slave(version)
    vr = s._vr
    get_int, set_int = access(s, version, "Integer")
    get_str, set_str = access(s, version, "String")
    get_real, set_real = access(s, version, "Real")
    assert get_int([vr["count"]]) == [2] and get_str([vr["label"]]) == ["ab"]
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    set_int([vr["count"]], [7])
    set_str([vr["label"]], ["héllo"])
    set_real([vr["gain"], vr["x"]], [0.5, 3.0])
    assert get_real([vr["y"]]) == [0.5 * 3.0 * 7 * 5]
    s.exit_initialization_mode()
    assert s.do_step(0.0, 0.1) and s.do_step(0.1, 0.1)
    assert get_int([vr["steps"], vr["count"]]) == [9, 7]
    assert get_str([vr["echo"], vr["label"]]) == ["héllo#2", "héllo"]
    assert all(type(x) is int for x in get_int([vr["steps"]])) and type(get_str([vr["echo"]])[0]) is str


@pytest.mark.parametrize("version", [2, 3])
def test_a_wrong_value_or_type_is_refused_naming_the_variable_and_the_range(version):
    s = slave(version)
    vr = s._vr
    get_int, set_int = access(s, version, "Integer")
    get_str, set_str = access(s, version, "String")
    get_real, _ = access(s, version, "Real")
    errors = []
    s.log_error = errors.append
    s._before_escaping = lambda: None
    integer, real = ("Integer", "Real") if version == 2 else ("Int32", "Float64")
    cases = [
        (lambda: set_int([vr["count"]], [2**31]), f"count (value reference {vr['count']}) must be a whole number "
                                                  "from -2147483648 to 2147483647, got 2147483648"),
        (lambda: set_int([vr["count"]], [True]), "must be a whole number from -2147483648 to 2147483647, got True"),
        (lambda: set_int([vr["count"]], [1001]), "parameter count must be from 0 to 1000, got 1001"),
        (lambda: set_str([vr["label"]], [3]), f"label (value reference {vr['label']}) must be a string, got 3"),
        (lambda: set_str([vr["label"]], [""]), "parameter label must not be empty"),
        (lambda: get_int([vr["label"]]), f"value reference {vr['label']} (label) is a String variable, not an {integer}"),
        (lambda: get_str([vr["count"]]), f"value reference {vr['count']} (count) is an {integer} variable, not a String"),
        (lambda: get_real([vr["steps"]]), f"value reference {vr['steps']} (steps) is an {integer} variable, not a {real}"),
        (lambda: set_int([vr["steps"]], [1]), f"steps (value reference {vr['steps']}) is an output and cannot be set"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError) as info:
            call()
        assert message in str(info.value) and message in errors[-1]
    assert get_int([vr["count"]]) == [2] and get_str([vr["label"]]) == ["ab"]  # nothing was stored


@pytest.mark.parametrize("version", [2, 3])
def test_state_and_reset_carry_integers_and_strings(version):
    s = slave(version)
    vr = s._vr
    get_int, set_int = access(s, version, "Integer")
    get_str, set_str = access(s, version, "String")
    s.enter_initialization_mode()
    set_int([vr["count"]], [5])
    set_str([vr["label"]], ["xyz"])
    s.exit_initialization_mode()
    s.do_step(0.0, 1.0)
    state = s._get_fmu_state()
    s.do_step(1.0, 1.0)
    assert get_str([vr["echo"]]) == ["xyz#2"]
    s._set_fmu_state(state)
    assert get_int([vr["steps"]]) == [6] and get_str([vr["echo"]]) == ["xyz#1"]
    s.reset_instance()
    assert get_int([vr["count"]]) == [2] and get_str([vr["label"]]) == ["ab"]


# -- built FMUs through FMPy ----------------------------------------------------------------

@pytest.fixture(scope="module")
def typed_fmus(tmp_path_factory) -> dict[int, Path]:
    """TypedEcho.fmu as FMI 2.0 and 3.0, with the project's native layer and the start values
    count = 3, label = "built" written by the build's model-description completion."""
    work = tmp_path_factory.mktemp("typed_src")
    pkg = work / "fmu_src"
    pkg.mkdir()
    for f in sorted(FMU_SRC_RUNTIME):
        shutil.copy2(Path(fmu_src.__file__).parent / f, pkg / f)
    packages = [pkg, Path(auv_model.__file__).parent, Path(controller.__file__).parent, FMUS / "typed_echo_adapter.py"]
    spec = AdapterSpec("TypedEcho", FMUS / SCRIPTS[2], {"y": ("x",), "steps": (), "echo": ()},
                       {"y": ("x", "gain", "negate", "count", "label"), "steps": ("count",), "echo": ("label",)},
                       FMUS / SCRIPTS[3])
    out = {}
    for version in (2, 3):
        script = work / f"script{version}" / SCRIPTS[version]
        script.parent.mkdir()
        shutil.copy2(FMUS / SCRIPTS[version], script)
        starts = script.parent / START_VALUES_FILE  # as cosim.build.python_fmus writes the defaults an FMU is built with
        starts.write_text(json.dumps(BUILT_STARTS))
        dest = tmp_path_factory.mktemp(f"typed{version}")
        if version == 2:
            from pythonfmu.builder import FmuBuilder

            fmu = Path(FmuBuilder.build_FMU(script, dest=dest, project_files=[*packages, starts]))
        else:
            from pythonfmu3.builder import FmuBuilder as Fmu3Builder

            fmu = Path(Fmu3Builder.build_FMU(script, dest=dest, project_files=[*packages, starts]))
        complete_fmu(fmu, spec, BUILT_STARTS)
        assert install_layer(fmu)
        out[version] = fmu
    return out


def _open(fmu: Path, version: int, tmp_path: Path):
    md = read_model_description(str(fmu))
    cls = FMU2Slave if version == 2 else FMU3Slave
    inst = cls(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp_path / "unzipped")),
               modelIdentifier=md.coSimulation.modelIdentifier, instanceName="echo")
    inst.instantiate()
    return md, inst, {v.name: v.valueReference for v in md.modelVariables}


@pytest.mark.parametrize("version", [2, 3])
def test_the_built_fmu_declares_and_serves_every_type(typed_fmus, version, tmp_path):
    fmu = typed_fmus[version]
    assert validate_fmu(str(fmu)) == []
    md, inst, vr = _open(fmu, version, tmp_path)
    types = {v.name: v.type for v in md.modelVariables}
    assert (types["count"], types["label"], types["steps"], types["echo"]) == (
        ("Integer", "String", "Integer", "String") if version == 2 else ("Int32", "String", "Int32", "String"))
    starts = {v.name: v.start for v in md.modelVariables}
    assert (starts["count"], starts["label"]) == ("3", "built")  # the build's start values
    get_int, set_int = (inst.getInteger, inst.setInteger) if version == 2 else (inst.getInt32, inst.setInt32)
    get_real, set_real = (inst.getReal, inst.setReal) if version == 2 else (inst.getFloat64, inst.setFloat64)
    if version == 2:
        inst.setupExperiment(startTime=0.0)
        inst.enterInitializationMode()
    else:
        inst.enterInitializationMode(startTime=0.0)
    def get_str(vrs):  # FMPy gives bytes for FMI 2.0, str for FMI 3.0
        return [x.decode("utf-8") if isinstance(x, bytes) else x for x in inst.getString(vrs)]

    assert get_int([vr["count"]]) == [3] and get_str([vr["label"]]) == ["built"]
    set_int([vr["count"]], [4])
    inst.setString([vr["label"]], ["über"])
    set_real([vr["x"]], [2.0])
    inst.exitInitializationMode()
    for k in range(3):
        inst.doStep(currentCommunicationPoint=0.1 * k, communicationStepSize=0.1)
    assert get_int([vr["steps"]]) == [7]
    assert get_str([vr["echo"], vr["label"]]) == ["über#3", "über"]
    assert get_real([vr["y"]]) == [2.0 * 4 * 4]
    inst.terminate()
    inst.freeInstance()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name, value, message", [
    ("count", -5, "parameter count must be from 0 to 1000, got -5"),
    ("label", "", "parameter label must not be empty"),
])
def test_the_built_fmu_refuses_a_bad_value_naming_it(typed_fmus, version, name, value, message):
    from cosim.errors import FMUError
    from fmi_helpers import Standalone

    with pytest.raises(FMUError) as info:
        Standalone(typed_fmus[version], "echo", {name: value})
    function = {("count", 2): "fmi2SetInteger", ("count", 3): "fmi3SetInt32"}.get((name, version),
                                                                                  f"fmi{version}SetString")
    assert info.value.log.startswith(f"TypedEcho 'echo': {function}: {message}")


def test_build_start_values_are_checked_by_type():
    with pytest.raises(BuildError, match="AUVPlant parameter m must be a number, got True"):
        checked_start_values("AUVPlant", {"m": True})
    with pytest.raises(BuildError, match="AUVPlant parameter five_dof must be a Boolean, got 1.0"):
        checked_start_values("AUVPlant", {"five_dof": 1.0})
    assert checked_start_values("AUVPlant", {"m": 250}) == {"m": 250.0}

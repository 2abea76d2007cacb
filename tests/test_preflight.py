"""Pre-flight check and execution order, on real pythonfmu FMUs and FMI 3.0 descriptions."""

from __future__ import annotations

from pathlib import Path

import pytest
from fmpy import read_model_description

from cosim.errors import FMUError, SystemCheckError
from cosim.engine.interfaces import output_dependencies
from cosim.engine.preflight import assert_valid, check_system, execution_order, si_unit, units_compatible
from cosim.engine.system import Component, Connection, System

import fmu_factory  # tests/fmus, on the path through conftest.py


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """Test FMUs; ``*_declared`` ones carry the output dependencies pythonfmu leaves out."""
    out = tmp_path_factory.mktemp("fmus")
    source = fmu_factory.build("cosim_test_source.py", out / "raw")
    sink = fmu_factory.build("cosim_test_sink.py", out / "raw")
    controller = fmu_factory.build("cosim_test_controller.py", out / "raw")
    declare = fmu_factory.declare
    return {
        "source": declare(source, out / "source/CosimTestSource.fmu", dependencies={"y": []},
                          units={"y": "m"}),
        "sink": sink,
        "sink_declared": declare(sink, out / "sink/CosimTestSink.fmu",
                                 dependencies={"seen": []}, units={"u": "m", "seen": "m"}),
        "sink_rad": declare(sink, out / "sink_rad/CosimTestSink.fmu", units={"u": "rad"}),
        "sink_no_start": declare(sink, out / "sink_no_start/CosimTestSink.fmu",
                                 drop_start=["u"]),
        "controller": controller,
        "controller_declared": declare(controller, out / "ctrl/CosimTestController.fmu",
                                       dependencies={"y": ["r", "u"]}),
        "controller_r_only": declare(controller, out / "ctrl_r/CosimTestController.fmu",
                                     dependencies={"y": ["r"]}),
    }


def feedback_loop(plant: Path, controller: Path, reference: Path) -> System:
    """reference -> controller <-> plant, declared in the 'wrong' order on purpose."""
    return System(
        "loop",
        (Component("plant", plant), Component("controller", controller),
         Component("reference", reference)),
        (Connection.between("reference.y", "controller.r"),
         Connection.between("plant.seen", "controller.u"),
         Connection.between("controller.y", "plant.u")))


@pytest.fixture
def loop(fmus) -> System:
    return feedback_loop(fmus["sink_declared"], fmus["controller_declared"], fmus["source"])


def _single(problems: list[str], needle: str) -> str:
    found = [p for p in problems if needle in p]
    assert len(found) == 1, problems
    return found[0]


# ----------------------------------------------------------------------------- valid systems


def test_valid_system_has_no_problems(loop):
    assert check_system(loop) == []
    assert_valid(loop)


def test_execution_order_follows_feedthrough(loop):
    assert execution_order(loop) == ["reference", "controller", "plant"]


def test_execution_order_of_a_chain_ignores_declaration_order(fmus):
    controller = fmus["controller_declared"]
    chain = System(
        "chain",
        (*(Component(n, controller) for n in ("c", "a", "b")), Component("r", fmus["source"])),
        (Connection.between("r.y", "a.r"), Connection.between("a.y", "b.r"),
         Connection.between("b.y", "c.r")))
    assert execution_order(chain) == ["r", "a", "b", "c"]


# ----------------------------------------------------------------------------- dependencies


def test_output_dependencies_tell_missing_from_empty(fmus):
    assert output_dependencies(read_model_description(str(fmus["sink"]))) == {
        "seen": frozenset({"u", "n"})}  # no declaration: every input
    assert output_dependencies(read_model_description(str(fmus["sink_declared"]))) == {
        "seen": frozenset()}  # dependencies=""
    assert output_dependencies(read_model_description(str(fmus["controller_r_only"]))) == {
        "y": frozenset({"r"})}


def test_algebraic_loop_is_named(fmus):
    system = feedback_loop(fmus["sink"], fmus["controller_declared"], fmus["source"])
    loop = _single(check_system(system), "algebraic loop")
    assert loop.startswith(
        "algebraic loop: plant.seen -> controller.u -> controller.y -> plant.u;")
    assert "plant.seen declares no dependencies" in loop
    with pytest.raises(SystemCheckError, match="algebraic loop: plant.seen -> controller.u"):
        execution_order(system)


def test_true_loop_of_two_feedthrough_blocks(fmus):
    controller = fmus["controller_declared"]
    system = System("ring", (Component("a", controller), Component("b", controller)),
                    (Connection.between("a.y", "b.u"), Connection.between("b.y", "a.u")))
    loop = _single(check_system(system), "algebraic loop")
    assert loop == "algebraic loop: a.y -> b.u -> b.y -> a.u"


def test_false_loop_avoided_when_dependencies_exclude_the_input(fmus):
    controller = fmus["controller_r_only"]  # y depends on r only, so a.u and b.u break the ring
    system = System("ring", (Component("a", controller), Component("b", controller),
                             Component("r", fmus["source"])),
                    (Connection.between("r.y", "a.r"), Connection.between("a.y", "b.u"),
                     Connection.between("r.y", "b.r"), Connection.between("b.y", "a.u")))
    assert not [p for p in check_system(system) if "loop" in p]
    # each has a feedthrough output driving the other, but into an input no output depends on (a
    # late input, set after every output is read): r, then a and b on r alone, then a.u and b.u
    assert check_system(system) == []
    assert execution_order(system) == ["r", "a", "b"]


# ----------------------------------------------------------------------------- problems


def test_every_problem_is_collected(loop):
    broken = System(loop.name, loop.components + (Component("extra", loop.source_path("plant")),),
                    loop.connections + (Connection.between("ghost.y", "plant.n"),
                                        Connection.between("reference.yy", "extra.u")))
    broken = broken.with_parameters({"controller.kk": 1.0})
    problems = check_system(broken)
    assert "connection ghost.y -> plant.n: unknown component 'ghost' (components: plant, " \
           "controller, reference, extra)" in problems
    assert "connection reference.yy -> extra.u: component 'reference' (CosimTestSource.fmu) " \
           "has no variable 'yy' (did you mean 'y'?)" in problems
    assert "parameter binding controller.kk = 1.0: component 'controller' " \
           "(CosimTestController.fmu) has no variable 'kk' (did you mean 'k'?)" in problems
    assert len(problems) == 3


def test_causality_mismatch(loop):
    system = System(loop.name, loop.components,
                    loop.connections + (Connection.between("plant.u", "controller.y"),))
    problems = check_system(system)
    assert ("connection plant.u -> controller.y: the start must be an output, but plant.u is "
            "an input") in problems
    assert ("connection plant.u -> controller.y: the end must be an input, but controller.y is "
            "an output") in problems


def test_type_mismatch(loop):
    system = System(loop.name, loop.components,
                    loop.connections + (Connection.between("reference.y", "plant.n"),))
    assert ("connection reference.y -> plant.n: type mismatch: reference.y is Real, plant.n is "
            "Integer") in check_system(system)


def test_unit_mismatch_where_both_declare_units(fmus):
    system = System("units", (Component("src", fmus["source"]), Component("snk", fmus["sink_rad"])),
                    (Connection.between("src.y", "snk.u"),))
    assert check_system(system) == [
        "connection src.y -> snk.u: unit mismatch: src.y is in 'm', snk.u in 'rad'"]
    undeclared = System("units", (Component("src", fmus["source"]), Component("snk", fmus["sink"])),
                        (Connection.between("src.y", "snk.u"),))
    assert check_system(undeclared) == []


def test_units_compare_by_si_base_units():
    assert units_compatible("m/s", "m.s-1")
    assert units_compatible("N.m", "kg.m2/s2")
    assert not units_compatible("m", "rad")
    assert not units_compatible("rad", "deg")
    assert si_unit("m/s2").exponents == (("m", 1), ("s", -2))
    assert si_unit("furlong") is None


def test_input_driven_twice(loop):
    system = System(loop.name, loop.components,
                    loop.connections + (Connection.between("reference.y", "plant.u"),))
    problems = check_system(system)
    assert "input plant.u is driven 2 times: by controller.y, reference.y" in problems


def test_unconnected_input_without_start_value(fmus):
    system = System("s", (Component("c", fmus["sink_no_start"]),))
    assert check_system(system, validate_fmus=False) == [
        "input c.u (CosimTestSink.fmu) is not connected, not bound and has no start value"]
    bound = system.with_parameters({"c.u": 1.0})
    assert check_system(bound, validate_fmus=False) == []


def test_fmu_validation_problems_name_the_fmu(fmus):
    system = System("s", (Component("c", fmus["sink_no_start"]),)).with_parameters({"c.u": 1.0})
    [problem] = check_system(system)
    assert problem.startswith("CosimTestSink.fmu (component 'c'): Variable \"u\" (line ")
    assert problem.endswith(") has no start value.")


def test_binding_problems(loop):
    system = loop.with_parameters({"reference.y": 1.0, "reference.gain": "fast",
                                   "reference.count": 2.5, "plant.u": 0.5, "plant.n": 3})
    problems = check_system(system)
    assert ("parameter binding reference.y = 1.0: expected a parameter or an input, but "
            "reference.y is an output") in problems
    assert "parameter binding reference.gain = 'fast': expected a Real value, got str" in problems
    assert ("parameter binding reference.count = 2.5: expected an Integer value, got float"
            in problems)
    assert ("parameter binding plant.u = 0.5: has no effect, the input is driven by "
            "controller.y") in problems
    assert len(problems) == 4  # binding the unconnected input plant.n is fine


def test_missing_fmu_is_reported(loop, tmp_path):
    system = loop.replace_component("plant", tmp_path / "Nowhere.fmu")
    problems = check_system(system)
    assert problems == [f"component 'plant': FMU not found: {tmp_path / 'Nowhere.fmu'}"]


def test_assert_valid_raises_every_problem(loop):
    system = loop.with_parameters({"plant.q": 1.0, "reference.r": 2.0})
    with pytest.raises(SystemCheckError) as caught:
        assert_valid(system)
    assert len(caught.value.problems) == 2
    lines = str(caught.value).splitlines()
    assert lines[0] == "system 'loop': 2 problems:"
    assert lines[1].startswith("  - parameter binding plant.q = 1.0")


# ----------------------------------------------------------------------------- pythonfmu modules


@pytest.fixture(scope="module")
def helpers(tmp_path_factory) -> dict[str, Path]:
    """Two versions of one project module, each shipped in FMUs built with it: with
    pythonfmu's binary (``<FMU>_<version>``) and with the native layer (``..._layer``)."""
    out = tmp_path_factory.mktemp("helpers")
    built = {}
    for version in ("a", "b"):
        helper = out / version / "cosim_test_helper.py"
        helper.parent.mkdir()
        helper.write_text(f"VERSION = {version!r}\n")
        for script in ("cosim_test_source.py", "cosim_test_sink.py"):
            for layer in (False, True):
                fmu = fmu_factory.build(script, out / version / str(layer), project_files=[helper],
                                        native_layer=layer)
                built[f"{fmu.stem}_{version}{'_layer' if layer else ''}"] = fmu
    return built


def test_pythonfmu_module_collision_names_fmus_and_module(helpers):
    system = System("s", (Component("src", helpers["CosimTestSource_a"]),
                          Component("snk", helpers["CosimTestSink_b"])))
    problem = _single(check_system(system), "collision")
    assert problem.startswith(
        "pythonfmu module collision: CosimTestSource.fmu (component 'src') and "
        "CosimTestSink.fmu (component 'snk') ship different versions of the top-level module "
        "'cosim_test_helper'")


def test_fmus_with_the_native_layer_never_collide(helpers):
    """The layer imports each FMU's modules apart; only FMUs with pythonfmu's binary share them."""
    system = System("s", (Component("src", helpers["CosimTestSource_a_layer"]),
                          Component("snk", helpers["CosimTestSink_b_layer"]),
                          Component("old", helpers["CosimTestSink_a"])))
    assert not [p for p in check_system(system) if "collision" in p]


def test_identical_shared_module_is_no_collision(helpers):
    system = System("s", (Component("src", helpers["CosimTestSource_a"]),
                          Component("snk", helpers["CosimTestSink_a"])))
    assert not [p for p in check_system(system) if "collision" in p]


# ----------------------------------------------------------------------------- FMI 3.0

FMI3_TEMPLATE = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="{name}" instantiationToken="{{{name}}}">
  <CoSimulation modelIdentifier="{name}"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
{variables}
  </ModelVariables>
  <ModelStructure>
{outputs}
  </ModelStructure>
</fmiModelDescription>
"""


def fmi3(tmp_path: Path, name: str, inputs: list[str], outputs: dict[str, list[str] | None]):
    """An FMI 3.0 model description; ``outputs`` maps names to dependencies (None: undeclared)."""
    references = {n: i for i, n in enumerate([*inputs, *outputs], start=1)}
    variables = [f'    <Float64 name="{n}" valueReference="{references[n]}" causality="input" '
                 f'start="0"/>' for n in inputs]
    variables += [f'    <Float64 name="{n}" valueReference="{references[n]}" causality="output"/>'
                  for n in outputs]
    structure = []
    for output, dependencies in outputs.items():
        declared = "" if dependencies is None else \
            f' dependencies="{" ".join(str(references[d]) for d in dependencies)}"'
        structure.append(f'    <Output valueReference="{references[output]}"{declared}/>')
    path = tmp_path / f"{name}.xml"
    path.write_text(FMI3_TEMPLATE.format(name=name, variables="\n".join(variables),
                                         outputs="\n".join(structure)))
    return read_model_description(str(path))


def fmi3_loop(tmp_path: Path, plant_dependencies: list[str] | None):
    descriptions = {
        "reference": fmi3(tmp_path, "Reference3", [], {"y": []}),
        "controller": fmi3(tmp_path, "Controller3", ["r", "u"], {"y": ["r", "u"]}),
        "plant": fmi3(tmp_path, "Plant3", ["u"], {"seen": plant_dependencies}),
    }
    files = {"reference": "Reference3.fmu", "controller": "Controller3.fmu", "plant": "Plant3.fmu"}
    system = feedback_loop(*(tmp_path / files[n] for n in ("plant", "controller", "reference")))
    return system, descriptions


def test_fmi3_execution_order(tmp_path):
    system, descriptions = fmi3_loop(tmp_path, plant_dependencies=[])
    assert descriptions["plant"].fmiVersion == "3.0"
    assert check_system(system, descriptions, validate_fmus=False) == []
    assert execution_order(system, descriptions) == ["reference", "controller", "plant"]


def test_fmi3_missing_dependencies_mean_all_inputs(tmp_path):
    system, descriptions = fmi3_loop(tmp_path, plant_dependencies=None)
    with pytest.raises(SystemCheckError) as caught:
        execution_order(system, descriptions)
    assert caught.value.problems[0].startswith(
        "algebraic loop: plant.seen -> controller.u -> controller.y -> plant.u")


# ----------------------------------------------------------------------------- FMU errors


def test_fmu_error_message_names_component_call_time_and_log():
    error = FMUError("plant", "fmi2DoStep", 3, time=1.0, log="step failed", fmu="AUVPlant.fmu")
    assert str(error) == ("component 'plant' (AUVPlant.fmu): fmi2DoStep returned fmi2Error at "
                          "t = 1.0 s; last log message: step failed")
    assert (error.component, error.function, error.status, error.time) == (
        "plant", "fmi2DoStep", "fmi2Error", 1.0)
    assert isinstance(error, RuntimeError)
    assert str(FMUError("c", "fmi3DoStep", 4)) == "component 'c': fmi3DoStep returned fmi3Fatal"

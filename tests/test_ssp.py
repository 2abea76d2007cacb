"""System model and SSP 1.0 reader/writer, including loads in libcosim and ecos."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest
from lxml import etree

from cosim.errors import SSPError, SystemCheckError
from cosim.files import scratch_dir
from cosim.ssp.archive import (PARAMETER_SET_NAME, SSC_NAMESPACE, SSD_NAMESPACE, SSV_NAMESPACE, read_ssd,
                       read_ssp, read_system, write_ssd, write_ssp)
from cosim.engine.system import Component, Connection, System

import fmu_factory  # tests/fmus, on the path through conftest.py

NS = {"ssd": SSD_NAMESPACE, "ssc": SSC_NAMESPACE, "ssv": SSV_NAMESPACE}
#: Source parameters and the output they give: y = 2.5 * 3 * (-1) * len("abcd").
PARAMETERS = {"gain": 2.5, "count": 3, "enabled": False, "label": "abcd"}
EXPECTED_Y = -30.0


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("fmus")
    built = out / "built"
    source = fmu_factory.build("cosim_test_source.py", built)
    sink = fmu_factory.build("cosim_test_sink.py", built)
    return {
        "source": fmu_factory.declare(source, out / "CosimTestSource.fmu", units={"y": "m"},
                                      dependencies={"y": []}),
        "sink": fmu_factory.declare(sink, out / "CosimTestSink.fmu",
                                    units={"u": "m", "seen": "m"}, dependencies={"seen": []}),
    }


@pytest.fixture
def system(fmus) -> System:
    return System(
        "demo",
        (Component("src", fmus["source"], PARAMETERS), Component("snk", fmus["sink"])),
        (Connection.between("src.y", "snk.u"),),
        start_time=0.0, stop_time=1.0)


def _ssd_root(ssp: Path) -> etree._Element:
    with zipfile.ZipFile(ssp) as archive:
        return etree.fromstring(archive.read("SystemStructure.ssd"))


# ----------------------------------------------------------------------------- system model


def test_with_parameters_splits_at_the_first_dot(system):
    changed = system.with_parameters({"src.gain": 4.0, "snk.a.b.c": 1})
    assert changed.component("src").parameters["gain"] == 4.0
    assert changed.component("src").parameters["count"] == 3
    assert dict(changed.component("snk").parameters) == {"a.b.c": 1}
    assert system.component("src").parameters["gain"] == 2.5  # the original is unchanged
    assert changed.parameters()["snk.a.b.c"] == 1


def test_unknown_names_are_errors_listing_the_valid_ones(system):
    with pytest.raises(SystemCheckError) as caught:
        system.with_parameters({"ctrl.k": 1.0, "nodot": 2.0})
    assert len(caught.value.problems) == 2
    assert "unknown component 'ctrl'" in str(caught.value)
    assert "src, snk" in str(caught.value)
    assert "'nodot'" in str(caught.value)
    with pytest.raises(SystemCheckError, match="unknown component 'plant'.*src, snk"):
        system.component("plant")


def test_replace_component_keeps_name_parameters_and_wiring(system, tmp_path):
    replaced = system.replace_component("src", tmp_path / "Other.fmu")
    assert replaced.source_path("src") == tmp_path / "Other.fmu"
    assert replaced.component("src").parameters == system.component("src").parameters
    assert replaced.connections == system.connections
    assert replaced != system


def test_model_is_validated_on_construction(fmus):
    with pytest.raises(ValueError, match="no dot"):
        Component("a.b", fmus["sink"])
    with pytest.raises(SystemCheckError, match="'x' is used more than once"):
        System("s", (Component("x", fmus["sink"]), Component("x", fmus["source"])))
    with pytest.raises(TypeError, match="x.p"):
        Component("x", fmus["sink"], {"p": [1.0]})
    assert Connection.between("a.eta.x", "b.eta.x") == Connection("a", "eta.x", "b", "eta.x")
    assert str(Connection("a", "eta.x", "b", "eta.x")) == "a.eta.x -> b.eta.x"


def test_equality_ignores_where_the_fmus_lie(fmus, tmp_path):
    here = System("s", (Component("x", fmus["sink"], {"p": 1.0}),))
    there = System("s", (Component("x", tmp_path / fmus["sink"].name, {"p": 1.0}),),
                   base_dir=tmp_path)
    assert here == there and hash(here) == hash(there)
    assert here != System("s", (Component("x", fmus["sink"], {"p": 2.0}),))
    assert here != System("s", (Component("x", fmus["source"], {"p": 1.0}),))


# ----------------------------------------------------------------------------- writing


def test_ssp_round_trip_gives_an_equal_system(system, tmp_path):
    path = write_ssp(system, tmp_path / "demo.ssp")
    read = read_ssp(path, extract_dir=tmp_path / "extracted")
    assert read == system
    extracted = (tmp_path / "extracted" / "resources" / "CosimTestSource.fmu").resolve()
    assert read.source_path("src") == extracted
    assert read.source_path("src").is_file()
    values = read.component("src").parameters
    types = [type(values[k]) for k in ("gain", "count", "enabled", "label")]
    assert types == [float, int, bool, str]
    assert (read.start_time, read.stop_time) == (0.0, 1.0)


def test_ssd_round_trip_writes_relative_sources(system, tmp_path):
    folder = tmp_path / "sub"
    (folder / "resources").mkdir(parents=True)
    for c in system.components:
        shutil.copyfile(system.source_path(c.name), folder / "resources" / c.fmu_name)
        system = system.replace_component(c.name, folder / "resources" / c.fmu_name)
    path = write_ssd(system, folder / "SystemStructure.ssd")
    read = read_ssd(path)
    assert read == system
    assert read.source_path("snk") == system.source_path("snk")
    sources = etree.parse(str(path)).getroot().xpath("//ssd:Component/@source", namespaces=NS)
    assert sorted(sources) == ["resources/CosimTestSink.fmu", "resources/CosimTestSource.fmu"]


def test_an_ssd_is_not_written_with_sources_outside_its_folder(system, tmp_path):
    with pytest.raises(SystemCheckError, match=r"component 'src': .*CosimTestSource.fmu is outside .*sub, "
                                               r"the folder of the .ssd"):
        write_ssd(system, tmp_path / "sub" / "SystemStructure.ssd")
    assert not (tmp_path / "sub" / "SystemStructure.ssd").exists()


def test_an_archive_is_unpacked_per_process_and_removed_at_exit(system, tmp_path):
    path = write_ssp(system, tmp_path / "demo.ssp")
    first, second = read_ssp(path), read_ssp(path)
    assert first.base_dir != second.base_dir
    assert first.base_dir.is_relative_to(scratch_dir()) and second.base_dir.is_relative_to(scratch_dir())
    assert read_system(path) == system
    script = (f"from cosim.ssp.archive import read_ssp; from cosim.files import scratch_dir; "
              f"s = read_ssp({str(path)!r}); print(scratch_dir()); assert s.base_dir.is_dir()")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert not Path(proc.stdout.strip()).exists()


def test_written_ssd_is_valid_ssp_1_0(system, tmp_path):
    root = _ssd_root(write_ssp(system, tmp_path / "demo.ssp"))
    schema_dir = Path(fmpy.__file__).parent / "ssp" / "schema"
    schema = etree.XMLSchema(file=str(schema_dir / "SystemStructureDescription.xsd"))
    assert schema.validate(root), schema.error_log
    assert root.get("version") == "1.0"
    assert root.nsmap == NS  # the tools match prefixes literally


def test_written_ssd_dialect(system, tmp_path):
    root = _ssd_root(write_ssp(system, tmp_path / "demo.ssp"))
    src = root.find(".//ssd:Component[@name='src']", NS)
    assert src.get("type") == "application/x-fmu-sharedlibrary"
    assert src.get("source") == "resources/CosimTestSource.fmu"
    kinds = {c.get("name"): (c.get("kind"), etree.QName(c[0]).localname)
             for c in src.iterfind("ssd:Connectors/ssd:Connector", NS)}
    assert kinds == {"gain": ("parameter", "Real"), "count": ("parameter", "Integer"),
                     "enabled": ("parameter", "Boolean"), "label": ("parameter", "String"),
                     "y": ("output", "Real")}
    assert src.find("ssd:Connectors/ssd:Connector[@name='y']/ssc:Real", NS).get("unit") == "m"
    assert root.find("ssd:Units/ssc:Unit[@name='m']/ssc:BaseUnit", NS).attrib == {"m": "1"}
    parameter_set = src.find(".//ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet", NS)
    assert parameter_set.get("name") == PARAMETER_SET_NAME
    values = {p.get("name"): (etree.QName(p[0]).localname, p[0].get("value"))
              for p in parameter_set.iterfind("ssv:Parameters/ssv:Parameter", NS)}
    assert values == {"gain": ("Real", "2.5"), "count": ("Integer", "3"),
                      "enabled": ("Boolean", "false"), "label": ("String", "abcd")}


def test_integer_bound_to_a_real_parameter_is_written_as_real(system, tmp_path):
    root = _ssd_root(write_ssp(system.with_parameters({"src.gain": 2}), tmp_path / "d.ssp"))
    gain = root.find(".//ssv:Parameter[@name='gain']/ssv:Real", NS)
    assert gain.get("value") == "2.0"


def test_ssp_is_reproducible(system, tmp_path):
    a = write_ssp(system, tmp_path / "a.ssp").read_bytes()
    b = write_ssp(system, tmp_path / "b.ssp").read_bytes()
    assert a == b


def test_writer_refuses_a_system_that_fails_the_check(system, tmp_path):
    broken = System(system.name, system.components,
                    (Connection.between("src.y", "snk.nothing"),))
    with pytest.raises(SystemCheckError, match="has no variable 'nothing'"):
        write_ssp(broken, tmp_path / "broken.ssp")
    assert not (tmp_path / "broken.ssp").exists()
    with pytest.raises(SystemCheckError, match="unknown component 'ghost'"):
        write_ssp(system, tmp_path / "d.ssp", fmus={"ghost": system.source_path("src")})


# ----------------------------------------------------------------------------- reading errors


@pytest.fixture
def ssd_dir(system, tmp_path) -> Path:
    """An extracted SSP: SystemStructure.ssd and resources/, to be edited by a test."""
    with zipfile.ZipFile(write_ssp(system, tmp_path / "demo.ssp")) as archive:
        archive.extractall(tmp_path / "dir")
    return tmp_path / "dir"


def _edit(ssd_dir: Path, old: str, new: str) -> Path:
    path = ssd_dir / "SystemStructure.ssd"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return path


def test_malformed_xml_names_file_and_line(ssd_dir):
    path = _edit(ssd_dir, "</ssd:Connections>", "</ssd:Connection>")
    with pytest.raises(SSPError, match=r"SystemStructure\.ssd, line \d+: malformed XML") as caught:
        read_ssd(path)
    assert caught.value.line is not None and str(path) in caught.value.path


def test_truncated_zip_names_the_file(system, tmp_path):
    path = write_ssp(system, tmp_path / "demo.ssp")
    truncated = tmp_path / "truncated.ssp"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(SSPError, match="truncated.ssp: not a valid SSP archive"):
        read_ssp(truncated, extract_dir=tmp_path / "x")


def test_archive_without_ssd(tmp_path):
    path = tmp_path / "empty.ssp"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("Other.ssd", "<x/>")
    with pytest.raises(SSPError, match=r"empty.ssp: no SystemStructure.ssd .*found: Other.ssd"):
        read_ssp(path, extract_dir=tmp_path / "x")


def test_missing_fmu_names_the_component(ssd_dir):
    (ssd_dir / "resources" / "CosimTestSink.fmu").unlink()
    with pytest.raises(SSPError, match="component 'snk': FMU not found: .*CosimTestSink.fmu"):
        read_ssd(ssd_dir / "SystemStructure.ssd")


def test_unknown_parameter_type(ssd_dir):
    path = _edit(ssd_dir, '<ssv:Integer value="3"/>', '<ssv:Enumeration value="three"/>')
    with pytest.raises(SSPError, match=r"line \d+: <ssv:Enumeration>: unsupported parameter type"):
        read_ssd(path)
    path = _edit(ssd_dir, '<ssv:Enumeration value="three"/>', '<ssv:Complex value="3"/>')
    with pytest.raises(SSPError, match=r"<ssv:Parameter name='count'>: expected one of ssv:Real"):
        read_ssd(path)


def test_unknown_connector_type(ssd_dir):
    path = _edit(ssd_dir, "<ssc:Integer/>", "<ssc:Binary/>")
    with pytest.raises(SSPError, match=r"line \d+: <ssc:Binary>: unsupported connector type"):
        read_ssd(path)


def test_bad_values_and_unsupported_features(ssd_dir):
    path = _edit(ssd_dir, '<ssv:Real value="2.5"/>', '<ssv:Real value="fast"/>')
    with pytest.raises(SSPError, match="expected a number, got 'fast'"):
        read_ssd(path)
    _edit(ssd_dir, '<ssv:Real value="fast"/>', '<ssv:Real value="2.5"/>')
    _edit(ssd_dir, 'endConnector="u"/>',
          'endConnector="u"><ssc:LinearTransformation factor="2"/></ssd:Connection>')
    with pytest.raises(SSPError, match="transformations are not supported"):
        read_ssd(path)


def test_connection_to_undeclared_connector(ssd_dir):
    path = _edit(ssd_dir, 'endConnector="u"', 'endConnector="v"')
    with pytest.raises(SSPError, match=r"line \d+: connection src.y -> snk.v: component 'snk' "
                                       r"declares no connector 'v'"):
        read_ssd(path)


def test_separate_ssv_file_reads_like_inline(ssd_dir, system):
    _move_bindings_to_ssv(ssd_dir)
    assert read_ssd(ssd_dir / "SystemStructure.ssd") == system


def _move_bindings_to_ssv(ssd_dir: Path) -> None:
    """Rewrite every inline parameter set as a separate .ssv file referenced by ``source``."""
    path = ssd_dir / "SystemStructure.ssd"
    tree = etree.parse(str(path))
    for binding in tree.iterfind(".//ssd:ParameterBinding", NS):
        component = binding.getparent().getparent().get("name")
        values = binding.find("ssd:ParameterValues", NS)
        parameter_set = values.find("ssv:ParameterSet", NS)
        standalone = etree.fromstring(etree.tostring(parameter_set))
        etree.ElementTree(standalone).write(str(ssd_dir / f"{component}.ssv"),
                                            xml_declaration=True, encoding="UTF-8")
        binding.remove(values)
        binding.set("source", f"{component}.ssv")
    tree.write(str(path), xml_declaration=True, encoding="UTF-8")


# ----------------------------------------------------------------------------- third-party tools

LIBCOSIM_RUN = """
import json, os, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
execution = CosimExecution.from_ssp_file(sys.argv[1], step_size=int(0.1e9))
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
execution.simulate_until(int(1e9))
values = {}
for name in ("src", "snk"):
    index = execution.slave_index_from_instance_name(name)
    for variable in execution.slave_variables(index):
        if variable.type == 0:  # real
            value = observer.last_real_values(index, [variable.reference])[0]
            values[name + "." + variable.name.decode()] = value
print(json.dumps(values), flush=True)
os._exit(0)  # skip pythonfmu's crash-prone interpreter teardown (docs/fmi-notes.md)
"""

ECOS_RUN = """
import json, os, sys
from ecospy import EcosSimulation
simulation = EcosSimulation(ssp_path=sys.argv[1], step_size=0.1)
simulation.init(parameter_set=sys.argv[2] or None)
simulation.step_until(1.0)
names = ("src::y", "src::gain", "snk::u", "snk::seen")
print(json.dumps({n.replace("::", "."): simulation.get_real(n) for n in names}), flush=True)
os._exit(0)
"""


def _run(script: str, *args: str) -> dict[str, float]:
    done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _tool_ssp(system: System, tmp_path: Path, form: str) -> Path:
    path = write_ssp(system, tmp_path / "demo.ssp")
    if form == "inline":
        return path
    with zipfile.ZipFile(path) as archive:
        archive.extractall(tmp_path / form)
    _move_bindings_to_ssv(tmp_path / form)
    return tmp_path / form  # both tools also load an extracted directory


needs = {name: pytest.mark.skipif(importlib.util.find_spec(name) is None,
                                  reason=f"{name} is not installed")
         for name in ("libcosimpy", "ecospy")}


@needs["libcosimpy"]
@pytest.mark.parametrize("form", ["inline", "ssv-file"])
def test_libcosim_applies_the_parameter_binding(system, tmp_path, form):
    values = _run(LIBCOSIM_RUN, str(_tool_ssp(system, tmp_path, form)))
    assert values["src.gain"] == 2.5
    assert values["src.y"] == EXPECTED_Y
    assert values["snk.u"] == EXPECTED_Y and values["snk.seen"] == EXPECTED_Y


@needs["ecospy"]
@pytest.mark.parametrize("form", ["inline", "ssv-file"])
def test_ecos_applies_the_named_parameter_set(system, tmp_path, form):
    values = _run(ECOS_RUN, str(_tool_ssp(system, tmp_path, form)), PARAMETER_SET_NAME)
    assert values == {"src.y": EXPECTED_Y, "src.gain": 2.5, "snk.u": EXPECTED_Y,
                      "snk.seen": EXPECTED_Y}


@needs["ecospy"]
def test_ecos_ignores_bindings_unless_the_set_is_named(system, tmp_path):
    values = _run(ECOS_RUN, str(write_ssp(system, tmp_path / "demo.ssp")), "")
    assert values["src.gain"] == 1.0 and values["src.y"] == 1.0  # the FMU's own start values

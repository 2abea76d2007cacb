"""SSP 1.0 system files: read and write ``SystemStructure.ssd`` and ``.ssp`` archives.

The writer writes one dialect that libcosim and ecos both run unchanged (``docs/ssp-notes.md``
says why each choice); connectors come from the FMUs' interfaces, the authority on ports. The
reader accepts both binding forms (later values win), any namespace prefixes and sources that
resolve inside the archive or the ``.ssd``'s folder; it raises :class:`~cosim.errors.SSPError`
naming the file and line for anything malformed, unsafe or unsupported (README, "The command
line"), then validates against the SSP 1.0 schemas FMPy ships. :func:`read_model` also keeps
each component's parameter sets and its ``proxyfmu://`` sources (the third-party runners need both).
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import shutil
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path
from typing import BinaryIO
from urllib.parse import quote, unquote, urlparse
from urllib.request import url2pathname

import fmpy
from fmpy.model_description import BaseUnit, ModelDescription, ModelVariable
from cosim.build.units import BASE_UNITS, si_unit
from lxml import etree

from cosim.archives import (ArchiveError, check_xml_size, not_a_file, refused_xml, safe_parser, syntax_error_text,
                             unpack)
from cosim.errors import SSPError, SystemCheckError
from cosim.files import atomic_write, scratch_dir
from cosim.version import package_version
from cosim.engine.interfaces import FMUInterface, value_kind, variable_unit
from cosim.engine.preflight import check_system
from cosim.engine.system import Component, Connection, ParameterValue, System

__all__ = [
    "PARAMETER_SET_NAME", "PROXY_SCHEME", "SSD_FILE_NAME", "ParameterSet", "SspModel", "read_model",
    "read_ssd", "read_ssp", "read_system", "write_ssd", "write_ssp",
]

SSD_NAMESPACE = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NAMESPACE = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NAMESPACE = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
_NSMAP = {"ssd": SSD_NAMESPACE, "ssc": SSC_NAMESPACE, "ssv": SSV_NAMESPACE}

#: The annotation of the default experiment that carries the system's communication step
#: (:attr:`System.step`; SSP 1.0 has no attribute for it, and other tools ignore it):
#: ``<ssc:Annotation type="...">`` holding ``<auv:FixedStep stepSize="0.05"/>``.
STEP_ANNOTATION = "org.auv-cosim.experiment"
STEP_NAMESPACE = "urn:auv-cosim:ssp:experiment"
_PREFIXES = {uri: prefix for prefix, uri in _NSMAP.items()}

SSD_FILE_NAME = "SystemStructure.ssd"
#: The component source prefix of an FMU that ecos runs in a proxyfmu process.
PROXY_SCHEME = "proxyfmu://"
FMU_TYPE = "application/x-fmu-sharedlibrary"
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
#: Name of the parameter set written for every component (ecos applies it only by this name).
PARAMETER_SET_NAME = "initialValues"
RESOURCES = "resources"

_CONNECTOR_KINDS = {"input": "input", "output": "output", "parameter": "parameter",
                    "structuralParameter": "parameter",
                    "calculatedParameter": "calculatedParameter"}
_SSP_KINDS = ("input", "output", "parameter", "calculatedParameter", "inout")
_TYPES = ("Real", "Integer", "Boolean", "String")
_UNSUPPORTED_TYPES = ("Enumeration", "Binary")
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def _ssd(tag: str) -> str:
    return f"{{{SSD_NAMESPACE}}}{tag}"


def _ssc(tag: str) -> str:
    return f"{{{SSC_NAMESPACE}}}{tag}"


def _ssv(tag: str) -> str:
    return f"{{{SSV_NAMESPACE}}}{tag}"


# ============================================================================= writing


def _format_real(value: float) -> str:
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "INF" if value > 0 else "-INF"
    return repr(float(value))


def _typed_value(value: ParameterValue, variable: ModelVariable | None) -> tuple[str, str]:
    """(ssv type name, text) for a bound value, typed after the FMU variable when it fits."""
    kind = value_kind(variable) if variable is not None else None
    if isinstance(value, bool):
        return "Boolean", "true" if value else "false"
    if isinstance(value, str):
        return "String", value
    if kind == "Real" or isinstance(value, float):
        return "Real", _format_real(float(value))
    return "Integer", str(int(value))


def _generation_tool() -> str:
    return f"auv-cosim {package_version()}"


def _unit_definitions(interfaces: Mapping[str, FMUInterface]) -> dict[str, dict[str, str]]:
    """Unit name -> ``ssc:BaseUnit`` attributes, for every unit of a Real port that has one."""
    declared: dict[str, BaseUnit] = {}
    for interface in interfaces.values():
        for unit in interface.model_description.unitDefinitions:
            if unit.baseUnit is not None:
                declared.setdefault(unit.name, unit.baseUnit)
    definitions = {}
    for interface in interfaces.values():
        for variable in interface.variables.values():
            unit = variable_unit(variable)
            if (not unit or unit in definitions or value_kind(variable) != "Real"
                    or variable.causality not in _CONNECTOR_KINDS):
                continue
            attributes = _base_unit_attributes(unit, declared.get(unit))
            if attributes is not None:
                definitions[unit] = attributes
    return definitions


def _base_unit_attributes(unit: str, declared: BaseUnit | None) -> dict[str, str] | None:
    if declared is not None:
        exponents = {b: getattr(declared, b) for b in BASE_UNITS}
        factor, offset = declared.factor, declared.offset
    else:
        parsed = si_unit(unit)
        if parsed is None:
            return None
        exponents, factor, offset = dict(parsed.exponents), parsed.factor, 0.0
    attributes = {b: str(e) for b, e in exponents.items() if e}
    if factor != 1.0:
        attributes["factor"] = repr(float(factor))
    if offset != 0.0:
        attributes["offset"] = repr(float(offset))
    return attributes


def _connector(parent: etree._Element, variable: ModelVariable,
               units: Mapping[str, object]) -> None:
    kind = _CONNECTOR_KINDS.get(variable.causality)
    type_name = value_kind(variable)
    if kind is None or type_name not in _TYPES:
        return
    element = etree.SubElement(parent, _ssd("Connector"), name=variable.name, kind=kind)
    type_element = etree.SubElement(element, _ssc(type_name))
    unit = variable_unit(variable)
    if type_name == "Real" and unit in units:
        type_element.set("unit", unit)


def _parameter_binding(parent: etree._Element, component: Component,
                       interface: FMUInterface) -> None:
    bindings = etree.SubElement(parent, _ssd("ParameterBindings"))
    binding = etree.SubElement(bindings, _ssd("ParameterBinding"))
    values = etree.SubElement(binding, _ssd("ParameterValues"))
    parameter_set = etree.SubElement(values, _ssv("ParameterSet"), version="1.0",
                                     name=PARAMETER_SET_NAME)
    parameters = etree.SubElement(parameter_set, _ssv("Parameters"))
    for name, value in component.parameters.items():
        type_name, text = _typed_value(value, interface.variables.get(name))
        parameter = etree.SubElement(parameters, _ssv("Parameter"), name=name)
        etree.SubElement(parameter, _ssv(type_name), value=text)


def _component_element(parent: etree._Element, component: Component, interface: FMUInterface,
                       source: str, units: Mapping[str, object]) -> None:
    element = etree.SubElement(parent, _ssd("Component"), name=component.name, type=FMU_TYPE,
                               source=source)
    connectors = etree.SubElement(element, _ssd("Connectors"))
    for variable in interface.variables.values():
        _connector(connectors, variable, units)
    if len(connectors) == 0:
        element.remove(connectors)
    if component.parameters:
        _parameter_binding(element, component, interface)


def _ssd_tree(system: System, interfaces: Mapping[str, FMUInterface],
              sources: Mapping[str, str]) -> etree._Element:
    root = etree.Element(_ssd("SystemStructureDescription"), nsmap=_NSMAP, version="1.0",
                         name=system.name, generationTool=_generation_tool())
    system_element = etree.SubElement(root, _ssd("System"), name=system.name)
    units = _unit_definitions(interfaces)
    elements = etree.SubElement(system_element, _ssd("Elements"))
    for component in system.components:
        _component_element(elements, component, interfaces[component.name],
                           sources[component.name], units)
    if system.connections:
        connections = etree.SubElement(system_element, _ssd("Connections"))
        for c in system.connections:
            etree.SubElement(connections, _ssd("Connection"), startElement=c.start_component,
                             startConnector=c.start_variable, endElement=c.end_component,
                             endConnector=c.end_variable)
    if units:
        units_element = etree.SubElement(root, _ssd("Units"))
        for name, attributes in units.items():
            unit = etree.SubElement(units_element, _ssc("Unit"), name=name)
            etree.SubElement(unit, _ssc("BaseUnit"), attributes)
    experiment = etree.SubElement(root, _ssd("DefaultExperiment"),
                                  startTime=_format_real(system.start_time))
    if system.stop_time is not None:
        experiment.set("stopTime", _format_real(system.stop_time))
    if system.step is not None:
        annotation = etree.SubElement(etree.SubElement(experiment, _ssd("Annotations")), _ssc("Annotation"),
                                      type=STEP_ANNOTATION)
        etree.SubElement(annotation, f"{{{STEP_NAMESPACE}}}FixedStep", nsmap={"auv": STEP_NAMESPACE},
                         stepSize=_format_real(system.step))
    return root


def _serialize(root: etree._Element) -> bytes:
    return (b'<?xml version="1.0" encoding="UTF-8"?>\n'
            + etree.tostring(root, encoding="UTF-8", pretty_print=True))


def _interfaces_for_writing(system: System,
                            model_descriptions: Mapping[str, ModelDescription] | None,
                            check: bool) -> dict[str, FMUInterface]:
    interfaces, problems = system.load_interfaces(model_descriptions)
    if problems:
        raise SystemCheckError(problems, system.name)
    if check:
        known = {name: i.model_description for name, i in interfaces.items()}
        problems = check_system(system, known, validate_fmus=False)
        if problems:
            raise SystemCheckError(problems, system.name)
    return interfaces


def _relative_uri(target: Path, base: Path) -> str:
    try:
        relative = Path(os.path.relpath(target, base.resolve()))
    except ValueError:  # another drive (Windows)
        return target.as_uri()
    return quote(relative.as_posix(), safe="/")


def write_ssd(system: System, path: str | PathLike[str],
              model_descriptions: Mapping[str, ModelDescription] | None = None,
              check: bool = True) -> Path:
    """Write ``system`` as a ``.ssd`` file; FMU sources are written relative to its directory,
    which must hold them (a reader refuses sources outside the folder of an ``.ssd``, so an FMU
    elsewhere is an error here; :func:`write_ssp` packs FMUs from anywhere).

    Connectors are taken from the FMUs (or ``model_descriptions``, by component name). With
    ``check`` the system must pass :func:`cosim.engine.preflight.check_system` (without FMU
    validation) first, else :class:`SystemCheckError`.
    """
    path = Path(path)
    folder = path.parent.resolve()
    outside = [f"component '{c.name}': {system.source_path(c.name)}" for c in system.components
               if not system.source_path(c.name).resolve().is_relative_to(folder)]
    if outside:
        raise SystemCheckError([f"{p} is outside {folder}, the folder of the .ssd (readers take "
                                f"only sources inside it); put the FMUs there or write an .ssp"
                                for p in outside], system.name)
    interfaces = _interfaces_for_writing(system, model_descriptions, check)
    sources = {c.name: _relative_uri(system.source_path(c.name), path.parent)
               for c in system.components}
    data = _serialize(_ssd_tree(system, interfaces, sources))
    atomic_write(path, data)
    return path


def _archive_members(paths: Mapping[str, Path]) -> dict[str, str]:
    """Component -> archive member ``resources/X.fmu``; one member per distinct FMU file."""
    members: dict[str, str] = {}
    taken: dict[str, Path] = {}
    for component, path in paths.items():
        member = f"{RESOURCES}/{path.name}"
        if member in taken and not _same_file(taken[member], path):
            member = f"{RESOURCES}/{component}/{path.name}"
        taken.setdefault(member, path)
        members[component] = member
    return members


def _same_file(a: Path, b: Path) -> bool:
    return a == b or _file_digest(a) == _file_digest(b)


def _file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _zip_entry(name: str, compress: int) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=_ZIP_EPOCH)
    info.compress_type = compress
    info.external_attr = 0o644 << 16
    return info


def write_ssp(system: System, path: str | PathLike[str],
              fmus: Mapping[str, str | PathLike[str]] | None = None,
              check: bool = True) -> Path:
    """Write ``system`` as an ``.ssp`` archive with its FMUs under ``resources/``.

    ``fmus`` maps component names to the FMU file to pack; a component it does not name packs
    its own source. The archive is byte-for-byte reproducible. ``check`` as for
    :func:`write_ssd`.
    """
    path = Path(path)
    given = fmus or {}
    unknown = [name for name in given if name not in system.component_names]
    if unknown:
        raise SystemCheckError([f"fmus: unknown component '{n}' (components: "
                                f"{', '.join(system.component_names)})" for n in unknown],
                               system.name)
    paths = {c.name: Path(given[c.name]).resolve() if c.name in given
             else system.source_path(c.name) for c in system.components}
    components = tuple(Component(c.name, paths[c.name], c.parameters) for c in system.components)
    packed = replace(system, components=components, interfaces={})
    interfaces = _interfaces_for_writing(packed, None, check)
    members = _archive_members(paths)
    data = _serialize(_ssd_tree(packed, interfaces, members))

    def write(file: BinaryIO) -> None:
        with zipfile.ZipFile(file, "w") as archive:
            archive.writestr(_zip_entry(SSD_FILE_NAME, zipfile.ZIP_DEFLATED), data)
            for member in dict.fromkeys(members.values()):
                component = next(c for c, m in members.items() if m == member)
                with paths[component].open("rb") as source, \
                        archive.open(_zip_entry(member, zipfile.ZIP_STORED), "w") as target:
                    shutil.copyfileobj(source, target)

    atomic_write(path, write)
    return path


# ============================================================================= reading


class _Document:
    """An SSD or SSV file being read: its display name (for errors), its directory, and the
    folder every file it names must lie in (``root``: the unpacked archive, or the folder of an
    ``.ssd`` on disk; ``container`` says which, for messages)."""

    def __init__(self, file: Path, display: str, root: Path | None = None,
                 container: str | None = None) -> None:
        self.file = file
        self.display = display
        self.directory = file.parent
        self.root = (root or file.parent).resolve()
        self.container = container or f"the folder of the .ssd ({self.root})"

    def error(self, message: str, element: etree._Element | None = None) -> SSPError:
        if element is not None:
            message = f"{_label(element)}: {message}"
        return SSPError(message, path=self.display,
                        line=element.sourceline if element is not None else None)

    def parse(self) -> etree._Element:
        """The document's root; a DOCTYPE or an entity reference is refused (SSP files have
        neither, and they are how entity-expansion attacks come in)."""
        parser = safe_parser()
        try:
            check_xml_size(self.file.stat().st_size, self.display)
        except ArchiveError as error:
            raise SSPError(str(error)) from None
        except OSError as error:
            raise SSPError(f"cannot read file: {error}", path=self.display) from None
        try:
            tree = etree.parse(str(self.file), parser)
        except etree.XMLSyntaxError as error:
            raise SSPError(f"malformed XML: {syntax_error_text(error)}", path=self.display,
                           line=error.lineno) from None
        except OSError as error:
            raise SSPError(f"cannot read file: {error}", path=self.display) from None
        refused = refused_xml(tree, "SSP")
        if refused is not None:
            raise SSPError(refused[0], path=self.display, line=refused[1])
        return tree.getroot()

    def attribute(self, element: etree._Element, name: str) -> str:
        value = element.get(name)
        if value is None:
            raise self.error(f"missing attribute '{name}'", element)
        return value


def _label(element: etree._Element) -> str:
    qname = etree.QName(element)
    prefix = _PREFIXES.get(qname.namespace, element.prefix)
    tag = f"{prefix}:{qname.localname}" if prefix else qname.localname
    name = element.get("name")
    return f"<{tag} name='{name}'>" if name is not None else f"<{tag}>"


def _children(element: etree._Element) -> Iterator[etree._Element]:
    """Child elements, without comments and processing instructions."""
    return (child for child in element if isinstance(child.tag, str))


def _local(element: etree._Element, namespace: str) -> str | None:
    """Local name of ``element`` if it is in ``namespace``."""
    qname = etree.QName(element)
    return qname.localname if qname.namespace == namespace else None


def _float(doc: _Document, element: etree._Element, name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise doc.error(f"attribute '{name}': expected a number, got {text!r}", element) from None


def _parameter_value(doc: _Document, parameter: etree._Element) -> ParameterValue:
    typed = [child for child in _children(parameter) if _local(child, SSV_NAMESPACE) in
             (*_TYPES, *_UNSUPPORTED_TYPES)]
    if len(typed) != 1:
        found = ", ".join(_label(c) for c in _children(parameter)) or "nothing"
        raise doc.error(f"expected one of ssv:Real, ssv:Integer, ssv:Boolean, ssv:String, "
                        f"found {found}", parameter)
    element = typed[0]
    type_name = _local(element, SSV_NAMESPACE)
    if type_name in _UNSUPPORTED_TYPES:
        raise doc.error(f"unsupported parameter type ssv:{type_name} (supported: "
                        f"ssv:Real, ssv:Integer, ssv:Boolean, ssv:String)", element)
    text = doc.attribute(element, "value")
    if type_name == "Real":
        return _float(doc, element, "value", text)
    if type_name == "Integer":
        try:
            return int(text)
        except ValueError:
            raise doc.error(f"expected an integer value, got {text!r}", element) from None
    if type_name == "Boolean":
        if text not in ("true", "false", "1", "0"):
            raise doc.error(f"expected a boolean value, got {text!r}", element)
        return text in ("true", "1")
    return text


@dataclass(frozen=True)
class ParameterSet:
    """One ``ssv:ParameterSet`` bound to a component: its name (None if it has none) and values."""

    name: str | None
    values: Mapping[str, ParameterValue]


def _parameter_set(doc: _Document, element: etree._Element) -> ParameterSet:
    if _local(element, SSV_NAMESPACE) != "ParameterSet":
        raise doc.error("expected an ssv:ParameterSet", element)
    parameters = element.find(_ssv("Parameters"))
    values = {} if parameters is None else {doc.attribute(p, "name"): _parameter_value(doc, p)
                                            for p in parameters.iterfind(_ssv("Parameter"))}
    return ParameterSet(element.get("name"), values)


def _binding(doc: _Document, binding: etree._Element) -> ParameterSet:
    if binding.get("type", PARAMETER_SET_TYPE) != PARAMETER_SET_TYPE:
        raise doc.error(f"unsupported parameter binding type {binding.get('type')!r}", binding)
    if binding.get("prefix"):
        raise doc.error("parameter binding 'prefix' is not supported", binding)
    if binding.get("sourceBase", "SSD") != "SSD":
        raise doc.error("only sourceBase=\"SSD\" is supported", binding)
    if binding.find(_ssd("ParameterMapping")) is not None:
        raise doc.error("ssd:ParameterMapping is not supported", binding)
    inline = binding.find(_ssd("ParameterValues"))
    source = binding.get("source")
    if source is not None and inline is not None:
        raise doc.error("has both a 'source' and inline ssd:ParameterValues", binding)
    if source is not None:
        file = _source_path(doc, binding, source)
        if not file.is_file():
            raise doc.error(f"parameter file not found: {file}", binding)
        ssv = _Document(file, str(file), doc.root, doc.container)
        root = ssv.parse()
        _validate(ssv, root, _SSV_SCHEMA)
        return _parameter_set(ssv, root)
    if inline is None:
        raise doc.error("has neither a 'source' nor inline ssd:ParameterValues", binding)
    sets = list(_children(inline))
    if len(sets) != 1:
        raise doc.error("expected exactly one ssv:ParameterSet", inline)
    return _parameter_set(doc, sets[0])


def _bindings(doc: _Document, component: etree._Element) -> tuple[ParameterSet, ...]:
    bindings = component.find(_ssd("ParameterBindings"))
    return tuple(_binding(doc, b) for b in (() if bindings is None else bindings.iterfind(_ssd("ParameterBinding"))))


def _connector_names(doc: _Document, component: etree._Element) -> set[str]:
    """Declared connector names, after checking their kind and type."""
    names = set()
    connectors = component.find(_ssd("Connectors"))
    for connector in () if connectors is None else connectors.iterfind(_ssd("Connector")):
        name = doc.attribute(connector, "name")
        kind = doc.attribute(connector, "kind")
        if kind not in _SSP_KINDS:
            raise doc.error(f"unknown connector kind {kind!r} (expected one of "
                            f"{', '.join(_SSP_KINDS)})", connector)
        for child in _children(connector):
            type_name = _local(child, SSC_NAMESPACE)
            if type_name in _UNSUPPORTED_TYPES:
                raise doc.error(f"unsupported connector type ssc:{type_name} (supported: "
                                f"ssc:Real, ssc:Integer, ssc:Boolean, ssc:String)", child)
            if type_name not in _TYPES and _local(child, SSD_NAMESPACE) not in (
                    "ConnectorGeometry", "Annotations"):
                raise doc.error("unknown connector type or element", child)
        names.add(name)
    return names


def _source_path(doc: _Document, element: etree._Element, source: str,
                 attribute: str = "source") -> Path:
    """The file ``source`` names, which must lie inside ``doc.root`` (the archive, or the folder
    of an ``.ssd``): an absolute path, a ``file:`` URI or a relative path that leads out of it
    is refused, naming the element, the attribute and the path."""
    if source.startswith(PROXY_SCHEME):  # ecos: the FMU runs in a proxyfmu process
        _, found, source = source.partition("file=")
        if not found:
            raise doc.error(f"proxyfmu source without a 'file=' part: {source!r}", element)
    uri = urlparse(source)
    if uri.scheme == "file":
        if uri.netloc not in ("", "localhost"):
            raise doc.error(f"attribute '{attribute}' = {source!r}: a file: URI on another host "
                            f"is not supported; expected a path inside {doc.container}", element)
        path = Path(url2pathname(uri.path))
    elif uri.scheme and len(uri.scheme) > 1:  # one letter: a Windows drive
        raise doc.error(f"unsupported source URI {source!r} (expected a relative path or "
                        f"a file: URI)", element)
    else:
        path = Path(unquote(source))
    resolved = (doc.directory / path).resolve()  # an absolute path stays itself
    if path.is_absolute() or not resolved.is_relative_to(doc.root):
        where = "outside the archive" if doc.container == "the archive" else \
            f"outside {doc.container}"
        example = "resources/X.fmu" if element.tag == _ssd("Component") else "resources/X.ssv"
        raise doc.error(f"attribute '{attribute}' = {source!r} points {where}; expected a path "
                        f"inside it, such as {example}", element)
    return resolved


def _component(doc: _Document, element: etree._Element) -> tuple[Component, set[str], tuple[ParameterSet, ...]]:
    name = doc.attribute(element, "name")
    component_type = element.get("type", FMU_TYPE)
    if component_type != FMU_TYPE:
        raise doc.error(f"unsupported component type {component_type!r} (expected {FMU_TYPE})",
                        element)
    if element.get("implementation", "any") not in ("any", "CoSimulation"):
        raise doc.error(f"unsupported implementation {element.get('implementation')!r} "
                        f"(only CoSimulation)", element)
    source = _source_path(doc, element, doc.attribute(element, "source"))
    sets = _bindings(doc, element)
    values: dict[str, ParameterValue] = {}
    for parameter_set in sets:  # several bindings apply in order, later values win
        values.update(parameter_set.values)
    try:
        component = Component(name, source, values)
    except (ValueError, TypeError) as error:
        raise doc.error(str(error), element) from None
    return component, _connector_names(doc, element), sets


def _connection(doc: _Document, element: etree._Element) -> Connection:
    for end in ("startElement", "endElement"):
        if element.get(end) is None:
            raise doc.error(f"no '{end}': connections to the system's own connectors are not "
                            f"supported", element)
    for child in _children(element):
        if _local(child, SSD_NAMESPACE) not in ("ConnectionGeometry", "Annotations"):
            raise doc.error(f"unsupported {_label(child)} (transformations are not supported)",
                            child)
    return Connection(*(doc.attribute(element, a) for a in
                        ("startElement", "startConnector", "endElement", "endConnector")))


def _elements(doc: _Document, system: etree._Element) -> list[tuple[Component, set[str], tuple[ParameterSet, ...]]]:
    elements = system.find(_ssd("Elements"))
    result = []
    for child in () if elements is None else _children(elements):
        if _local(child, SSD_NAMESPACE) != "Component":
            raise doc.error("unsupported element (only ssd:Component is supported here)", child)
        result.append(_component(doc, child))
    return result


def _connections(doc: _Document, system: etree._Element,
                 connectors: Mapping[str, set[str]]) -> list[Connection]:
    element = system.find(_ssd("Connections"))
    connections, dangling = [], []
    for child in () if element is None else element.iterfind(_ssd("Connection")):
        connection = _connection(doc, child)
        for component, variable in ((connection.start_component, connection.start_variable),
                                    (connection.end_component, connection.end_variable)):
            if component not in connectors:
                dangling.append(f"line {child.sourceline}: connection {connection}: no "
                                f"component named '{component}'")
            elif variable not in connectors[component]:
                dangling.append(f"line {child.sourceline}: connection {connection}: component "
                                f"'{component}' declares no connector '{variable}'")
        connections.append(connection)
    if dangling:
        raise SSPError("connections to undeclared elements or connectors:\n  "
                       + "\n  ".join(dangling), path=doc.display)
    return connections


def _default_experiment(doc: _Document, root: etree._Element) -> tuple[float, float | None, float | None]:
    """Start time, stop time and the communication step of the project's annotation (if any)."""
    element = root.find(_ssd("DefaultExperiment"))
    if element is None:
        return 0.0, None, None
    start, stop = element.get("startTime"), element.get("stopTime")
    fixed = element.find(f"{_ssd('Annotations')}/{_ssc('Annotation')}[@type='{STEP_ANNOTATION}']/"
                         f"{{{STEP_NAMESPACE}}}FixedStep")
    step = None if fixed is None else _float(doc, fixed, "stepSize", doc.attribute(fixed, "stepSize"))
    return (0.0 if start is None else _float(doc, element, "startTime", start),
            None if stop is None else _float(doc, element, "stopTime", stop), step)


def _check_fmus_exist(doc: _Document, components: list[Component]) -> None:
    missing = [f"component '{c.name}': FMU not found: {c.source}"
               for c in components if not c.source.is_file()]
    if missing:
        raise SSPError("\n  ".join(["missing FMU files:", *missing]), path=doc.display)


@dataclass(frozen=True)
class SspModel:
    """What an SSD says: the system model, and what it does not keep, the parameter sets of
    each component in the order of its bindings and the components with ``proxyfmu://`` sources."""

    system: System
    parameter_sets: Mapping[str, tuple[ParameterSet, ...]]
    proxied: frozenset[str]


#: The SSP 1.0 schemas that FMPy ships (fmpy/ssp/schema), which it validates against too.
_SCHEMA_DIR = Path(fmpy.__file__).parent / "ssp" / "schema"
_SSD_SCHEMA = "SystemStructureDescription.xsd"
_SSV_SCHEMA = "SystemStructureParameterValues.xsd"


@functools.cache
def _schema(name: str) -> etree.XMLSchema:
    return etree.XMLSchema(file=str(_SCHEMA_DIR / name))


def _validate(doc: _Document, root: etree._Element, schema_name: str) -> None:
    """Every violation of the SSP 1.0 schema, with its line, in one :class:`SSPError`."""
    schema = _schema(schema_name)
    if not schema.validate(root):
        problems = [f"line {e.line}: {e.message}" for e in schema.error_log]
        raise SSPError("not valid against the SSP 1.0 schema " + schema_name + ":\n  " + "\n  ".join(problems),
                       path=doc.display)


def _read_document(doc: _Document) -> SspModel:
    root = doc.parse()
    if etree.QName(root).text != _ssd("SystemStructureDescription"):
        raise doc.error(f"not an SSP system structure description (expected "
                        f"ssd:SystemStructureDescription in namespace {SSD_NAMESPACE})", root)
    system = root.find(_ssd("System"))
    if system is None:
        raise doc.error("no ssd:System element", root)
    name = doc.attribute(system, "name")
    if not name.strip():
        raise doc.error("attribute 'name' is empty; expected the system's name", system)
    elements = _elements(doc, system)
    connections = _connections(doc, system, {c.name: names for c, names, _ in elements})
    components = [component for component, _, _ in elements]
    _check_fmus_exist(doc, components)
    start, stop, step = _default_experiment(doc, root)
    # the project's own checks first (their messages name the element); then the schema
    _validate(doc, root, _SSD_SCHEMA)
    try:
        model = System(name, tuple(components), tuple(connections), start, stop, base_dir=doc.directory, step=step)
    except SystemCheckError as error:
        raise doc.error("; ".join(error.problems), system) from None
    proxied = frozenset(doc.attribute(e, "name") for e in system.iterfind(f"{_ssd('Elements')}/{_ssd('Component')}")
                        if e.get("source", "").startswith(PROXY_SCHEME))
    return SspModel(model, {c.name: sets for c, _, sets in elements}, proxied)


def read_ssd(path: str | PathLike[str]) -> System:
    """Read a ``.ssd`` file; component sources are resolved to absolute FMU paths."""
    return _read_ssd(path).system


def _regular_file(path: str | PathLike[str]) -> Path:
    """``path`` if it is a regular file; else an :class:`SSPError` saying what it is (a FIFO or
    a device is never opened: reading one may block for ever or never end)."""
    file = Path(path)
    if not file.is_file() or not_a_file(file) is not None:
        what = not_a_file(file)
        if what is None:
            raise SSPError("no such file", path=path)
        raise SSPError(f"{what}, not a file; expected an .ssp archive, an .ssd file or a folder "
                       f"holding {SSD_FILE_NAME}", path=path)
    return file


def _read_ssd(path: str | PathLike[str]) -> SspModel:
    file = _regular_file(path).resolve()
    return _read_document(_Document(file, str(path)))


def read_ssp(path: str | PathLike[str], extract_dir: str | PathLike[str] | None = None) -> System:
    """Read an ``.ssp`` archive; see :func:`read_model`."""
    return _read_ssp(_regular_file(path), extract_dir, str(path)).system


def _read_ssp(file: Path, extract_dir: str | PathLike[str] | None, display: str) -> SspModel:
    """Read an ``.ssp`` archive; its FMUs are extracted and sources point at them.

    The archive is checked first (:func:`cosim.archives.unpack`: no member outside it,
    at most ``AUV_COSIM_MAX_EXTRACT_MB`` MB unpacked) and extracted into ``extract_dir``
    (replacing what is there), by default into a folder of its own in this process's scratch
    folder (:func:`cosim.files.scratch_dir`), removed when the process ends. Every file the SSD
    names must lie inside the archive; ``file`` is checked to be a regular file (:func:`_regular_file`).
    """
    if extract_dir is None:
        destination = Path(tempfile.mkdtemp(prefix=f"{file.stem}_", dir=scratch_dir()))
    else:
        destination = Path(extract_dir).resolve()
    try:
        unpack(file, destination, "SSP archive", required=SSD_FILE_NAME, replace=extract_dir is not None)
    except ArchiveError as error:
        if extract_dir is None:  # the folder made for it above
            shutil.rmtree(destination, ignore_errors=True)
        raise SSPError(str(error)) from None
    ssd = destination / SSD_FILE_NAME
    return _read_document(_Document(ssd, f"{display}/{SSD_FILE_NAME}", destination, "the archive"))


def read_model(path: str | PathLike[str]) -> SspModel:
    """Read an ``.ssp`` archive, a ``.ssd`` file or a directory holding ``SystemStructure.ssd``
    into the system model and the parameter sets as bound (validated against the SSP 1.0
    schema; an archive is extracted, its FMUs' paths point at the extracted files)."""
    file = Path(path)
    if file.is_dir():
        return _read_ssd(file / SSD_FILE_NAME)
    _regular_file(file)
    if file.suffix.lower() == ".ssp" or zipfile.is_zipfile(file):
        return _read_ssp(file, None, str(path))
    return _read_ssd(file)


def read_system(path: str | PathLike[str]) -> System:
    """Read an ``.ssp`` archive, a ``.ssd`` file or a directory holding ``SystemStructure.ssd``."""
    return read_model(path).system

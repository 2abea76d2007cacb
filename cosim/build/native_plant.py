"""Build the native C plant: the plant of :mod:`auv_model` as an FMI 2.0 or 3.0 FMU that needs
no Python at run time, ``AUVPlantC``, offering co-simulation and model exchange.

``AUVPlantC`` is a drop-in replacement for the pythonfmu plant ``AUVPlant``: the same variable
names, causalities, types, parameters and step semantics (docs/cosimulation.md), and, like it,
both interfaces. In model exchange its continuous states are x = [eta, nu] (the outputs) with the
derivatives ``der(eta.x)`` ... ``der(nu.r)``, and it has no events: an importer integrates it with
its own solver. The one model structure serves both interfaces: the velocity through the water
``nu_r`` depends on the current input ``v_c`` in model exchange, so it is declared to (a
dependency a co-simulation importer may take as conservative: at a communication point it does
not, docs/fmi-notes.md).

Nothing is typed twice: the variable list, units, descriptions and start values come from
:func:`auv_model.parameter_table`, :func:`auv_model.settings_table` and :mod:`fmu_src.interface`
(unit names in FMI syntax and their SI base units as in :mod:`cosim.build.python_fmus`), the
parameter checks from the rule tables of :mod:`auv_model.parameters`. From them this module writes
``modelDescription.xml`` and two C headers, ``auv_plant_variables.h`` (value references, names,
start values) and ``auv_plant_rules.h`` (the rules), and compiles the C sources of
``fmu_src/native`` (the model ``auv_plant.c``, its FMI side ``plant_fmu.c``, the core
``fmu_core.c`` and the file of the FMI version) with the system C compiler
(:mod:`cosim.build.compiler`) against the FMI headers that fmpy ships.

>>> from pathlib import Path
>>> fmu = build_native_plant(Path("build"))     # doctest: +SKIP
>>> fmu = build_native_plant(Path("build/fmi3"), fmi_version=3, start_values={"m": 250.0})     # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import re
import shlex
import string
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from auv_model import parameter_table, settings_table
from auv_model import parameters as rules
from auv_model.errors import AUVError
import fmu_src
from fmu_src.interface import (ETA, ETA0, NU, NU0, NU_R, PLANT_ALL_OUTPUTS, PLANT_INPUTS, TAU, UNITS, V_C,
                               V_C_DOT, STATE_DERIVATIVES, described)

from . import compiler as compilers
from . import python_fmus
from .python_fmus import ADAPTERS, base_unit_exponents
from .units import unit_name

__all__ = [
    "INTERFACES",
    "MODEL_IDENTIFIER",
    "NativeBuildError",
    "NativeVariable",
    "build_native_plant",
    "build_native_plant_set",
    "compiler_command",
    "model_description_xml",
    "native_compiler_available",
    "native_variables",
    "rules_header",
    "variables_header",
]

#: The model identifier of the plant (its library is ``binaries/<platform>/AUVPlantC.so``).
MODEL_IDENTIFIER = "AUVPlantC"

#: The interfaces the plant offers, by FMI's element name (in the schema's order).
INTERFACES = ("ModelExchange", "CoSimulation")

NATIVE = Path(fmu_src.__file__).parent / "native"

#: The hand-written C sources: the model, its FMI side, the core (the file of the FMI version,
#: ``fmi<version>_functions.c``, comes beside them) and their headers.
SOURCES = (NATIVE / "auv_plant.c", NATIVE / "plant_fmu.c", NATIVE / "fmu_core.c")
HEADERS = (NATIVE / "auv_plant.h", NATIVE / "fmu_core.h", NATIVE / "fmi_unsupported.h")
#: The C source of the model (as the FMI 2.0 ``SourceFiles`` first name it).
SOURCE = SOURCES[0]

#: The generated headers: value references and start values, and the parameter rules.
HEADER_NAME = "auv_plant_variables.h"
RULES_HEADER_NAME = "auv_plant_rules.h"

#: Flags of the shared library beside :data:`cosim.build.compiler.SHARED_FLAGS`.
#: ``-ffp-contract=off`` keeps a * b + c as two roundings, as in Python.
COMPILE_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-fvisibility=hidden", "-ffp-contract=off")

#: The FMI headers of each version (their bytes enter the compile cache's digest).
FMI_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
               3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}


class NativeBuildError(AUVError, RuntimeError):
    """The native plant FMU could not be built (no C compiler, a compile error, an unsupported platform)."""


@dataclass(frozen=True)
class NativeVariable:
    """One FMI variable of the native plant."""

    name: str
    value_reference: int
    type: str  # "Real" or "Boolean"
    causality: str  # "output", "input", "parameter", "local" or "independent"
    variability: str  # "continuous" or "fixed"
    initial: str | None
    start: float | bool  # for outputs: the value before initialization (they are calculated from x0)
    unit: str  # as in the tables, e.g. "kg m2/s"; written in FMI syntax ("kg.m2/s")
    description: str
    derivative_of: str | None = None  # the state of a state derivative


def _check_version(fmi_version: int) -> None:
    if fmi_version not in FMI_HEADERS:
        raise NativeBuildError(f"FMI version {fmi_version!r}: the native plant is built for FMI 2.0 and 3.0")


def native_variables(fmi_version: int = 2, start_values: Mapping[str, object] | None = None,
                     ) -> tuple[NativeVariable, ...]:
    """Every variable of the native plant, in value-reference order; ``start_values`` ({parameter:
    value}) are other defaults of its parameters (checked by :func:`checked_start_values`).

    Real value references are grouped so that the C code can classify them by range: the
    outputs, the state ``eta.*``, ``nu.*`` and ``nu_r.*``, the state derivatives (of model
    exchange), the inputs ``tau.*``, ``v_c.*``, ``v_c_dot.*``, the vehicle parameters, the initial
    state ``eta0.*``, ``nu0.*`` and the Real plant settings; then the Boolean settings; then (FMI
    3.0) the independent variable ``time``.
    """
    _check_version(fmi_version)
    starts = checked_start_values(start_values or {})
    rows: list[tuple] = []
    for name in PLANT_ALL_OUTPUTS:
        rows.append((name, "Real", "output", "continuous", "calculated", 0.0, UNITS[name], described(name)))
    for state, name in zip(ETA + NU, STATE_DERIVATIVES):
        rows.append((name, "Real", "local", "continuous", "calculated", 0.0, UNITS[name], described(name), state))
    for name in PLANT_INPUTS:
        rows.append((name, "Real", "input", "continuous", None, 0.0, UNITS[name], described(name)))
    for name, default, unit, description in parameter_table():
        rows.append((name, "Real", "parameter", "fixed", "exact", float(starts.get(name, default)), unit,
                     _with_unit(description, unit)))
    for name in ETA0 + NU0:
        rows.append((name, "Real", "parameter", "fixed", "exact", float(starts.get(name, 0.0)), UNITS[name],
                     described(name)))
    settings = settings_table()
    for name, default, unit, description in settings:
        if isinstance(default, float):
            rows.append((name, "Real", "parameter", "fixed", "exact", float(starts.get(name, default)), unit,
                         _with_unit(description, unit)))
    for name, default, unit, description in settings:
        if isinstance(default, bool):
            rows.append((name, "Boolean", "parameter", "fixed", "exact", bool(starts.get(name, default)), unit,
                         _with_unit(description, unit)))
        elif not isinstance(default, float):
            raise NativeBuildError(
                f"plant setting {name} has a default of type {type(default).__name__}; "
                "the native plant supports float (Real) and bool (Boolean) settings only"
            )
    if fmi_version == 3:
        rows.append(("time", "Real", "independent", "continuous", None, 0.0, "s", "simulation time [s]"))
    return tuple(NativeVariable(name, vr, *row) for vr, (name, *row) in enumerate(rows))


def _with_unit(description: str, unit: str) -> str:
    return f"{description} [{unit}]" if unit else description


def checked_start_values(values: Mapping[str, object]) -> dict[str, object]:
    """``values`` ({parameter: value}) as defaults of the native plant's parameters: the same
    parameters and checks as the pythonfmu plant's (:func:`cosim.build.python_fmus.checked_start_values`,
    whose message a :class:`NativeBuildError` carries)."""
    if not values:
        return {}
    try:
        return python_fmus.checked_start_values("AUVPlant", values)
    except python_fmus.BuildError as exc:
        raise NativeBuildError(str(exc)) from None


# -- modelDescription.xml -------------------------------------------------------------------


def _guid(variables: Sequence[NativeVariable], sources: Iterable[Path]) -> str:
    """A GUID that changes whenever the interface or a C source changes (and only then)."""
    h = hashlib.sha256(repr(variables).encode("utf-8"))
    for path in sources:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"auv-cosim:{MODEL_IDENTIFIER}:{h.hexdigest()}")) + "}"


def _start_text(value: float | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value))


_DESCRIPTION = ("6-DOF underactuated AUV plant (Fossen 2011 model, Table 1 parameters) in an ocean current, native C; "
                "co-simulation: fixed-step RK4 with tau held over each step; model exchange: continuous states eta, nu "
                "and their derivatives, no events")


def _interface_attributes(fmi_version: int, interface: str) -> dict[str, str]:
    identifier = MODEL_IDENTIFIER
    if fmi_version == 2:
        common = {"modelIdentifier": identifier, "needsExecutionTool": "false",
                  "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "true",
                  "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
                  "providesDirectionalDerivative": "false"}
        if interface == "ModelExchange":
            return {**common, "completedIntegratorStepNotNeeded": "true"}
        return {**common, "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
                "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false"}
    common = {"modelIdentifier": identifier, "needsExecutionTool": "false",
              "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
              "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false"}
    if interface == "ModelExchange":
        return {**common, "needsCompletedIntegratorStep": "false"}
    return {**common, "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
            "hasEventMode": "false"}


def model_description_xml(variables: Sequence[NativeVariable], guid: str, fmi_version: int = 2) -> bytes:
    """The ``modelDescription.xml`` of the native plant (FMI 2.0 or 3.0, model exchange and
    co-simulation)."""
    _check_version(fmi_version)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0" if fmi_version == 2 else "3.0",
        "modelName": MODEL_IDENTIFIER,
        "guid" if fmi_version == 2 else "instantiationToken": guid,
        "description": _DESCRIPTION,
        "generationTool": "auv-cosim cosim.build.native_plant",
        "variableNamingConvention": "structured",
        **({"numberOfEventIndicators": "0"} if fmi_version == 2 else {}),
    })
    for interface in INTERFACES:
        element = ET.SubElement(root, interface, _interface_attributes(fmi_version, interface))
        if fmi_version == 2:
            source_files = ET.SubElement(element, "SourceFiles")
            for path in _c_files(fmi_version):
                ET.SubElement(source_files, "File", {"name": path.name})
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in sorted({unit_name(v.unit) for v in variables if v.unit}):
        ET.SubElement(ET.SubElement(units, "Unit", {"name": unit}), "BaseUnit",
                      {k: str(e) for k, e in base_unit_exponents(unit).items()})
    categories = ET.SubElement(root, "LogCategories")
    for name, description in (
        ("logEvents", "instantiation and other events"),
        ("logStatusWarning", "warnings"),
        ("logStatusError", "errors: invalid parameters, non-finite inputs or states, the theta = +-90 deg singularity"),
    ):
        ET.SubElement(categories, "Category", {"name": name, "description": description})

    model_variables = ET.SubElement(root, "ModelVariables")
    refer = _indices(variables) if fmi_version == 2 else {v.name: str(v.value_reference) for v in variables}
    for v in variables:
        attributes = {"name": v.name, "valueReference": str(v.value_reference), "description": v.description,
                      "causality": v.causality, "variability": v.variability}
        if v.initial is not None:
            attributes["initial"] = v.initial
        typed = {}
        if v.type == "Real" and v.unit:
            typed["unit"] = unit_name(v.unit)
        if v.initial not in ("calculated", None) or v.causality == "input":
            typed["start"] = _start_text(v.start)
        if v.derivative_of:
            typed["derivative"] = refer[v.derivative_of]
        if fmi_version == 2:
            ET.SubElement(ET.SubElement(model_variables, "ScalarVariable", attributes), v.type, typed)
        else:
            ET.SubElement(model_variables, "Float64" if v.type == "Real" else v.type, {**attributes, **typed})
    _model_structure(root, variables, refer, fmi_version)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _indices(variables: Sequence[NativeVariable]) -> dict[str, str]:
    return {v.name: str(i) for i, v in enumerate(variables, start=1)}


def _model_structure(root: ET.Element, variables: Sequence[NativeVariable], refer: dict[str, str],
                     fmi_version: int) -> None:
    """The pythonfmu plant's (:func:`cosim.build.python_fmus.model_structure` of the adapter spec of
    ``AUVPlant`` with model exchange): the state outputs depend on no input, nu_r on the current
    input and the states it takes, a state derivative on every state and input; at initialization
    each output on its initial-state parameters (and nu_r on the current inputs), a derivative on
    every known (no ``dependencies``)."""
    shape = python_fmus.model_structure(ADAPTERS["AUVPlant"], [v.name for v in variables if v.causality == "output"],
                                        [v.name for v in variables if v.causality == "input"], model_exchange=True)

    def unknown(name, on, reference):
        attributes = {reference: refer[name]}
        if on is not None:
            attributes["dependencies"] = " ".join(refer[n] for n in on)
        return attributes

    structure = ET.SubElement(root, "ModelStructure")
    if fmi_version == 2:
        for tag, unknowns in (("Outputs", shape.outputs), ("Derivatives", shape.derivatives),
                              ("InitialUnknowns", sorted(shape.initial_unknowns, key=lambda u: int(refer[u[0]])))):
            group = ET.SubElement(structure, tag)
            for name, on in unknowns:
                ET.SubElement(group, "Unknown", unknown(name, on, "index"))
        return
    for tag, unknowns in (("Output", shape.outputs), ("ContinuousStateDerivative", shape.derivatives),
                          ("InitialUnknown", shape.initial_unknowns)):
        for name, on in unknowns:
            ET.SubElement(structure, tag, unknown(name, on, "valueReference"))


def _build_description(fmi_version: int) -> bytes:
    """``sources/buildDescription.xml`` of an FMI 3.0 source FMU."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    configuration = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": MODEL_IDENTIFIER})
    source_set = ET.SubElement(configuration, "SourceFileSet", {"language": "C99"})
    for path in _c_files(fmi_version):
        ET.SubElement(source_set, "SourceFile", {"name": path.name})
    ET.SubElement(configuration, "Library", {"name": "m"})
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


# -- the C headers --------------------------------------------------------------------------


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_text(text: str, indent: str) -> str:
    """A C string literal of ``text``, split into adjacent literals of lines within 120 characters."""
    chunks, line = [], ""
    for word in text.split(" "):
        if line and len(line) + len(word) > 100:
            chunks.append(line)
            line = ""
        line += word + " "
    chunks.append(line[:-1])
    return ("\n" + indent).join(_c_string(chunk) for chunk in chunks)


def _c_identifier(name: str) -> str:
    return re.sub(r"[^0-9A-Za-z_]", "_", name)


def _first(variables: Iterable[NativeVariable], names: Sequence[str]) -> int:
    by_name = {v.name: v.value_reference for v in variables}
    refs = [by_name[n] for n in names]
    if refs != list(range(refs[0], refs[0] + len(refs))):
        raise NativeBuildError(f"value references of {names} are not contiguous")
    return refs[0]


def variables_header(variables: Sequence[NativeVariable], guid: str) -> str:
    """``auv_plant_variables.h``: value references, names and start values for the C sources."""
    reals = [v for v in variables if v.type == "Real" and v.causality != "independent"]
    booleans = [v for v in variables if v.type == "Boolean"]
    time = [v.value_reference for v in variables if v.causality == "independent"]
    derivatives = [v.name for v in variables if v.derivative_of]
    vehicle = [name for name, *_ in parameter_table()]
    if [v.value_reference for v in reals] != list(range(len(reals))):
        raise NativeBuildError("Real value references must be 0, 1, 2, ...")
    first_parameter = min(v.value_reference for v in reals if v.causality == "parameter")
    first_input = min(v.value_reference for v in reals if v.causality == "input")
    lines = [
        f"/* {HEADER_NAME}: generated by cosim/build/native_plant.py from auv_model.parameter_table(),",
        " * auv_model.settings_table() and fmu_src.interface. Do not edit. */",
        "#ifndef AUV_PLANT_VARIABLES_H",
        "#define AUV_PLANT_VARIABLES_H",
        "",
        f"#define AUV_MODEL_IDENTIFIER {_c_string(MODEL_IDENTIFIER)}",
        f"#define AUV_GUID {_c_string(guid)}",
        "",
        "/* Real value references, by group */",
        f"#define AUV_VR_STATE {_first(variables, ETA + NU)} /* outputs eta.x ... nu.r: the state x = [eta, nu] */",
        f"#define AUV_N_STATE {len(ETA + NU)}",
        f"#define AUV_VR_DERIVATIVE {_first(variables, derivatives)} /* der(eta.x) ... der(nu.r) (model exchange) */",
        f"#define AUV_N_DERIVATIVE {len(derivatives)}",
        f"#define AUV_VR_NU_R {_first(variables, NU_R)} /* outputs nu_r.u ... nu_r.w */",
        f"#define AUV_N_NU_R {len(NU_R)}",
        f"#define AUV_VR_INPUT {first_input} /* the inputs; every Real before them is computed */",
        f"#define AUV_N_INPUT {len(PLANT_INPUTS)}",
        f"#define AUV_VR_TAU {_first(variables, TAU)} /* inputs tau.X, tau.M, tau.N */",
        f"#define AUV_N_TAU {len(TAU)}",
        f"#define AUV_VR_V_C {_first(variables, V_C)} /* inputs v_c.x ... v_c.z */",
        f"#define AUV_VR_V_C_DOT {_first(variables, V_C_DOT)} /* inputs v_c_dot.x ... v_c_dot.z */",
        f"#define AUV_VR_PARAMETER {first_parameter} /* every Real from here on is a fixed parameter */",
        f"#define AUV_VR_VEHICLE {_first(variables, vehicle)} /* the vehicle parameters, in table order */",
        f"#define AUV_N_VEHICLE {len(vehicle)}",
        f"#define AUV_VR_STATE0 {_first(variables, ETA0 + NU0)} /* eta0.x ... nu0.r: the initial state */",
        f"#define AUV_N_REAL {len(reals)}",
        f"#define AUV_VR_TIME {time[0] if time else -1} /* the independent variable (FMI 3.0), -1 if none */",
        "",
        "/* Boolean value references */",
        f"#define AUV_VR_BOOLEAN {booleans[0].value_reference if booleans else len(reals)}",
        f"#define AUV_N_BOOLEAN {len(booleans)}",
        "",
        "/* plant settings: value references */",
    ]
    for name, *_ in settings_table():
        vr = next(v.value_reference for v in variables if v.name == name)
        lines.append(f"#define AUV_VR_{_c_identifier(name).upper()} {vr}")
    lines += ["", "/* vehicle parameters: index within the vehicle block */"]
    lines += [f"#define AUV_P_{_c_identifier(name)} {i}" for i, name in enumerate(vehicle)]
    lines += ["", "static const char *const AUV_REAL_NAMES[AUV_N_REAL] = {"]
    lines += [f"    {_c_string(v.name)}," for v in reals]
    lines += ["};", "", "static const double AUV_REAL_START[AUV_N_REAL] = {"]
    lines += [f"    {float(v.start)!r}, /* {v.name} */" for v in reals]
    lines += ["};", "", "static const char *const AUV_BOOLEAN_NAMES[AUV_N_BOOLEAN] = {"]
    lines += [f"    {_c_string(v.name)}," for v in booleans]
    lines += ["};", "", "static const int AUV_BOOLEAN_START[AUV_N_BOOLEAN] = {"]
    lines += [f"    {int(bool(v.start))}, /* {v.name} */" for v in booleans]
    lines += ["};", "", "#endif /* AUV_PLANT_VARIABLES_H */", ""]
    return "\n".join(lines)


#: The rule kinds the C plant checks (a Boolean is always a Boolean there), with their C names.
_C_KINDS = {rules.FINITE: 1, rules.POSITIVE: 2, rules.NOT_POSITIVE: 3, rules.FINITE_POSITIVE: 4,
            rules.SYMMETRIC: 5, rules.POSITIVE_DEFINITE: 6, rules.POSITIVE_SEMIDEFINITE: 7, rules.ZERO_WHEN: 8}
_C_MATRICES = {"": 0, "mass": 1, "linear_damping": 2}
#: The fields each kind's message fills, in the order the C code passes them.
_FIELDS = {rules.SYMMETRIC: ["values"], rules.POSITIVE_DEFINITE: ["smallest"],
           rules.POSITIVE_SEMIDEFINITE: ["smallest"], rules.ZERO_WHEN: ["names", "values"]}


def _c_format(message: str, expected: Sequence[str], conversions: Mapping[str, str] | None = None) -> str:
    """``message`` as a printf format ("{name}" -> "%s", or its ``conversions`` entry; "%" -> "%%"),
    whose fields must be ``expected``, in that order (the order the C code passes them)."""
    out, fields = [], []
    for literal, field, spec, conversion in string.Formatter().parse(message):
        out.append(literal.replace("%", "%%"))
        if field is not None:
            if spec or conversion:
                raise NativeBuildError(f"message {message!r}: {{{field}}} must be plain for the C plant")
            out.append((conversions or {}).get(field, "%s"))
            fields.append(field)
    if fields != list(expected):
        raise NativeBuildError(f"message {message!r} fills {fields}; the C plant fills {list(expected)}")
    return "".join(out)


def _rule_format(rule: rules.Rule) -> str:
    """The rule's message as a printf format of string arguments."""
    return _c_format(rule.message, _FIELDS.get(rule.kind, ["name", "value"]))


def rules_header(variables: Sequence[NativeVariable]) -> str:
    """``auv_plant_rules.h``: the rule tables of :mod:`auv_model.parameters` for ``auv_plant.c``,
    each parameter named by its value reference."""
    by_name = {v.name: v.value_reference for v in variables}
    initial_state = ETA0 + NU0
    groups = ((0, rules.VEHICLE_RULES, None), (1, rules.SETTING_RULES, None),
              (2, rules.INITIAL_STATE_RULES, initial_state))
    lines = [
        f"/* {RULES_HEADER_NAME}: generated by cosim/build/native_plant.py from the rule tables of",
        " * auv_model.parameters (VEHICLE_RULES, SETTING_RULES, INITIAL_STATE_RULES). Do not edit. */",
        "#ifndef AUV_PLANT_RULES_H",
        "#define AUV_PLANT_RULES_H",
        "",
        *[f"#define AUV_RULE_{kind.upper()} {code}" for kind, code in _C_KINDS.items()],
        *[f"#define AUV_MATRIX_{name.upper()} {code}" for name, code in _C_MATRICES.items() if name],
        f"#define AUV_MATRICES {len(_C_MATRICES)}",
        "#define AUV_RULE_GROUPS 3 /* the vehicle parameters, the settings, the initial state */",
        "",
        "/* A rule: a matrix rule of a group is checked once the group's values pass their rules, and",
        " * only while the rules before it on the same matrix hold. `refs` are Real value references;",
        " * `condition`, the Boolean one of a zero_when rule; `format` takes string arguments. */",
        "typedef struct {",
        "    int group, kind, matrix;",
        "    double tolerance;",
        "    int condition, n;",
        "    const int *refs;",
        "    const char *format;",
        "} AuvRule;",
        "",
    ]
    entries = []
    for group, table, index_names in groups:
        for rule in table:
            if rule.kind not in _C_KINDS:
                continue  # BOOLEAN: the C plant's Booleans are Booleans
            names = [index_names[int(n)] for n in rule.names] if index_names else list(rule.names)
            refs = [by_name[n] for n in names]
            array = f"AUV_RULE_REFS_{len(entries)}"
            numbers = [", ".join(map(str, refs[k:k + 16])) for k in range(0, len(refs), 16)] or ["-1"]
            lines.append(f"static const int {array}[] = {{{(',' + chr(10) + '    ').join(numbers)}}};")
            condition = by_name[rule.condition] if rule.condition else -1
            entries.append(f"    {{{group}, AUV_RULE_{rule.kind.upper()}, {_C_MATRICES[rule.matrix]}, "
                           f"{rule.tolerance!r}, {condition}, {len(refs)}, {array},\n"
                           f"     {_c_text(_rule_format(rule), '     ')}}},")
    substep_limit = _c_format(rules.SUBSTEP_LIMIT_MESSAGE, ("h", "n", "max_substep", "limit"), {"n": "%.0f"})
    lines += ["", "static const AuvRule AUV_RULES[] = {", *entries, "};",
              "#define AUV_N_RULES (sizeof AUV_RULES / sizeof AUV_RULES[0])", "",
              "/* auv_model.parameters.SUBSTEP_LIMIT_MESSAGE: h, n (a double), max_substep, limit */",
              "#define AUV_SUBSTEP_LIMIT_FORMAT \\", "    " + " \\\n".join(_c_text(substep_limit, "    ").split("\n")),
              "", "#endif /* AUV_PLANT_RULES_H */", ""]
    return "\n".join(lines)


# -- compiling and packing ------------------------------------------------------------------


def compiler_command(compiler: str | None = None) -> str:
    """The C compiler command: ``compiler`` if given, else ``$CC``, else ``gcc``."""
    return shlex.join(compilers.compiler_command(compiler))


def native_compiler_available(compiler: str | None = None) -> bool:
    """Whether the C compiler command (see :func:`compiler_command`) is on the PATH."""
    return compilers.compiler_available(compiler)


def _c_files(fmi_version: int) -> tuple[Path, ...]:
    return (*SOURCES, NATIVE / f"fmi{fmi_version}_functions.c")


def build_native_plant(out_dir: Path, compiler: str | None = None, *, fmi_version: int = 2,
                       start_values: Mapping[str, object] | None = None) -> Path:
    """Build ``out_dir/AUVPlantC.fmu`` for ``fmi_version`` 2 or 3 and return its path.

    ``start_values`` ({parameter: value}, e.g. ``{"m": 250.0}``) are other parameter defaults, as
    ``auv-cosim build --param plant.m=250`` gives them to the pythonfmu plant: checked the same way
    (an invalid one is a :class:`NativeBuildError` with the plant's message), they become the start
    values of the model description and of the compiled plant. ``compiler`` is the C compiler
    command (default ``$CC`` or ``gcc``). Raises :class:`NativeBuildError` if the compiler is
    missing or the compilation fails.
    """
    _check_version(fmi_version)
    variables = native_variables(fmi_version, start_values)
    try:
        binaries, suffix = compilers.fmi_platform(fmi_version)
        headers = compilers.fmi_headers()
    except compilers.CompilerError as exc:
        raise NativeBuildError(str(exc)) from None
    sources = _c_files(fmi_version)
    guid = _guid(variables, (*sources, *HEADERS))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_path = out_dir / f"{MODEL_IDENTIFIER}.fmu"

    with tempfile.TemporaryDirectory(prefix="auv_plant_c_") as tmp:
        work = Path(tmp)
        generated = [work / HEADER_NAME, work / RULES_HEADER_NAME]
        generated[0].write_text(variables_header(variables, guid), encoding="utf-8")
        generated[1].write_text(rules_header(variables), encoding="utf-8")
        try:
            library = compilers.compile_shared(
                MODEL_IDENTIFIER, sources, flags=COMPILE_FLAGS, include_dirs=[headers, work, NATIVE],
                libraries=["-lm"], depends=[*generated, *HEADERS, *(headers / h for h in FMI_HEADERS[fmi_version])],
                compiler=compiler,
            )
        except compilers.CompilerError as exc:
            raise NativeBuildError(str(exc)) from None
        with zipfile.ZipFile(fmu_path, "w", zipfile.ZIP_DEFLATED) as fmu:
            fmu.writestr("modelDescription.xml", model_description_xml(variables, guid, fmi_version))
            fmu.write(library, f"binaries/{binaries}/{MODEL_IDENTIFIER}{suffix}")
            for path in (*sources, *HEADERS, *generated):
                fmu.write(path, f"sources/{path.name}")
            if fmi_version == 3:
                fmu.writestr("sources/buildDescription.xml", _build_description(fmi_version))
    return fmu_path


def build_native_plant_set(folder: Path, fmi_versions: Iterable[int] = (2,), *, fmi3_folder: str = "fmi3",
                           compiler: str | None = None, start_values: Mapping[str, object] | None = None) -> Path:
    """The native plant of each of ``fmi_versions`` in the layout of a build folder: the FMI 2.0
    one in ``folder``, the FMI 3.0 one in ``folder/<fmi3_folder>``, with the parameter defaults
    ``start_values``. Returns the FMI 2.0 ``AUVPlantC.fmu`` (it is always built)."""
    folder = Path(folder)
    for fmi_version in sorted({2, *fmi_versions}):
        build_native_plant(folder if fmi_version == 2 else folder / fmi3_folder, compiler, fmi_version=fmi_version,
                           start_values=start_values)
    return folder / f"{MODEL_IDENTIFIER}.fmu"

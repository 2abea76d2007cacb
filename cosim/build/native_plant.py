"""Build ``AUVPlantC.fmu``: the plant of :mod:`auv_model` as a native C FMI 2.0 co-simulation FMU.

The FMU is a drop-in replacement for the pythonfmu plant ``AUVPlant``: the same variable
names, causalities, types, parameters and step semantics (docs/cosimulation.md), written in
C (``native/auv_plant.c``) so that it needs no Python at run time.

Nothing is typed twice: the variable list, units, descriptions and start values come from
:func:`auv_model.parameter_table`, :func:`auv_model.settings_table` and
:mod:`fmu_src.interface` (unit names in FMI syntax and their SI base units as in
:mod:`cosim.build.python_fmus`). From that one list this module writes ``modelDescription.xml`` and a
small C header (``auv_plant_variables.h``) with the value references and start values, then
compiles the source with the system C compiler (:mod:`cosim.build.compiler`) against the FMI 2.0
headers that fmpy ships.

>>> from pathlib import Path
>>> fmu = build_native_plant(Path("build"))     # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import re
import shlex
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from auv_model import parameter_table, settings_table
from auv_model.errors import AUVError
import fmu_src
from fmu_src.interface import ETA, ETA0, NU, NU0, TAU, UNITS, described

from . import compiler as compilers
from .python_fmus import base_unit_exponents
from .units import unit_name

__all__ = [
    "MODEL_IDENTIFIER",
    "NativeBuildError",
    "NativeVariable",
    "build_native_plant",
    "compiler_command",
    "model_description_xml",
    "native_compiler_available",
    "native_variables",
    "variables_header",
]

#: The FMU's model identifier (the shared library is ``binaries/<platform>/AUVPlantC.so``).
MODEL_IDENTIFIER = "AUVPlantC"

#: The hand-written C source of the plant.
SOURCE = Path(fmu_src.__file__).parent / "native" / "auv_plant.c"

#: The generated header with value references and start values, included by :data:`SOURCE`.
HEADER_NAME = "auv_plant_variables.h"

#: Flags of the shared library beside :data:`cosim.build.compiler.SHARED_FLAGS`.
#: ``-ffp-contract=off`` keeps a * b + c as two roundings, as in Python.
COMPILE_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-fvisibility=hidden", "-ffp-contract=off")

#: The FMI headers the source includes (their bytes enter the compile cache's digest).
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


class NativeBuildError(AUVError, RuntimeError):
    """The native plant FMU could not be built (no C compiler, a compile error, an unsupported platform)."""


@dataclass(frozen=True)
class NativeVariable:
    """One FMI variable of the native plant."""

    name: str
    value_reference: int
    type: str  # "Real" or "Boolean"
    causality: str  # "output", "input" or "parameter"
    variability: str  # "continuous" or "fixed"
    initial: str | None
    start: float | bool  # for outputs: the value before initialization (they are calculated from x0)
    unit: str  # as in the tables, e.g. "kg m2/s"; written in FMI syntax ("kg.m2/s")
    description: str


def native_variables() -> tuple[NativeVariable, ...]:
    """Every variable of ``AUVPlantC``, in value-reference order.

    Real value references are grouped so that the C code can classify them by range:
    the state outputs ``eta.*``, ``nu.*``, the inputs ``tau.*``, the vehicle parameters, the
    initial state ``eta0.*``, ``nu0.*`` and the Real plant settings; then the Boolean settings.
    """
    rows: list[tuple[str, str, str, str, str | None, float | bool, str, str]] = []
    for name in ETA + NU:
        rows.append((name, "Real", "output", "continuous", "calculated", 0.0, UNITS[name], described(name)))
    for name in TAU:
        rows.append((name, "Real", "input", "continuous", None, 0.0, UNITS[name], described(name)))
    for name, default, unit, description in parameter_table():
        rows.append((name, "Real", "parameter", "fixed", "exact", float(default), unit, _with_unit(description, unit)))
    for name in ETA0 + NU0:
        rows.append((name, "Real", "parameter", "fixed", "exact", 0.0, UNITS[name], described(name)))
    settings = settings_table()
    for name, default, unit, description in settings:
        if isinstance(default, float):
            rows.append((name, "Real", "parameter", "fixed", "exact", default, unit, _with_unit(description, unit)))
    for name, default, unit, description in settings:
        if isinstance(default, bool):
            rows.append((name, "Boolean", "parameter", "fixed", "exact", default, unit, _with_unit(description, unit)))
        elif not isinstance(default, float):
            raise NativeBuildError(
                f"plant setting {name} has a default of type {type(default).__name__}; "
                "the native plant supports float (Real) and bool (Boolean) settings only"
            )
    return tuple(NativeVariable(name, vr, *row) for vr, (name, *row) in enumerate(rows))


def _with_unit(description: str, unit: str) -> str:
    return f"{description} [{unit}]" if unit else description


# -- modelDescription.xml -------------------------------------------------------------------


def _guid(variables: Sequence[NativeVariable], source: str) -> str:
    """A GUID that changes whenever the interface or the C source changes (and only then)."""
    digest = hashlib.sha256((repr(variables) + source).encode("utf-8")).hexdigest()
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"auv-cosim:{MODEL_IDENTIFIER}:{digest}")) + "}"


def _start_text(value: float | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value))


def model_description_xml(variables: Sequence[NativeVariable], guid: str) -> bytes:
    """The FMI 2.0 ``modelDescription.xml`` of the native plant."""
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": MODEL_IDENTIFIER,
            "guid": guid,
            "description": "6-DOF underactuated AUV plant (Fossen 2011 model, Table 1 parameters), native C; "
            "fixed-step RK4 with tau held over each communication step",
            "generationTool": "auv-cosim cosim.build.native_plant",
            "variableNamingConvention": "structured",
            "numberOfEventIndicators": "0",
        },
    )
    co_simulation = ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": MODEL_IDENTIFIER,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        },
    )
    source_files = ET.SubElement(co_simulation, "SourceFiles")
    ET.SubElement(source_files, "File", {"name": SOURCE.name})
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
    for v in variables:
        attributes = {
            "name": v.name,
            "valueReference": str(v.value_reference),
            "description": v.description,
            "causality": v.causality,
            "variability": v.variability,
        }
        if v.initial is not None:
            attributes["initial"] = v.initial
        scalar = ET.SubElement(model_variables, "ScalarVariable", attributes)
        type_attributes = {}
        if v.type == "Real" and v.unit:
            type_attributes["unit"] = unit_name(v.unit)
        if v.initial != "calculated":
            type_attributes["start"] = _start_text(v.start)
        ET.SubElement(scalar, v.type, type_attributes)

    # Outputs at t_k are the state at t_k: they depend on no input. In
    # initialization mode each output is its initial-state parameter (eta.x = eta0.x, ...).
    index = {v.name: i for i, v in enumerate(variables, start=1)}
    initial_state = dict(zip(ETA + NU, ETA0 + NU0))
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    initial_unknowns = ET.SubElement(structure, "InitialUnknowns")
    for v in variables:
        if v.causality == "output":
            ET.SubElement(outputs, "Unknown", {"index": str(index[v.name]), "dependencies": ""})
            ET.SubElement(initial_unknowns, "Unknown",
                          {"index": str(index[v.name]), "dependencies": str(index[initial_state[v.name]])})
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


# -- the C header ---------------------------------------------------------------------------


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_identifier(name: str) -> str:
    return re.sub(r"[^0-9A-Za-z_]", "_", name)


def _first(variables: Iterable[NativeVariable], names: Sequence[str]) -> int:
    by_name = {v.name: v.value_reference for v in variables}
    refs = [by_name[n] for n in names]
    if refs != list(range(refs[0], refs[0] + len(refs))):
        raise NativeBuildError(f"value references of {names} are not contiguous")
    return refs[0]


def variables_header(variables: Sequence[NativeVariable], guid: str) -> str:
    """``auv_plant_variables.h``: value references, names and start values for ``auv_plant.c``."""
    reals = [v for v in variables if v.type == "Real"]
    booleans = [v for v in variables if v.type == "Boolean"]
    vehicle = [name for name, *_ in parameter_table()]
    if [v.value_reference for v in reals] != list(range(len(reals))):
        raise NativeBuildError("Real value references must be 0, 1, 2, ...")
    first_parameter = min(v.value_reference for v in reals if v.causality == "parameter")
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
        f"#define AUV_VR_TAU {_first(variables, TAU)} /* inputs tau.X, tau.M, tau.N */",
        f"#define AUV_N_TAU {len(TAU)}",
        f"#define AUV_VR_PARAMETER {first_parameter} /* every Real from here on is a fixed parameter */",
        f"#define AUV_VR_VEHICLE {_first(variables, vehicle)} /* the vehicle parameters, in table order */",
        f"#define AUV_N_VEHICLE {len(vehicle)}",
        f"#define AUV_VR_STATE0 {_first(variables, ETA0 + NU0)} /* eta0.x ... nu0.r: the initial state */",
        f"#define AUV_N_REAL {len(reals)}",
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


# -- compiling and packing ------------------------------------------------------------------


def compiler_command(compiler: str | None = None) -> str:
    """The C compiler command: ``compiler`` if given, else ``$CC``, else ``gcc``."""
    return shlex.join(compilers.compiler_command(compiler))


def native_compiler_available(compiler: str | None = None) -> bool:
    """Whether the C compiler command (see :func:`compiler_command`) is on the PATH."""
    return compilers.compiler_available(compiler)


def build_native_plant(out_dir: Path, compiler: str | None = None) -> Path:
    """Build ``out_dir/AUVPlantC.fmu`` and return its path.

    ``compiler`` is the C compiler command (default ``$CC`` or ``gcc``). Raises
    :class:`NativeBuildError` if the compiler is missing or the compilation fails.
    """
    try:
        binaries, suffix = compilers.fmi_platform()
        headers = compilers.fmi_headers()
    except compilers.CompilerError as exc:
        raise NativeBuildError(str(exc)) from None
    source = SOURCE.read_text(encoding="utf-8")
    variables = native_variables()
    guid = _guid(variables, source)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu_path = out_dir / f"{MODEL_IDENTIFIER}.fmu"

    with tempfile.TemporaryDirectory(prefix="auv_plant_c_") as tmp:
        work = Path(tmp)
        header = work / HEADER_NAME
        header.write_text(variables_header(variables, guid), encoding="utf-8")
        try:
            library = compilers.compile_shared(
                MODEL_IDENTIFIER, [SOURCE], flags=COMPILE_FLAGS, include_dirs=[headers, work],
                libraries=["-lm"], depends=[header, *(headers / h for h in FMI2_HEADERS)], compiler=compiler,
            )
        except compilers.CompilerError as exc:
            raise NativeBuildError(str(exc)) from None
        with zipfile.ZipFile(fmu_path, "w", zipfile.ZIP_DEFLATED) as fmu:
            fmu.writestr("modelDescription.xml", model_description_xml(variables, guid))
            fmu.write(library, f"binaries/{binaries}/{MODEL_IDENTIFIER}{suffix}")
            fmu.write(SOURCE, f"sources/{SOURCE.name}")
            fmu.write(header, f"sources/{HEADER_NAME}")
    return fmu_path

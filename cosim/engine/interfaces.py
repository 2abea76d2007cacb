"""What a system sees of one FMU: its variables, their kinds and units, and its output dependencies.

An :class:`FMUInterface` is read once per FMU file (:func:`read_interface`) and carried by the
:class:`~cosim.engine.system.System` (:meth:`~cosim.engine.system.System.with_interfaces`);
the pre-flight check, the master, the recording plan, the SSP writer and ``--param`` all take
it from there. Output dependencies come from ``<ModelStructure>``: fmpy gives ``[]`` for
``dependencies=""`` (depends on no input) and ``None`` for a missing attribute, which FMI
defines as "depends on every input"; an output missing from the model structure is treated
the same way.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import read_model_description
from fmpy.model_description import ModelDescription, ModelVariable

from cosim.archives import ArchiveError, check_fmu

__all__ = ["FMUInterface", "REAL_TYPES", "SUPPORTED_FMI_VERSIONS", "output_dependencies", "read_interface",
           "unsupported_fmi_version", "value_kind", "variable_unit"]

#: The major FMI versions the engine reads and runs.
SUPPORTED_FMI_VERSIONS = ("2", "3")


def unsupported_fmi_version(version: str | None) -> str | None:
    """Why an FMU of ``fmiVersion`` ``version`` cannot be read or run here, or None."""
    if version is not None and version.split(".")[0] in SUPPORTED_FMI_VERSIONS:
        return None
    if version is None:
        return "no fmiVersion in modelDescription.xml (FMI 2.0 and 3.0 FMUs are supported)"
    return f"FMI {version} FMUs are not supported (FMI 2.0 and 3.0 are)"


#: The variable types the master exchanges and records (float64 in both FMI versions).
REAL_TYPES = ("Real", "Float64")

#: FMI 2.0 and 3.0 variable types -> the kind that decides whether two ports can be connected.
_VALUE_KINDS = {
    "Real": "Real", "Float32": "Real", "Float64": "Real",
    "Integer": "Integer", "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer",
    "UInt16": "Integer", "Int32": "Integer", "UInt32": "Integer", "Int64": "Integer",
    "UInt64": "Integer",
    "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration",
    "Binary": "Binary", "Clock": "Clock",
}


def value_kind(variable: ModelVariable) -> str:
    """``Real``, ``Integer``, ``Boolean``, ``String``, ``Enumeration``, ``Binary`` or ``Clock``."""
    return _VALUE_KINDS.get(variable.type, variable.type)


def variable_unit(variable: ModelVariable) -> str | None:
    """The variable's unit, from its own ``unit`` or its declared type's; ``None`` if none."""
    if variable.unit:
        return variable.unit
    declared = variable.declaredType
    return declared.unit if declared is not None and declared.unit else None


def _key(variable: ModelVariable) -> tuple[str, int]:
    # Aliases share a value reference (per type in FMI 2.0, globally in FMI 3.0).
    return variable.type, variable.valueReference


def output_dependencies(model_description: ModelDescription) -> dict[str, frozenset[str]]:
    """Output name -> names of the inputs it depends on directly (feedthrough); non-input
    dependencies (states) are dropped."""
    variables = model_description.modelVariables
    inputs = [v for v in variables if v.causality == "input"]
    declared = {_key(u.variable): u.dependencies for u in model_description.outputs}
    result = {}
    for output in (v for v in variables if v.causality == "output"):
        dependencies = declared.get(_key(output))
        if dependencies is None:
            result[output.name] = frozenset(v.name for v in inputs)
        else:
            keys = {_key(d) for d in dependencies}
            result[output.name] = frozenset(v.name for v in inputs if _key(v) in keys)
    return result


@dataclass(frozen=True)
class FMUInterface:
    """One FMU's variables by name and its output dependencies; ``label`` names it in messages."""

    label: str
    model_description: ModelDescription
    variables: Mapping[str, ModelVariable]
    dependencies: Mapping[str, frozenset[str]]
    undeclared: frozenset[str]
    """Outputs whose dependencies are not declared (assumed to depend on every input)."""
    #: {variable: its :func:`value_kind`} and {variable: its :func:`variable_unit`}
    kinds: Mapping[str, str] = field(init=False, repr=False, compare=False)
    units: Mapping[str, str | None] = field(init=False, repr=False, compare=False)
    #: The inputs' names, in model-description order.
    inputs: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kinds", {n: value_kind(v) for n, v in self.variables.items()})
        object.__setattr__(self, "units", {n: variable_unit(v) for n, v in self.variables.items()})
        object.__setattr__(self, "inputs", tuple(n for n, v in self.variables.items() if v.causality == "input"))

    @classmethod
    def of(cls, model_description: ModelDescription, label: str) -> FMUInterface:
        declared = {_key(u.variable) for u in model_description.outputs
                    if u.dependencies is not None}
        variables = {v.name: v for v in model_description.modelVariables}
        undeclared = frozenset(v.name for v in variables.values()
                               if v.causality == "output" and _key(v) not in declared)
        return cls(label, model_description, variables,
                   output_dependencies(model_description), undeclared)

    def names(self, causality: str) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == causality]

    @property
    def real_outputs(self) -> tuple[ModelVariable, ...]:
        """The Real outputs in model-description order: what the master exchanges and records."""
        return tuple(v for v in self.variables.values() if v.causality == "output" and v.type in REAL_TYPES)

    @property
    def start_values(self) -> dict[str, object]:
        """{variable: start value} of every variable that has one."""
        return {name: v.start for name, v in self.variables.items() if v.start is not None}

    def suggest(self, name: str) -> str:
        close = difflib.get_close_matches(name, list(self.variables), n=3)
        return f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""


def read_interface(path: Path, label: str) -> tuple[FMUInterface | None, str | None]:
    """The interface of the FMU at ``path``, or None and what went wrong.

    The archive and its XML are checked first (:func:`cosim.archives.check_fmu`); schema and
    rule validation is ``fmpy.validation.validate_fmu``'s job (the pre-flight check's option).
    """
    try:
        version = check_fmu(path)
    except ArchiveError as error:
        return None, str(error).removeprefix(f"{path}: ")
    unsupported = unsupported_fmi_version(version)
    if unsupported is not None:
        return None, unsupported
    try:
        return FMUInterface.of(read_model_description(str(path), validate=False), label), None
    except Exception as error:  # fmpy raises bare Exception, zipfile and lxml errors alike
        return None, f"cannot read modelDescription.xml: {error}"

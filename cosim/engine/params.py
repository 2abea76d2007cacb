"""``--param component.variable=value`` and ``--replace component=FILE.fmu`` arguments."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

from cosim.engine.system import ParameterValue, System
from cosim.errors import CosimError




class ParameterArgumentError(CosimError, ValueError):
    """A ``--param`` or ``--replace`` argument is malformed, unknown or of the wrong type."""


def split_assignments(arguments: Iterable[str], option: str = "--param") -> dict[str, str]:
    """["plant.m=200", ...] -> {"plant.m": "200"}; the last of repeated names wins."""
    out: dict[str, str] = {}
    for arg in arguments:
        name, eq, value = arg.partition("=")
        name, value = name.strip(), value.strip()
        if not eq or not name or not value:
            raise ParameterArgumentError(f"{option} {arg!r}: expected NAME=VALUE")
        out[name] = value
    return out


def parse_value(name: str, text: str, kind: str) -> ParameterValue:
    """Convert the text of a value to the FMI type ``kind`` (Real, Integer, Boolean, String)."""
    if kind == "Boolean":
        low = text.lower()
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
        raise ParameterArgumentError(f"--param {name}={text}: expected a Boolean (true or false)")
    if kind in ("Integer", "Enumeration"):
        try:
            return int(text)
        except ValueError:
            raise ParameterArgumentError(f"--param {name}={text}: expected an integer") from None
    if kind == "String":
        return text
    try:
        value = float(text)
    except ValueError:
        raise ParameterArgumentError(f"--param {name}={text}: expected a number") from None
    if not math.isfinite(value):
        raise ParameterArgumentError(f"--param {name}={text}: expected a finite number")
    return value


def typed_parameters(raw: Mapping[str, str], kinds: Mapping[str, Mapping[str, str]]) -> dict[str, ParameterValue]:
    """Check every ``component.variable`` name against ``kinds`` ({component: {variable: type}})
    and convert its value; all unknown names are reported at once with the valid ones."""
    problems: list[str] = []
    out: dict[str, ParameterValue] = {}
    for key, text in raw.items():
        component, dot, variable = key.partition(".")
        if not dot or component not in kinds:
            problems.append(
                f"--param {key}: unknown component {component!r}; components are {', '.join(sorted(kinds))}"
            )
            continue
        if variable not in kinds[component]:
            valid = ", ".join(f"{component}.{v}" for v in kinds[component])
            problems.append(f"--param {key}: unknown parameter {variable!r} of {component!r}; valid names: {valid}")
            continue
        try:
            out[key] = parse_value(key, text, kinds[component][variable])
        except ParameterArgumentError as exc:
            problems.append(str(exc))
    if problems:
        raise ParameterArgumentError("\n".join(problems))
    return out


def kind_of_default(value: object) -> str:
    return "Boolean" if isinstance(value, bool) else "String" if isinstance(value, str) else "Real"


def parameter_kinds_of_tables(tables: Mapping[str, Sequence[tuple[str, object, str, str]]]) -> dict[str, dict[str, str]]:
    return {comp: {name: kind_of_default(default) for name, default, _, _ in rows} for comp, rows in tables.items()}


def settable_parameter_kinds(system: System) -> dict[str, dict[str, str]]:
    """{component: {variable: FMI type}} of what ``--param`` may set in ``system``: parameters
    and unconnected inputs, from the interfaces the system carries (loaded if it does not)."""
    system = system.with_interfaces()
    connected = {(c.end_component, c.end_variable) for c in system.connections}
    return {
        name: {v.name: v.type for v in interface.model_description.modelVariables
               if v.causality == "parameter" or (v.causality == "input" and (name, v.name) not in connected)}
        for name, interface in system.interfaces.items()
    }

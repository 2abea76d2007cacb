"""Parameter tables: frozen dataclasses whose fields carry their FMU name, unit and description.

A field's FMU variable name is ``metadata["name"]`` when given (``K.x``), else the field
name. :func:`table` lists (FMU name, default, unit, description) for adapters and writers;
:func:`from_values` builds the dataclass from FMU-named values.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

from .errors import ParameterError

T = TypeVar("T")


def parameter_field(default: Any, unit: str, description: str, name: str | None = None) -> Any:
    """A dataclass field of a parameter table: its default, unit, description and, when it differs
    from the field name, its FMU variable name (``K.x``)."""
    metadata = {"unit": unit, "description": description}
    if name:
        metadata["name"] = name
    return dataclasses.field(default=default, metadata=metadata)


def parameter(default: Any, unit: str, description: str, name: str | None = None) -> Any:
    """A dataclass field of a parameter table: its default, SI unit, description and, where it
    differs from the field's name, its FMU name."""
    metadata = {"unit": unit, "description": description}
    if name:
        metadata["name"] = name
    return dataclasses.field(default=default, metadata=metadata)


def fmu_name(f: dataclasses.Field) -> str:
    return f.metadata.get("name", f.name)


def table(cls: type) -> tuple[tuple[str, Any, str, str], ...]:
    """(FMU name, default, unit, description) of every field of the parameter dataclass ``cls``."""
    return tuple(
        (fmu_name(f), f.default, f.metadata.get("unit", ""), f.metadata.get("description", ""))
        for f in dataclasses.fields(cls)
    )


def names(cls: type) -> tuple[str, ...]:
    return tuple(fmu_name(f) for f in dataclasses.fields(cls))


def from_values(cls: type[T], values: Mapping[str, Any], base: T | None = None) -> T:
    """An instance of ``cls`` from FMU-named ``values``; fields not given keep ``base``'s (or the default)."""
    by_name = {fmu_name(f): f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ParameterError(f"unknown {cls.__name__} parameter(s) {unknown}; valid names: {sorted(by_name)}")
    changes = {by_name[k]: v for k, v in values.items()}
    if base is None:
        return cls(**changes)
    return dataclasses.replace(base, **changes)

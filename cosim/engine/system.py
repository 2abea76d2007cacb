"""The typed system model: components (FMU instances), connections and parameter bindings.

A :class:`System` says *what* is wired to what; the FMUs' interfaces
(:mod:`cosim.engine.interfaces`, loaded once by :meth:`System.with_interfaces`) say what each
port is (type, causality, unit). :mod:`cosim.ssp.archive` reads and writes it as SSP,
:mod:`cosim.engine.preflight` checks it against the FMUs.

Names: a component name never contains a dot, so ``component.variable`` is unambiguous when
split at the first dot although FMI structured variable names contain dots
(``plant.eta0.x`` is variable ``eta0.x`` of component ``plant``).

Equality describes the wiring, not where the FMU files happen to lie: two components are equal
when they have the same name, parameters and FMU *file name*; ``System.base_dir`` is not
compared. A system written to an ``.ssp`` and read back (its FMUs now extracted elsewhere)
therefore equals the original.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from os import PathLike
from pathlib import Path
from types import MappingProxyType

from auv_model import timegrid
from fmpy.model_description import ModelDescription

from cosim.engine.interfaces import FMUInterface, read_interface
from cosim.errors import SystemCheckError

ParameterValue = float | int | bool | str


def split_name(dotted: str) -> tuple[str, str]:
    """``"plant.eta0.x"`` -> ``("plant", "eta0.x")``: split at the first dot."""
    component, dot, variable = dotted.partition(".")
    if not dot or not component or not variable:
        raise ValueError(f"expected 'component.variable', got {dotted!r}")
    return component, variable


def _parameter_value(name: str, value: object) -> ParameterValue:
    """Normalise numpy scalars and friends to the four FMI scalar kinds."""
    if isinstance(value, (bool, str)):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    raise TypeError(f"parameter {name!r}: expected a float, int, bool or str value, "
                    f"got {type(value).__name__} {value!r}")


@dataclass(frozen=True, eq=False)
class Component:
    """One FMU instance.

    ``source`` is the FMU file, absolute or relative to the system's ``base_dir``;
    ``parameters`` maps FMU variable names to the values bound to them.
    """

    name: str
    source: Path
    parameters: Mapping[str, ParameterValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or "." in self.name:
            raise ValueError(f"component name must be non-empty and contain no dot, "
                             f"got {self.name!r}")
        object.__setattr__(self, "source", Path(self.source))
        values = {str(k): _parameter_value(f"{self.name}.{k}", v)
                  for k, v in self.parameters.items()}
        object.__setattr__(self, "parameters", MappingProxyType(values))

    @property
    def fmu_name(self) -> str:
        """File name of the FMU, e.g. ``AUVPlant.fmu``."""
        return self.source.name

    def with_parameters(self, values: Mapping[str, ParameterValue]) -> Component:
        """A copy with ``values`` (variable name -> value) bound on top of the current ones."""
        return replace(self, parameters={**self.parameters, **values})

    def _identity(self) -> tuple[object, ...]:
        parameters = tuple(sorted(self.parameters.items(), key=lambda item: item[0]))
        return self.name, self.fmu_name, parameters

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Component):
            return NotImplemented
        return self._identity() == other._identity()

    def __hash__(self) -> int:
        return hash(self._identity())


@dataclass(frozen=True)
class Connection:
    """An output of one component driving an input of another."""

    start_component: str
    start_variable: str
    end_component: str
    end_variable: str
    #: ``component.variable`` of the start and of the end
    start: str = field(init=False, compare=False, repr=False)
    end: str = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", f"{self.start_component}.{self.start_variable}")
        object.__setattr__(self, "end", f"{self.end_component}.{self.end_variable}")

    @classmethod
    def between(cls, start: str, end: str) -> Connection:
        """``Connection.between("plant.eta.x", "controller.eta.x")``."""
        return cls(*split_name(start), *split_name(end))

    def __str__(self) -> str:
        return f"{self.start} -> {self.end}"


@dataclass(frozen=True)
class System:
    """A connected set of components, with the default experiment's time span."""

    name: str
    components: tuple[Component, ...]
    connections: tuple[Connection, ...] = ()
    start_time: float = 0.0
    stop_time: float | None = None
    base_dir: Path | None = field(default=None, compare=False)
    #: The communication step (s) the system proposes for running it (None: none). Like
    #: ``base_dir`` it says how to run the system, not what it is, and equality ignores it.
    step: float | None = field(default=None, compare=False)
    #: The components' interfaces once loaded, by component name (:meth:`with_interfaces`):
    #: pre-flight, the master and the ``--param`` check take them from here, so no model
    #: description is read twice.
    interfaces: Mapping[str, FMUInterface] = field(default_factory=dict, compare=False, repr=False)
    #: The components' names, in order.
    component_names: tuple[str, ...] = field(init=False, compare=False, repr=False)
    #: {component: the absolute path of its FMU} (:meth:`source_path`), resolved when the system is made.
    sources: Mapping[str, Path] = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "interfaces", MappingProxyType(dict(self.interfaces)))
        object.__setattr__(self, "components", tuple(self.components))
        object.__setattr__(self, "component_names", tuple(c.name for c in self.components))
        object.__setattr__(self, "connections", tuple(self.connections))
        object.__setattr__(self, "start_time", float(self.start_time))
        if self.stop_time is not None:
            object.__setattr__(self, "stop_time", float(self.stop_time))
        if self.base_dir is not None:
            object.__setattr__(self, "base_dir", Path(self.base_dir))
        problems = _duplicate_names(c.name for c in self.components)
        if self.stop_time is not None and self.stop_time < self.start_time:
            problems.append(f"stop time {self.stop_time} is before start time {self.start_time}")
        if self.step is not None:
            try:
                object.__setattr__(self, "step", timegrid.seconds(self.step, "the default step"))
            except ValueError as error:
                problems.append(str(error))
        if problems:
            raise SystemCheckError(problems, self.name)
        base = self.base_dir or Path.cwd()
        object.__setattr__(self, "sources", MappingProxyType(
            {c.name: c.source if c.source.is_absolute() else (base / c.source).resolve() for c in self.components}))

    def component(self, name: str) -> Component:
        """The component called ``name``; an unknown name is an error listing the valid ones."""
        for component in self.components:
            if component.name == name:
                return component
        raise SystemCheckError([self._unknown_component(name)], self.name)

    def source_path(self, name: str) -> Path:
        """Absolute path of the FMU of component ``name`` (relative sources are taken relative to
        ``base_dir``, or to the current directory when the system was made)."""
        try:
            return self.sources[name]
        except KeyError:
            raise SystemCheckError([self._unknown_component(name)], self.name) from None

    def replace_component(self, name: str, source: str | PathLike[str]) -> System:
        """A copy in which component ``name`` is another FMU with the same interface.

        The component keeps its name, parameters and connections. A relative ``source`` is
        taken relative to the current directory, as a path typed on a command line is.
        """
        old = self.component(name)
        new = replace(old, source=Path(source).resolve())
        return replace(self, components=tuple(new if c is old else c for c in self.components),
                       interfaces={k: v for k, v in self.interfaces.items() if k != name})

    def with_parameters(self, values: Mapping[str, ParameterValue]) -> System:
        """A copy with ``{"plant.eta0.x": 1.0, ...}`` bound on top of the current bindings.

        Every malformed key and unknown component is reported at once; whether the variable
        exists in the FMU is for :func:`cosim.engine.preflight.check_system` to say.
        """
        by_component: dict[str, dict[str, ParameterValue]] = {}
        problems = []
        for key, value in values.items():
            try:
                component, variable = split_name(key)
            except ValueError as error:
                problems.append(f"parameter {error}")
                continue
            if component not in self.component_names:
                problems.append(f"parameter {key!r}: {self._unknown_component(component)}")
                continue
            by_component.setdefault(component, {})[variable] = value
        if problems:
            raise SystemCheckError(problems, self.name)
        components = tuple(c.with_parameters(by_component[c.name]) if c.name in by_component else c
                           for c in self.components)
        return replace(self, components=components)

    def load_interfaces(self, model_descriptions: Mapping[str, ModelDescription] | None = None,
                        ) -> tuple[dict[str, FMUInterface], list[str]]:
        """The interface of every component whose model description can be had, and the problems.

        ``model_descriptions`` (component name -> model description) takes precedence over the
        interfaces the system carries, and both over the component's FMU file, which is read
        only for the components neither covers (once per file).
        """
        given = model_descriptions or {}
        interfaces: dict[str, FMUInterface] = {}
        problems: list[str] = []
        read: dict[Path, tuple[FMUInterface | None, str | None]] = {}
        for component in self.components:
            label = component.fmu_name
            if component.name in given:
                interfaces[component.name] = FMUInterface.of(given[component.name], label)
            elif component.name in self.interfaces:
                interfaces[component.name] = self.interfaces[component.name]
            elif not (path := self.sources[component.name]).is_file():
                problems.append(f"component '{component.name}': FMU not found: {path}")
            else:
                if path not in read:
                    read[path] = read_interface(path, label)
                interface, problem = read[path]
                if interface is None:
                    problems.append(f"component '{component.name}' ({label}): {problem}")
                else:
                    interfaces[component.name] = interface
        return interfaces, problems

    def with_interfaces(self, model_descriptions: Mapping[str, ModelDescription] | None = None) -> System:
        """This system carrying the interface of every component whose model description can be
        had (:meth:`load_interfaces`); what cannot be loaded the pre-flight check reports."""
        interfaces, _ = self.load_interfaces(model_descriptions)
        if interfaces == dict(self.interfaces):
            return self
        return replace(self, interfaces=interfaces)

    def parameters(self) -> dict[str, ParameterValue]:
        """Every binding as ``{"component.variable": value}``."""
        return {f"{c.name}.{k}": v for c in self.components for k, v in c.parameters.items()}

    def _unknown_component(self, name: str) -> str:
        return f"unknown component {name!r} (components: {', '.join(self.component_names)})"


def _duplicate_names(names: Iterable[str]) -> list[str]:
    seen: set[str] = set()
    problems = []
    for name in names:
        if name in seen:
            problems.append(f"component name {name!r} is used more than once")
        seen.add(name)
    return problems

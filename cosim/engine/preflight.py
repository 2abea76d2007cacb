"""Pre-flight check of a :class:`~cosim.engine.system.System` against its FMUs, and its execution order.

:func:`check` collects every problem instead of stopping at the first (unknown components and
variables, causality, type and unit mismatches, inputs driven twice or left without a value,
algebraic loops, FMU validation problems, pythonfmu module collisions) and gives the order in
which a Gauss-Seidel master propagates outputs to inputs within a communication point.

Only the inputs a connection drives count as dependencies (:func:`effective_dependencies`: an
unconnected input keeps its start value, so an output depending on it alone is final from the
step on). A component's *early* inputs are those some output of it depends on: the master sets
them before it reads the component's outputs, and its other (*late*) inputs after every output
of the point is read. Component A goes before component B when an output of A that depends on a
connected input of A drives an early input of B. An output that depends on no connected input
(the plant's state) imposes no order, and neither does a late input (the plant's tau, which no
output of the plant depends on: so a plant whose nu_r depends on the current input goes before
a controller that reads nu_r and drives tau). Among the components free to go next, one that the
rule counting late inputs too would also let go comes first (A before B whenever an output of A
that depends on a connected input drives B), so that the order is the one that rule gives
wherever it finds one; then the one with the fewest unprocessed upstream components, then
declaration order (reference -> controller -> plant for the AUV loop).
"""

from __future__ import annotations

import hashlib
import math
import re
import zipfile
import zlib
from collections import Counter, deque
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import fmpy
from fmpy import read_model_description
from fmpy.model_description import ModelDescription, ModelVariable, ValidationError

from cosim.build.units import SIUnit, si_unit

from cosim.archives import ArchiveError, check_fmu
from cosim.engine.fmi import INTERFACE_NAMES, MODEL_EXCHANGE, instance_for, offered_interfaces
from cosim.engine.interfaces import FMUInterface, unsupported_fmi_version, value_kind
from cosim.engine.model_exchange import model_exchange_instance
from cosim.errors import FMUError
from cosim.engine.system import Component, Connection, ParameterValue, System
from cosim.errors import SystemCheckError

__all__ = ["STRUCTURED_NAME", "SIUnit", "SystemCheck", "assert_valid", "check", "check_system",
           "effective_dependencies", "execution_order", "fmu_file_problems", "initialization_problems",
           "pythonfmu_modules", "runnable_problems", "si_unit", "strongly_connected", "units_compatible",
           "variable_name_problems"]

#: Causalities a parameter binding may target (FMI 3.0 adds structural parameters).
_BINDABLE_CAUSALITIES = ("parameter", "structuralParameter", "input")


# ----------------------------------------------------------------------------- units


def units_compatible(a: str, b: str) -> bool:
    """Same unit string, or the same SI base units with the same factor."""
    if a == b:
        return True
    si_a, si_b = si_unit(a), si_unit(b)
    return (si_a is not None and si_b is not None and si_a.exponents == si_b.exponents
            and math.isclose(si_a.factor, si_b.factor, rel_tol=1e-12))


# ----------------------------------------------------------------------------- wiring checks


def _describe(variable: ModelVariable) -> str:
    if variable.variability == "constant":
        return "a constant"
    return {"output": "an output", "input": "an input", "parameter": "a parameter",
            "calculatedParameter": "a calculated parameter", "local": "a local variable",
            "independent": "the independent variable",
            "structuralParameter": "a structural parameter"}.get(
                variable.causality, f"of causality '{variable.causality}'")


def _endpoint(system: System, interfaces: Mapping[str, FMUInterface], connection: Connection | None,
              component: str, variable: str) -> tuple[ModelVariable | None, list[str]]:
    """Look up ``component.variable`` (an end of ``connection``); a problem if either is unknown."""
    if component not in system.component_names:
        names = ", ".join(system.component_names)
        return None, [f"connection {connection}: unknown component '{component}' (components: {names})"]
    interface = interfaces.get(component)
    if interface is None:  # its FMU could not be read: reported already
        return None, []
    found = interface.variables.get(variable)
    if found is None:
        return None, [f"connection {connection}: component '{component}' ({interface.label}) has no "
                      f"variable '{variable}'{interface.suggest(variable)}"]
    return found, []


def _check_connection(connection: Connection, start: ModelVariable, end: ModelVariable,
                      interfaces: Mapping[str, FMUInterface]) -> list[str]:
    source, sink = interfaces[connection.start_component], interfaces[connection.end_component]
    problems = []
    if start.causality != "output":
        problems.append(f"the start must be an output, but {connection.start} is {_describe(start)}")
    if end.causality != "input":
        problems.append(f"the end must be an input, but {connection.end} is {_describe(end)}")
    if source.kinds[start.name] != sink.kinds[end.name]:
        problems.append(f"type mismatch: {connection.start} is {start.type}, {connection.end} is {end.type}")
    start_unit, end_unit = source.units[start.name], sink.units[end.name]
    if start_unit and end_unit and not units_compatible(start_unit, end_unit):
        problems.append(f"unit mismatch: {connection.start} is in '{start_unit}', {connection.end} in '{end_unit}'")
    return [f"connection {connection}: {problem}" for problem in problems]


def _valid_connections(system: System, interfaces: Mapping[str, FMUInterface],
                       ) -> Iterator[tuple[Connection, ModelVariable, ModelVariable]]:
    for connection in system.connections:
        start, _ = _endpoint(system, interfaces, None, connection.start_component, connection.start_variable)
        end, _ = _endpoint(system, interfaces, None, connection.end_component, connection.end_variable)
        if start is not None and end is not None:
            yield connection, start, end


def _check_connections(system: System, interfaces: Mapping[str, FMUInterface]) -> list[str]:
    problems = []
    for connection in system.connections:
        start, found_start = _endpoint(system, interfaces, connection, connection.start_component,
                                       connection.start_variable)
        end, found_end = _endpoint(system, interfaces, connection, connection.end_component,
                                   connection.end_variable)
        problems += found_start + found_end
        if start is not None and end is not None:
            problems += _check_connection(connection, start, end, interfaces)
    return problems


def _drivers(system: System) -> dict[str, list[str]]:
    """Input ``component.variable`` -> the outputs connected to it."""
    drivers: dict[str, list[str]] = {}
    for connection in system.connections:
        drivers.setdefault(connection.end, []).append(connection.start)
    return drivers


#: Names a message lists at most (a system of 10^5 repeated connections makes no 1-MB line).
_LISTED = 10


def _listed(names: Iterable[str]) -> str:
    """``names`` for a message: each once with how often it comes, at most :data:`_LISTED` of them."""
    counts = Counter(names)
    shown = [name if n == 1 else f"{name} ({n} times)" for name, n in list(counts.items())[:_LISTED]]
    more = len(counts) - len(shown)
    return ", ".join(shown) + (f" and {more} more" if more else "")


def _check_drivers(system: System) -> list[str]:
    return [f"input {end} is driven {len(starts)} times: by {_listed(starts)}"
            for end, starts in _drivers(system).items() if len(starts) > 1]


def _value_fits(kind: str, value: ParameterValue) -> bool:
    if isinstance(value, bool):
        return kind == "Boolean"
    if isinstance(value, int):
        return kind in ("Real", "Integer", "Enumeration")
    if isinstance(value, float):
        return kind == "Real"
    return kind == "String"


def _check_binding(component: Component, name: str, value: ParameterValue, variable: ModelVariable,
                   kind: str, drivers: Mapping[str, list[str]]) -> list[str]:
    dotted = f"{component.name}.{name}"
    subject = f"parameter binding {dotted} = {value!r}"
    problems = []
    if variable.causality not in _BINDABLE_CAUSALITIES or variable.variability == "constant":
        problems.append(f"{subject}: expected a parameter or an input, but {dotted} "
                        f"is {_describe(variable)}")
    elif dotted in drivers:
        problems.append(f"{subject}: has no effect, the input is driven by "
                        f"{_listed(drivers[dotted])}")
    if not _value_fits(kind, value):
        article = "an" if variable.type[0] in "AEIOU" else "a"
        problems.append(f"{subject}: expected {article} {variable.type} value, "
                        f"got {type(value).__name__}")
    elif isinstance(value, float) and not math.isfinite(value):
        problems.append(f"{subject}: expected a finite number")
    return problems


def _check_bindings(system: System, interfaces: Mapping[str, FMUInterface]) -> list[str]:
    drivers = _drivers(system)
    problems = []
    for component in system.components:
        interface = interfaces.get(component.name)
        if interface is None:
            continue
        for name, value in component.parameters.items():
            variable = interface.variables.get(name)
            if variable is None:
                problems.append(f"parameter binding {component.name}.{name} = {value!r}: "
                                f"component '{component.name}' ({interface.label}) has no "
                                f"variable '{name}'{interface.suggest(name)}")
            else:
                problems += _check_binding(component, name, value, variable, interface.kinds[name], drivers)
    return problems


def _check_unset_inputs(system: System, interfaces: Mapping[str, FMUInterface]) -> list[str]:
    driven = set(_drivers(system))
    problems = []
    for component in system.components:
        interface = interfaces.get(component.name)
        if interface is None:
            continue
        for name in interface.inputs:
            dotted = f"{component.name}.{name}"
            if (dotted not in driven and name not in component.parameters
                    and interface.variables[name].start is None):
                problems.append(f"input {dotted} ({interface.label}) is not connected, not "
                                f"bound and has no start value")
    return problems


# ----------------------------------------------------------------------------- data flow

Node = tuple[str, str]
"""A port of the data-flow graph: (component, variable)."""


def _dataflow_graph(system: System, interfaces: Mapping[str, FMUInterface],
                    ) -> dict[Node, list[Node]]:
    """Connections (output -> input) plus each FMU's feedthrough (input -> output)."""
    graph: dict[Node, list[Node]] = {}
    for connection, start, end in _valid_connections(system, interfaces):
        if start.causality == "output" and end.causality == "input":
            graph.setdefault((connection.start_component, connection.start_variable),
                             []).append((connection.end_component, connection.end_variable))
    for component in system.component_names:
        interface = interfaces.get(component)
        if interface is None:
            continue
        for name in interface.inputs:
            outputs = [o for o, inputs in interface.dependencies.items() if name in inputs]
            if outputs:
                graph.setdefault((component, name), []).extend((component, o) for o in outputs)
    return graph


def strongly_connected(graph: Mapping[Node, list[Node]]) -> list[list[Node]]:
    """Tarjan's algorithm, iterative; components in discovery order."""
    index: dict[Node, int] = {}
    low: dict[Node, int] = {}
    stack: list[Node] = []
    on_stack: set[Node] = set()
    result: list[list[Node]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(graph.get(root, ())))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            advanced = False
            for successor in successors:
                if successor not in index:
                    index[successor] = low[successor] = len(index)
                    stack.append(successor)
                    on_stack.add(successor)
                    work.append((successor, iter(graph.get(successor, ()))))
                    advanced = True
                    break
                if successor in on_stack:
                    low[node] = min(low[node], index[successor])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                members = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    members.append(member)
                    if member == node:
                        break
                result.append(members[::-1])
    return result


def _shortest_cycle(graph: Mapping[Node, list[Node]], start: Node,
                    members: set[Node]) -> list[Node]:
    parent: dict[Node, Node] = {}
    queue = deque([start])
    seen = {start}
    while queue:
        node = queue.popleft()
        for successor in graph.get(node, ()):
            if successor == start:
                path = [node]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return path[::-1]
            if successor in members and successor not in seen:
                seen.add(successor)
                parent[successor] = node
                queue.append(successor)
    raise AssertionError("a strongly connected component always holds a cycle")


def _loop_message(system: System, interfaces: Mapping[str, FMUInterface],
                  graph: Mapping[Node, list[Node]], members: list[Node]) -> str:
    member_set = set(members)
    starts = [(c.start_component, c.start_variable) for c in system.connections]
    start = next((n for n in starts if n in member_set), members[0])
    cycle = _shortest_cycle(graph, start, member_set)
    message = "algebraic loop: " + " -> ".join(f"{c}.{v}" for c, v in cycle)
    if len(members) > len(cycle):
        message += f" (one cycle among the {len(members)} variables of this loop)"
    assumed = [f"{c}.{v}" for c, v in cycle if v in interfaces[c].undeclared]
    if assumed:
        message += (f"; {', '.join(assumed)} declare{'s' if len(assumed) == 1 else ''} no "
                    f"dependencies, so every input is assumed to feed through (declare "
                    f"dependencies=\"\" in <ModelStructure> if it does not)")
    return message


def _algebraic_loops(system: System, interfaces: Mapping[str, FMUInterface]) -> list[str]:
    graph = _dataflow_graph(system, interfaces)
    return [_loop_message(system, interfaces, graph, members)
            for members in strongly_connected(graph)
            if len(members) > 1 or members[0] in graph.get(members[0], ())]


def effective_dependencies(system: System, interfaces: Mapping[str, FMUInterface],
                           ) -> dict[str, dict[str, frozenset[str]]]:
    """{component: {output: the connected inputs it depends on}} (see the module doc)."""
    connected: dict[str, set[str]] = {}
    for c in system.connections:
        connected.setdefault(c.end_component, set()).add(c.end_variable)
    return {name: {output: inputs & connected.get(name, set()) for output, inputs in interface.dependencies.items()}
            for name, interface in interfaces.items()}


def _order(system: System, interfaces: Mapping[str, FMUInterface],
           effective: Mapping[str, Mapping[str, frozenset[str]]]) -> tuple[list[str], list[str]]:
    """Component order and, if some components cannot be ordered, the problem; ``effective`` is
    :func:`effective_dependencies`."""
    names = system.component_names
    early = {name: frozenset().union(*deps.values()) for name, deps in effective.items()}
    must_precede: dict[str, set[str]] = {n: set() for n in names}
    preferred: dict[str, set[str]] = {n: set() for n in names}  # the rule counting late inputs too
    upstream: dict[str, set[str]] = {n: set() for n in names}
    for connection, start, end in _valid_connections(system, interfaces):
        source, sink = connection.start_component, connection.end_component
        if source == sink:
            continue
        upstream[sink].add(source)
        if effective[source].get(start.name):
            preferred[sink].add(source)
            if end.name in early.get(sink, ()):
                must_precede[sink].add(source)
    order: list[str] = []
    remaining = list(names)
    while remaining:
        ready = [n for n in remaining if must_precede[n] <= set(order)]
        if not ready:
            blocked = ", ".join(remaining)
            return order + remaining, [
                f"components {blocked} cannot be put in an execution order: each has an "
                f"output that depends on its inputs and drives an input of another of them"]
        chosen = min(ready, key=lambda n: (not preferred[n] <= set(order), len(upstream[n] - set(order)),
                                           names.index(n)))
        order.append(chosen)
        remaining.remove(chosen)
    return order, []


# ----------------------------------------------------------------------------- FMU files


def _start_value(variable: ModelVariable) -> object:
    """A start value of the model description as the setter of its type takes it."""
    start = variable.start
    kind = value_kind(variable)
    if kind == "Boolean":
        return start is True or str(start).lower() in ("true", "1")
    if kind in ("Integer", "Enumeration"):
        return int(start)
    return float(start) if kind == "Real" else str(start)


def initialization_problems(fmu: Path) -> list[str]:
    """What goes wrong when the FMU is instantiated and initialized with the start values of its
    model description (every parameter's set, as an importer that applies them does), in each
    interface it offers: a default its own checks refuse, say, or one its binary does not have; []
    if nothing. The FMU's code runs in this process."""
    md = read_model_description(str(fmu), validate=False)
    start = md.defaultExperiment.startTime if md.defaultExperiment and md.defaultExperiment.startTime else 0.0
    problems = []
    for interface in offered_interfaces(md):
        inst = None
        try:
            inst = (model_exchange_instance if interface == MODEL_EXCHANGE else instance_for)("validate", fmu, md)
            inst.instantiate(logging_on=False)  # errors only: no debug log, no tracebacks
            inst.set_start_values({v.name: _start_value(v) for v in md.modelVariables
                                   if v.causality == "parameter" and v.start is not None
                                   and value_kind(v) in ("Real", "Integer", "Enumeration", "Boolean", "String")})
            inst.setup_experiment(float(start))
            inst.enter_initialization_mode()
            if interface == MODEL_EXCHANGE:  # the FMU's initialization, not the master's event iteration
                inst.exit_initialization_mode(event_iteration=False)
            else:
                inst.exit_initialization_mode()
        except FMUError as exc:
            problems.append(f"{INTERFACE_NAMES[interface]} with the FMU's own start values: {exc}")
        finally:
            if inst is not None:
                inst.free()
    return problems



def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def pythonfmu_modules(path: Path) -> dict[str, str] | None:
    """Top-level Python modules and packages in a pythonfmu FMU's ``resources/``.

    Maps module name -> digest of its content; ``None`` for an FMU not made by pythonfmu
    (no ``resources/slavemodule.txt``).
    """
    try:
        with zipfile.ZipFile(path) as archive:
            if "resources/slavemodule.txt" not in archive.namelist():
                return None
            files: dict[str, list[tuple[str, str]]] = {}
            for info in archive.infolist():
                name = info.filename
                if info.is_dir() or not name.startswith("resources/"):
                    continue
                parts = name[len("resources/"):].split("/")
                if "__pycache__" in parts or name.endswith(".pyc"):
                    continue
                top = parts[0].split(".")[0] if len(parts) == 1 else parts[0]
                if len(parts) == 1 and not parts[0].endswith((".py", ".so", ".pyd")):
                    continue
                files.setdefault(top, []).append(("/".join(parts), _digest(archive.read(info))))
    except (OSError, zipfile.BadZipFile):
        return None  # an unreadable FMU is reported by the model description check
    packages = {top: entries for top, entries in files.items()
                if any(p.endswith((".py", ".so", ".pyd")) for p, _ in entries)}
    return {top: _digest(repr(sorted(entries)).encode()) for top, entries in packages.items()}


def _users(paths: Mapping[str, Path]) -> dict[Path, list[str]]:
    users: dict[Path, list[str]] = {}
    for component, path in paths.items():
        users.setdefault(path, []).append(component)
    return users


def _who(path: Path, components: list[str]) -> str:
    names = ", ".join(f"'{c}'" for c in components)
    return f"{path.name} (component{'s' if len(components) > 1 else ''} {names})"


#: The resource file of an FMU with the project's native FMI layer, which imports the FMU's
#: modules apart from every other FMU's (fmu_src/native/loader.py): such FMUs never collide.
NATIVE_LAYER_FILE = "resources/auv_cosim_python.txt"


def _isolates_its_modules(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as archive:
            return NATIVE_LAYER_FILE in archive.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def _check_module_collisions(users: Mapping[Path, list[str]]) -> list[str]:
    """Modules of one name in different versions among the FMUs that share ``sys.modules``
    (those with pythonfmu's binary; FMUs with the native layer keep theirs apart)."""
    variants: dict[str, dict[str, list[str]]] = {}
    for path, components in users.items():
        if _isolates_its_modules(path):
            continue
        for module, digest in (pythonfmu_modules(path) or {}).items():
            variants.setdefault(module, {}).setdefault(digest, []).append(_who(path, components))
    problems = []
    for module, by_content in variants.items():
        if len(by_content) > 1:
            holders = " and ".join(", ".join(fmus) for fmus in by_content.values())
            problems.append(
                f"pythonfmu module collision: {holders} ship different versions of the "
                f"top-level module '{module}'; one Python interpreter serves all pythonfmu "
                f"FMUs in a process, so all of them would import the first one loaded")
    return problems


#: A variable name of the "structured" naming convention (FMI 2.0 section 2.2.9, FMI 3.0
#: section 2.4.7.5): ``a.b[1,2].'q name'`` or ``der(x.y, 2)``, as one regular expression
#: (fmpy's parser of the same grammar takes milliseconds a name).
_B_NAME = r"(?:[_a-zA-Z][_a-zA-Z0-9]*|'(?:[_a-zA-Z0-9!#$%&()*+,\-./:;<>=?@\[\]^{}|~ ]|\\['\"?\\abfnrtv])+')"
_INDICES = r"(?:\[[0-9]+(?:,[0-9]+)*\])"
_IDENTIFIER = rf"{_B_NAME}{_INDICES}?(?:\.{_B_NAME}{_INDICES}?)*"
STRUCTURED_NAME = re.compile(rf"(?:{_IDENTIFIER}|der\({_IDENTIFIER}(?:,[0-9]+)?\))")


def variable_name_problems(model_description: ModelDescription) -> list[str]:
    """Variable names that break the model description's naming convention (``flat``: no
    carriage return, line feed or tab; ``structured``: :data:`STRUCTURED_NAME`), in fmpy's
    words."""
    problems = []
    structured = model_description.variableNamingConvention == "structured"
    for variable in model_description.modelVariables:
        name, line = variable.name, variable.sourceline
        if structured:
            if not STRUCTURED_NAME.fullmatch(name):
                problems.append(f'"{name}" (line {line}) is not a legal variable name for naming convention '
                                f'"structured"')
            continue
        for character, what in (("\r", "carriage return character (U+000D)"),
                                ("\n", "line feed character (U+000A)"), ("\t", "tab character (U+0009)")):
            if character in name:
                problems.append(f'Variable "{name}" (line {line}) contains an illegal {what}.')
    return problems


def runnable_problems(path: Path, model_description: ModelDescription) -> list[str]:
    """What keeps the FMU at ``path`` from running here although its model description is valid:
    neither a co-simulation nor a model-exchange interface (the master integrates a
    model-exchange FMU itself), or no binary for this platform for an interface it offers."""
    md = model_description
    offered = [(INTERFACE_NAMES[i], getattr(md, i)) for i in offered_interfaces(md)]
    if not offered:
        return ["an FMU with neither a co-simulation nor a model-exchange interface (no <CoSimulation> or "
                "<ModelExchange> element in modelDescription.xml); this master runs one of those"]
    folder = fmpy.platform if md.fmiVersion.startswith("2") else fmpy.platform_tuple
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (OSError, zipfile.BadZipFile):
        return []  # an unreadable FMU is reported by the archive check
    present = [n for n in names if n.startswith("binaries/") and not n.endswith("/")]
    missing: dict[str, list[str]] = {}  # member -> the interfaces that name it
    for name, interface in offered:
        member = f"binaries/{folder}/{interface.modelIdentifier}{fmpy.sharedLibraryExtension}"
        if member not in names:
            missing.setdefault(member, []).append(name)
    return [f"no binary for this platform: {member} is not in the FMU ({' and '.join(kinds)}, modelIdentifier "
            f"'{Path(member).stem}'; its binaries: {', '.join(present) or 'none'})" for member, kinds in missing.items()]


def fmu_file_problems(path: Path) -> list[str]:
    """Every problem of the FMU file ``path`` that a run would meet, or that makes it invalid:
    the archive and its XML (:func:`cosim.archives.check_fmu`), every member's checksum, the FMI
    version, fmpy's schema, rule and model-structure validation, the variable names
    (:func:`variable_name_problems`) and :func:`runnable_problems`. Member paths with a backslash
    are refused by the archive check."""
    try:
        version = check_fmu(path)
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
    except ArchiveError as error:
        return [str(error).removeprefix(f"{path}: ")]
    except (OSError, zipfile.BadZipFile, zlib.error, EOFError) as error:
        return [f"not a valid FMU (truncated or corrupt zip archive: {error})"]
    if damaged is not None:
        return [f"not a valid FMU: the member {damaged} does not match its checksum (a corrupt archive)"]
    unsupported = unsupported_fmi_version(version)
    if unsupported is not None:
        return [unsupported]
    try:
        md = read_model_description(str(path), validate=True, validate_variable_names=False,
                                    validate_model_structure=True)
    except ValidationError as error:
        return list(error.problems)
    except Exception as error:  # fmpy raises bare Exception, zipfile and lxml errors alike
        return [f"cannot read modelDescription.xml: {error}"]
    return variable_name_problems(md) + runnable_problems(path, md)


def _check_fmu_files(system: System, interfaces: Mapping[str, FMUInterface], covered: Iterable[str],
                     validate: bool) -> list[str]:
    """Missing files, what keeps an FMU from running here (:func:`runnable_problems`), with
    ``validate`` every problem of :func:`fmu_file_problems`, module collisions."""
    given = set(covered)
    paths: dict[str, Path] = {}
    problems = []
    for name in system.component_names:
        path = system.sources[name]
        if path.is_file():
            paths[name] = path
        elif name in given and validate:
            problems.append(f"component '{name}': FMU not found: {path}")
    users = _users(paths)
    for path, components in users.items():
        if validate:
            problems += [f"{_who(path, components)}: {p}" for p in fmu_file_problems(path)]
            continue
        interface = next((interfaces[c] for c in components if c in interfaces and c not in given), None)
        if interface is not None:
            problems += [f"{_who(path, components)}: {p}" for p in runnable_problems(path, interface.model_description)]
    return problems + _check_module_collisions(users)


# ----------------------------------------------------------------------------- public API


@dataclass(frozen=True)
class SystemCheck:
    """What :func:`check` found: every problem, and the execution order (empty when a problem
    leaves none)."""

    problems: list[str]
    order: list[str]
    #: {component: {output: the connected inputs it depends on}} (:func:`effective_dependencies`;
    #: None when a problem left the order unlooked at)
    dependencies: dict[str, dict[str, frozenset[str]]] | None = None


def check(system: System, model_descriptions: Mapping[str, ModelDescription] | None = None, *,
          validate_fmus: bool = True, wiring: bool = True) -> SystemCheck:
    """Every problem that would make ``system`` fail or silently misbehave, and its execution order.

    ``model_descriptions`` maps component names to model descriptions to use instead of the
    interfaces the system carries or its FMU files; ``validate_fmus`` runs
    ``fmpy.validation.validate_fmu`` on every FMU file. With ``wiring=False`` only what the
    order needs is looked at: the interfaces, algebraic loops and the ordering itself.
    """
    interfaces, problems = system.load_interfaces(model_descriptions)
    if wiring:
        problems += _check_fmu_files(system, interfaces, (model_descriptions or {}).keys(), validate_fmus)
        problems += _check_connections(system, interfaces)
        problems += _check_drivers(system)
        problems += _check_bindings(system, interfaces)
        problems += _check_unset_inputs(system, interfaces)
    elif problems:
        return SystemCheck(problems, [])
    loops = _algebraic_loops(system, interfaces)
    if loops:
        return SystemCheck(problems + loops, [])
    effective = effective_dependencies(system, interfaces)
    order, unordered = _order(system, interfaces, effective)
    return SystemCheck(problems + unordered, [] if unordered else order, effective)


def check_system(system: System,
                 model_descriptions: Mapping[str, ModelDescription] | None = None,
                 validate_fmus: bool = True) -> list[str]:
    """Every problem :func:`check` finds; ``[]`` if none."""
    return check(system, model_descriptions, validate_fmus=validate_fmus).problems


def assert_valid(system: System,
                 model_descriptions: Mapping[str, ModelDescription] | None = None,
                 validate_fmus: bool = True) -> None:
    """Raise :class:`SystemCheckError` listing every problem :func:`check` finds."""
    problems = check_system(system, model_descriptions, validate_fmus)
    if problems:
        raise SystemCheckError(problems, system.name)


def execution_order(system: System,
                    model_descriptions: Mapping[str, ModelDescription] | None = None,
                    ) -> list[str]:
    """Component names in the order a Gauss-Seidel master propagates them (see the module doc).

    Connections to unknown components or variables are ignored (:func:`check` reports them).
    Raises :class:`SystemCheckError` for a model description that cannot be read, an algebraic
    loop (naming its variables) or components that cannot be ordered.
    """
    found = check(system, model_descriptions, wiring=False)
    if found.problems:
        raise SystemCheckError(found.problems, system.name)
    return found.order

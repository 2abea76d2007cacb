"""The import graph of the cosim package, read from its source: no cycles, the engine depends
on no scenario, study or command-line module, and an import inside a function defers a heavy
dependency (its module loads one of :data:`HEAVY`), nothing else."""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

import cosim
from cosim.engine.preflight import strongly_connected

#: Third-party packages slow enough to import that a module may defer them.
HEAVY = ("matplotlib", "scipy", "distributed", "dask", "pyarrow", "libcosimpy", "ecospy", "pythonfmu", "pythonfmu3",
         "fmu_manipulation_toolbox")

#: Packages the engine must not import, directly or through other modules.
NOT_FROM_THE_ENGINE = ("cosim.spiral", "cosim.studies", "cosim.cli", "cosim.interop")


@dataclass(frozen=True)
class Import:
    source: str  # the importing module
    target: str  # the imported module (a cosim module, or a third-party top-level package)
    deferred: bool  # inside a function
    line: int


def _modules() -> dict[str, Path]:
    found = {"cosim": Path(cosim.__file__)}
    for info in pkgutil.walk_packages(cosim.__path__, "cosim."):
        spec = info.module_finder.find_spec(info.name)
        found[info.name] = Path(spec.origin)
    return found


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _targets(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        package = module if Path(MODULES[module]).name == "__init__.py" else module.rpartition(".")[0]
        for _ in range(node.level - 1):
            package = package.rpartition(".")[0]
        base = f"{package}.{base}" if base else package
    names = [f"{base}.{alias.name}" for alias in node.names]
    return [name if name in MODULES else base for name in names]


def _imports(module: str, type_checking: bool = False) -> list[Import]:
    """The imports of ``module``; those under ``if TYPE_CHECKING:`` only with ``type_checking``."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    found: list[Import] = []

    def visit(node: ast.AST, deferred: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child) and not type_checking:
                continue  # annotations only, never imported at run time
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for target in _targets(module, child):
                    if not target.startswith("cosim"):
                        target = target.partition(".")[0]
                    found.append(Import(module, target, deferred, child.lineno))
            inner = deferred or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            visit(child, inner)

    visit(tree, False)
    return found


IMPORTS = [i for module in MODULES for i in _imports(module)]


def _graph(imports: list[Import] = IMPORTS) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for i in imports:
        if i.target in MODULES and i.target != i.source:
            graph[i.source].add(i.target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (the pre-flight's Tarjan)."""
    components = strongly_connected({node: sorted(graph[node]) for node in sorted(graph)})
    return [sorted(c) for c in components if len(c) > 1]


def _reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for nxt in graph[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_the_graph_is_read_from_every_module():
    assert {"cosim.engine.master", "cosim.ssp.archive", "cosim.cli.commands", "cosim.studies.sweep"} <= set(MODULES)
    assert Import("cosim.cli.commands", "cosim.engine.master", False, 0).target in _graph()["cosim.cli.commands"]


def test_no_import_cycles():
    cycles = _cycles(_graph())
    assert cycles == [], f"import cycles: {cycles}"


def test_no_import_cycles_also_for_type_checking():
    every = [i for module in MODULES for i in _imports(module, type_checking=True)]
    cycles = _cycles(_graph(every))
    assert cycles == [], f"import cycles, counting imports for type checking: {cycles}"


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("cosim.engine")))
def test_the_engine_imports_no_scenario_study_or_command_line(module):
    reached = _reachable(_graph(), module)
    assert not [m for m in reached if m.startswith(NOT_FROM_THE_ENGINE)], (module, sorted(reached))


def _heavy_loaded(module: str) -> list[str]:
    """The :data:`HEAVY` packages that importing ``module`` loads, in a fresh interpreter."""
    code = (f"import json, sys; import {module}; "
            f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.slow
def test_imports_inside_functions_defer_heavy_dependencies_only():
    deferred = [i for i in IMPORTS if i.deferred]
    assert deferred, "expected the heavy optional imports to be deferred"
    light = []
    for target in sorted({i.target for i in deferred}):
        if target in HEAVY:
            continue
        if target in MODULES and _heavy_loaded(target):
            continue
        light.extend(sorted({f"{i.source}:{i.line} imports {i.target}" for i in deferred if i.target == target}))
    assert light == [], "imports inside functions that defer nothing heavy: " + "; ".join(light)


def test_the_command_line_starts_without_the_heavy_dependencies():
    assert _heavy_loaded("cosim.cli") == []


#: The layers below cosim, each with the packages it may import of the project: what runs in
#: an FMU never imports the tools that build it.
LOWER_LAYERS = {"auv_model": ("auv_model",), "controller": ("controller", "auv_model"),
                "fmu_src": ("fmu_src", "auv_model", "controller")}


def _project_imports_below_cosim() -> list[tuple[str, int, str]]:
    """(file, line, imported top-level project package) of every import in the lower layers,
    at module level, inside functions and under TYPE_CHECKING alike."""
    root = Path(cosim.__file__).parent.parent
    found = []
    for package in LOWER_LAYERS:
        for path in sorted((root / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    targets = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    targets = [node.module or ""]
                else:
                    continue
                for target in targets:
                    top = target.partition(".")[0]
                    if top in (*LOWER_LAYERS, "cosim"):
                        found.append((str(path.relative_to(root)), node.lineno, top))
    return found


def test_the_fmu_layers_import_downwards_only():
    found = _project_imports_below_cosim()
    assert {("fmu_src/adapters.py", "auv_model"), ("fmu_src/adapters.py", "controller")} <= {
        (f, top) for f, _, top in found}  # the scan sees the layers' imports
    upward = [(f, line, top) for f, line, top in found if top not in LOWER_LAYERS[f.partition("/")[0]]]
    assert upward == [], f"imports against the layers auv_model, controller <- fmu_src <- cosim: {upward}"


def test_the_build_tools_live_outside_the_fmu_runtime():
    from cosim.build import python_fmus

    shipped = {p.name for p in Path(python_fmus.HERE).glob("*.py")}
    assert {"compiler.py", "units.py", "build.py", "native_layer.py", "native_plant.py"}.isdisjoint(shipped)
    assert python_fmus.FMU_SRC_RUNTIME <= shipped


def test_the_engine_takes_nothing_of_the_vehicle_but_the_time_grid():
    root = Path(cosim.__file__).parent / "engine"
    found = set()
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [f"{node.module}.{a.name}" for a in node.names] if isinstance(node, ast.ImportFrom)
                     and not node.level else [])
            found |= {(path.name, n) for n in names if n.partition(".")[0] in ("auv_model", "controller", "fmu_src")}
    assert {n for _, n in found} == {"auv_model.timegrid"}, sorted(found)

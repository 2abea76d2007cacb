"""Python half of the native FMI layer (``fmu_layer.c``): import an FMU's slave module in
isolation and find its slave class.

The C layer compiles this file into the FMU's binary and executes it once per process in a
private namespace (it never appears in ``sys.modules``), then calls :func:`load` on the first
instantiation of each FMU. An FMU's top-level modules (the slave script, ``fmu_src``,
``auv_model``, ``controller``, ``pythonfmu``/``pythonfmu3``: whatever its ``resources/``
folder holds) must not meet the modules of the same names that the process has already
imported or that other FMUs bundle. :func:`load` therefore

1. takes every ``sys.modules`` entry named like one of those modules (or below one) out of
   ``sys.modules`` and puts the FMU's ``resources/`` first on ``sys.path``;
2. imports the slave module and finds its slave class;
3. moves the modules that step 2 imported from the FMU's folders into a table of this FMU's
   own and restores ``sys.modules`` and ``sys.path`` as they were.

Every FMU's binary is a copy of the layer that runs this file in a namespace of its own, but
the process has one loader: the first copy's functions, its table and a re-entrant lock are
kept in ``sys._auv_cosim_fmu_loader_1`` (:data:`SHARED`) and every copy uses them. The table is
keyed by the FMU's code digest and FMI version, so an FMU unpacked again into a fresh folder
(what ``fmpy.simulate_fmu`` does for every run) is imported once per process, its slaves given
the current resources folder; the whole of :func:`load` runs under the lock, since two threads
that instantiate FMUs at once would otherwise interleave steps 1 and 3 on ``sys.modules`` and
``sys.path``.

The slave class keeps its modules alive through its functions' globals. Code of the FMU that
imports one of its own modules again at run time (inside a function) would not see its table:
the project's FMU code imports only at module level.
"""

import importlib
import os
import sys
import threading
import traceback

#: The loader of the process, shared by every copy of this file: "fmus", the table
#: (build digest, FMI version) -> (slave class, {module name: module}) (FMUs without a digest
#: are keyed by their resources folder), "lock", and the functions the C layer calls.
SHARED = sys.__dict__.setdefault("_auv_cosim_fmu_loader_1", {"fmus": {}, "lock": threading.RLock()})
_FMUS = SHARED["fmus"]
_LOCK = SHARED["lock"]


def _bundled_names(resources):
    """Top-level module names the FMU's resources provide (packages and modules)."""
    names = set()
    for entry in os.listdir(resources):
        path = os.path.join(resources, entry)
        if entry.endswith(".py") and os.path.isfile(path):
            names.add(entry[:-3])
        elif os.path.isdir(path) and os.path.isfile(os.path.join(path, "__init__.py")):
            names.add(entry)
    return names


def _top(name):
    return name.partition(".")[0]


def _slave_class(module, bases):
    """The class of ``module`` deepest below a pythonfmu/pythonfmu3 slave base class."""
    found = []
    for value in vars(module).values():
        if isinstance(value, type) and value.__module__ == module.__name__ and issubclass(value, bases) \
                and not getattr(value, "__abstractmethods__", None):
            found.append(value)
    if not found:
        raise ImportError(f"the slave module {module.__name__!r} ({module.__file__}) defines no subclass of "
                          f"{' or '.join(b.__qualname__ for b in bases)}")
    return max(found, key=lambda cls: len(cls.__mro__))


def load(resources, digest, fmi_version):
    """The slave class of the FMU whose resources folder is ``resources`` (imported once per
    process, code digest and FMI version, in isolation, see the module docstring)."""
    key = (digest, fmi_version) if digest else (resources, fmi_version)
    if key in _FMUS:
        return _FMUS[key][0]
    with _LOCK:
        if key not in _FMUS:  # another thread may have loaded it meanwhile
            _FMUS[key] = _load(resources, fmi_version)
        return _FMUS[key][0]


def _load(resources, fmi_version):
    """(slave class, {module name: module}) of the FMU, imported in isolation (under _LOCK)."""
    with open(os.path.join(resources, "slavemodule.txt"), encoding="utf-8") as f:
        module_name = f.read().strip()
    bundled = _bundled_names(resources)
    saved = {name: module for name, module in sys.modules.items() if _top(name) in bundled}
    for name in saved:
        del sys.modules[name]
    sys.path.insert(0, resources)
    importlib.invalidate_caches()
    own = {}
    try:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name is None or _top(exc.name) in bundled:
                raise
            raise ModuleNotFoundError(_missing(exc.name, module_name, resources), name=exc.name) from exc
        if fmi_version == 2:
            base = importlib.import_module("pythonfmu.fmi2slave")
            bases = (base.Fmi2Slave,)
        else:
            base = importlib.import_module("pythonfmu3.fmi3slave")
            bases = (base.Fmi3SlaveBase,)
        cls = _slave_class(module, bases)
    finally:
        try:
            sys.path.remove(resources)
        except ValueError:
            pass
        for name in [n for n in sys.modules if _top(n) in bundled]:
            own[name] = sys.modules.pop(name)
        sys.modules.update(saved)
    return cls, own


def _missing(name, module_name, resources):
    """Why the import failed and how to fix it, naming the interpreter."""
    top = _top(name)
    return (f"No module named {name!r}: the FMU's slave module {module_name!r} ({resources}) needs it, the FMU "
            f"does not bundle it, and the Python running the FMU, Python {sys.version.split()[0]} with prefix "
            f"{sys.prefix}, does not have it (fix: install {top!r} into that Python, e.g. "
            f"'{os.path.join(sys.prefix, 'bin', 'python3')} -m pip install {top}', or set AUV_COSIM_LIBPYTHON to "
            f"the libpython of a Python that has it)")


def describe_exception(exc):
    """One line naming the cause: ``ModuleNotFoundError: No module named 'scipy'``."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def format_traceback(exc):
    """The full traceback of ``exc`` (sent to the logger when debug logging is on)."""
    return "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))


for _function in (load, describe_exception, format_traceback):
    SHARED.setdefault(_function.__name__, _function)  # the first copy's, for every copy

"""Run an SSP system in third-party co-simulation masters: libcosim (OSP) and ecos (Vico).

:func:`run_libcosim` and :func:`run_ecos` take the same SSP file as the project's own master
and return a result in the project's layout: a numpy structured array, first field ``time``
(s), then one float64 field per recorded variable named ``component.variable``
(``plant.eta.x``). Row ``k`` holds what the tool reports at ``t_k = k*h``; row 0 is the
state after initialization. ``record=()`` records every output of every component.

By default a run happens in a fresh Python worker process (``isolated=True``), so a failing
or crashing FMU stays out of the caller's process. What each tool computes and reports, and
why runs are isolated: ``docs/third-party-masters.md``.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from auv_model.integrators import step_count

from cosim.engine.preflight import value_kind, with_interfaces
from cosim.errors import CosimError, SSPError
from cosim.ssp.archive import read_model

__all__ = [
    "InteropError",
    "run_ecos",
    "run_libcosim",
]

TIME = "time"
#: Variable kinds that can be recorded (as float64): FMI 2.0 Real and Integer, FMI 3.0 floats and integers.
RECORDABLE_TYPES = ("Real", "Integer")
NANOSECONDS = 1_000_000_000
#: Relative tolerance when checking that a bound parameter was applied (a check of
#: "applied or not", not of precision: both tools parse the decimal text exactly).
PARAMETER_CHECK_RTOL = 1e-12


class InteropError(CosimError, RuntimeError):
    """A third-party master is missing, rejected the system, or failed during a run."""


# --------------------------------------------------------------------------------------
# The system as the tools will see it


@dataclass(frozen=True)
class _Binding:
    component: str
    variable: str
    value: float
    parameter_set: str


@dataclass(frozen=True)
class _Plan:
    """Everything a run needs, checked before any tool is loaded; JSON-serializable."""

    ssp: str
    step: float
    steps: int
    record: tuple[tuple[str, str, str], ...]  # (component, variable, FMI type) to return
    checks: tuple[tuple[str, str, str, float], ...]  # bound parameters to verify at t0
    parameter_sets: tuple[str, ...]  # distinct ParameterSet names in the SSD
    proxied: bool = False
    parameter_set: str | None = None  # the set to apply (ecos); None: the default

    @property
    def observed(self) -> tuple[tuple[str, str, str], ...]:
        """The recorded variables followed by the checked parameters not recorded."""
        seen = {(c, v) for c, v, _ in self.record}
        checked = tuple((c, v, t) for c, v, t, _ in self.checks if (c, v) not in seen)
        return self.record + tuple(dict.fromkeys(checked))

    def to_json(self) -> str:
        return json.dumps({
            "ssp": self.ssp, "step": self.step, "steps": self.steps,
            "record": self.record, "checks": self.checks,
            "parameter_sets": self.parameter_sets, "proxied": self.proxied,
            "parameter_set": self.parameter_set,
        })

    @classmethod
    def from_json(cls, text: str) -> _Plan:
        d = json.loads(text)
        return cls(
            ssp=d["ssp"], step=d["step"], steps=d["steps"],
            record=tuple(tuple(r) for r in d["record"]),
            checks=tuple(tuple(c) for c in d["checks"]),
            parameter_sets=tuple(d["parameter_sets"]), proxied=d["proxied"],
            parameter_set=d["parameter_set"],
        )


def _grid(step: float, stop_time: float) -> int:
    """The number of steps from 0 to ``stop_time``; libcosim counts time in whole nanoseconds."""
    steps = step_count(0.0, float(stop_time), float(step), error=InteropError)
    if abs(round(step * NANOSECONDS) - step * NANOSECONDS) > 1e-6 * step * NANOSECONDS:
        raise InteropError(f"step must be a whole number of nanoseconds, got {step!r}")
    return steps


def _plan(ssp_path: str | os.PathLike[str], step: float, stop_time: float,
          record: Sequence[str], parameter_set: str | None = None) -> _Plan:
    path = Path(ssp_path).resolve()
    if not path.exists():
        raise InteropError(f"{path}: no such SSP file")
    steps = _grid(step, stop_time)
    try:  # the project's one SSP model (schema-validated), and each FMU's model description
        model = read_model(path)
    except SSPError as exc:
        raise InteropError(f"{path}: {exc}") from None
    system = with_interfaces(model.system)
    if system.start_time != 0.0:
        raise InteropError(f"{path}: DefaultExperiment startTime must be 0, got {system.start_time:g}")
    unreadable = [c.name for c in system.components if c.name not in system.interfaces]
    if unreadable:
        raise InteropError(f"{path}: cannot read the model description of {', '.join(unreadable)}")
    if not system.components:
        raise InteropError(f"{path}: the system has no components")
    kinds = {name: {v: value_kind(variable) for v, variable in interface.variables.items()}
             for name, interface in system.interfaces.items()}

    if record:
        resolved = [_resolve(name, kinds) for name in record]
    else:
        resolved = [(c, v) for c, interface in system.interfaces.items() for v in interface.names("output")]
    record_spec = []
    for comp, var in resolved:
        kind = kinds[comp][var]
        if kind not in RECORDABLE_TYPES:
            raise InteropError(f"{comp}.{var} is of type {kind}; only {', '.join(RECORDABLE_TYPES)}"
                               " variables can be recorded")
        record_spec.append((comp, var, kind))
    if len(set(record_spec)) != len(record_spec):
        raise InteropError("record names a variable more than once")

    bindings = []
    for component, sets in model.parameter_sets.items():
        for pset in sets:
            if pset.name is None:
                raise InteropError(f"{path}: a ParameterSet of component '{component}' has no "
                                   "name (libcosim and ecos require one)")
            bindings += [_Binding(component, variable, value, pset.name) for variable, value in pset.values.items()
                         if isinstance(value, (int, float)) and not isinstance(value, bool)]
    set_names = tuple(dict.fromkeys(pset.name for sets in model.parameter_sets.values() for pset in sets))
    if parameter_set is not None and parameter_set not in set_names:
        raise InteropError(f"{path}: no ParameterSet named '{parameter_set}'; the SSD has "
                           f"{', '.join(map(repr, set_names)) or 'none'}")
    if parameter_set is None:  # what libcosim applies: each component's first set
        first = {component: sets[0].name for component, sets in model.parameter_sets.items() if sets}
        applied = [b for b in bindings if b.parameter_set == first[b.component]]
    else:
        applied = [b for b in bindings if b.parameter_set == parameter_set]
    checks = []
    for b in applied:
        kind = kinds[b.component].get(b.variable)
        if kind in RECORDABLE_TYPES:
            checks.append((b.component, b.variable, kind, float(b.value)))
    return _Plan(ssp=str(path), step=float(step), steps=steps, record=tuple(record_spec),
                 checks=tuple(checks), parameter_sets=set_names, proxied=bool(model.proxied),
                 parameter_set=parameter_set)


def _resolve(name: str, kinds: Mapping[str, Mapping[str, str]]) -> tuple[str, str]:
    """Split ``component.variable`` at the component name (which may itself hold dots)."""
    for comp in sorted(kinds, key=len, reverse=True):
        if name.startswith(comp + "."):
            var = name[len(comp) + 1:]
            if var in kinds[comp]:
                return comp, var
            valid = ", ".join(kinds[comp])
            raise InteropError(f"'{name}': component '{comp}' has no variable '{var}'; "
                               f"it has {valid}")
    raise InteropError(f"'{name}' is not component.variable with a component of the system "
                       f"({', '.join(kinds)})")


def _result(plan: _Plan, time: np.ndarray, columns: np.ndarray, tool: str) -> np.ndarray:
    """The structured result of the recorded columns, after checking the bound parameters."""
    observed = plan.observed
    index = {(c, v): i for i, (c, v, _) in enumerate(observed)}
    unapplied = []
    for comp, var, _, value in plan.checks:
        got = columns[0, index[(comp, var)]]
        if not math.isclose(got, value, rel_tol=PARAMETER_CHECK_RTOL, abs_tol=0.0):
            unapplied.append(f"{comp}.{var} = {value!r} (reads {got!r})")
    if unapplied:
        raise InteropError(f"{tool} did not apply the SSP parameter bindings "
                           f"{'; '.join(unapplied)}")
    names = [TIME] + [f"{c}.{v}" for c, v, _ in plan.record]
    out = np.empty(time.shape[0], dtype=np.dtype([(n, np.float64) for n in names]))
    out[TIME] = time
    for i, name in enumerate(names[1:]):
        out[name] = columns[:, i]
    return out


# --------------------------------------------------------------------------------------
# The environment of ecos's proxyfmu processes


@contextlib.contextmanager
def _child_environment(active: bool, path_prefix: Path | None = None) -> Iterator[None]:
    """Put ``path_prefix`` first on ``PATH`` while a tool starts processes (ecos finds its
    ``proxyfmu`` program there); the FMUs need nothing else set.

    os.environ is restored afterwards: only the processes started meanwhile see the change.
    """
    if not active:
        yield
        return
    saved = dict(os.environ)
    if path_prefix is not None:
        os.environ["PATH"] = os.pathsep.join([str(path_prefix), saved.get("PATH", "")])
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


# --------------------------------------------------------------------------------------
# libcosim


def run_libcosim(ssp_path: str | os.PathLike[str], step: float, stop_time: float,
                 record: Sequence[str] = (), *, isolated: bool = True) -> np.ndarray:
    """Co-simulate an SSP system with libcosim's fixed-step algorithm (libcosimpy).

    ``step`` and ``stop_time`` are seconds (``stop_time`` a whole number of steps; the tool
    gets them as integer nanoseconds). Returns ``steps + 1`` rows, ``time`` exactly ``k*h``.
    Raises :class:`InteropError` if libcosimpy is missing, the system is rejected, a bound
    parameter was not applied or a step fails. See the module docstring for what is
    reported at each communication point.
    """
    plan = _plan(ssp_path, step, stop_time, record)
    if isolated:
        return _run_isolated("libcosim", plan)
    return _run_libcosim_here(plan)


def _import_libcosim():
    try:
        from libcosimpy import CosimExecution, CosimLogging, CosimObserver, _internal
    except ImportError as exc:
        raise InteropError(f"libcosimpy is not importable ({exc}); install it with "
                           "'python -m pip install libcosimpy==0.0.6'") from None
    return CosimExecution, CosimLogging, CosimObserver, _internal


def _run_libcosim_here(plan: _Plan) -> np.ndarray:
    execution_mod, logging_mod, observer_mod, internal = _import_libcosim()
    from libcosimpy.CosimEnums import CosimVariableType

    logging_mod.log_output_level(logging_mod.CosimLogLevel.WARNING)
    step_ns = round(plan.step * NANOSECONDS)
    try:
        execution = execution_mod.CosimExecution.from_ssp_file(plan.ssp, step_size=step_ns)
    except AssertionError:
        raise InteropError(f"libcosim rejected {plan.ssp}: "
                           f"{internal.get_last_error_message()}") from None
    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    observer = observer_mod.CosimObserver.create_time_series()
    execution.add_observer(observer)

    kinds = {"Real": CosimVariableType.REAL, "Integer": CosimVariableType.INTEGER}
    observed = []
    references: dict[str, dict[str, int]] = {}
    for comp, var, kind in plan.observed:
        index = slaves[comp]
        if comp not in references:
            references[comp] = {v.name.decode(): v.reference
                                for v in execution.slave_variables(index)}
        reference = references[comp][var]
        if not observer.start_time_series(index, reference, kinds[kind]):
            raise InteropError(f"libcosim cannot observe {comp}.{var}: "
                               f"{internal.get_last_error_message()}")
        observed.append((index, reference, kind))

    if not execution.simulate_until(plan.steps * step_ns):
        raise InteropError(f"libcosim failed before t = {plan.steps * plan.step} s: "
                           f"{internal.get_last_error_message()}")
    status = execution.status()
    if status.current_time != plan.steps * step_ns:
        raise InteropError(f"libcosim stopped at {status.current_time} ns, expected "
                           f"{plan.steps * step_ns} ns")

    rows = plan.steps + 1
    columns = np.empty((rows, len(observed)))
    times = None
    for i, (index, reference, kind) in enumerate(observed):
        values, steps, times_ns = _libcosim_samples(internal, observer, index, reference, kind,
                                                    rows)
        if not np.array_equal(steps, np.arange(rows)):
            raise InteropError(f"libcosim recorded steps {steps[:3]}... for slave {index} "
                               f"reference {reference}, expected 0..{rows - 1}")
        columns[:, i] = values
        times = times_ns
    del execution, observer
    if times is None:
        times = np.arange(rows, dtype=np.int64) * step_ns
    return _result(plan, times / NANOSECONDS, columns, "libcosim")


def _libcosim_samples(internal, observer, index: int, reference: int, kind: str, rows: int):
    """All samples of one observed variable (libcosimpy's wrapper drops one; see tests)."""
    c_type, function = {"Real": (ctypes.c_double, "cosim_observer_slave_get_real_samples"),
                        "Integer": (ctypes.c_int, "cosim_observer_slave_get_integer_samples")}[kind]
    get = getattr(internal.libcosimc(), function)
    get.restype = ctypes.c_int64
    get.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
                    ctypes.POINTER(c_type), ctypes.POINTER(ctypes.c_int64),
                    ctypes.POINTER(ctypes.c_int64)]
    values = (c_type * rows)()
    steps = np.zeros(rows, dtype=np.int64)
    times = np.zeros(rows, dtype=np.int64)
    pointer = ctypes.cast(observer.ptr(), ctypes.c_void_p)
    got = get(pointer, index, reference, 0, rows, values,
              steps.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
              times.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)))
    if got != rows:
        raise InteropError(f"libcosim returned {got} samples for slave {index} reference "
                           f"{reference}, expected {rows}")
    return np.array(values[:], dtype=np.float64), steps, times


# --------------------------------------------------------------------------------------
# ecos


def run_ecos(ssp_path: str | os.PathLike[str], step: float, stop_time: float,
             record: Sequence[str] = (), *, parameter_set: str | None = None,
             isolated: bool = True) -> np.ndarray:
    """Co-simulate an SSP system with ecos's fixed-step algorithm (ecospy).

    ecos applies SSP parameter bindings only by the name of their ParameterSet: the default
    is the single name the SSD uses; with several names, ``parameter_set`` must choose one.
    Components with a ``proxyfmu://localhost?file=...`` source run in ecos's ``proxyfmu``
    processes (the project's FMUs need no environment there). Returns ``steps + 1`` rows; ``time`` is
    the time ecos reports (its running sum of ``h``). Raises :class:`InteropError` as
    :func:`run_libcosim` does.
    """
    plan = _plan(ssp_path, step, stop_time, record, parameter_set)
    if parameter_set is None and len(plan.parameter_sets) > 1:
        raise InteropError(f"{plan.ssp} binds parameters in several ParameterSets "
                           f"({', '.join(map(repr, plan.parameter_sets))}); ecos applies one "
                           "named set, so pass parameter_set")
    if isolated:
        return _run_isolated("ecos", plan)
    return _run_ecos_here(plan)


def _import_ecos():
    saved_path = os.environ.get("PATH")  # ecospy prepends its binaries folder on import
    try:
        import ecospy
    except ImportError as exc:
        raise InteropError(f"ecospy is not importable ({exc}); install it with "
                           "'python -m pip install ecospy==0.7.2'") from None
    except OSError as exc:
        raise InteropError(f"ecospy's native library does not load ({exc}); it needs Debian's "
                           "libtbb12: 'apt-get install -y libtbb12'") from None
    finally:
        if saved_path is None:
            os.environ.pop("PATH", None)
        else:
            os.environ["PATH"] = saved_path
    return ecospy


def _run_ecos_here(plan: _Plan) -> np.ndarray:
    ecospy = _import_ecos()
    binaries = Path(ecospy.__file__).parent / "binaries"
    if plan.proxied:
        proxy = binaries / "proxyfmu"
        if not os.access(proxy, os.X_OK):
            raise InteropError(f"{proxy} is not executable (ecospy ships it without the "
                               f"execute bit): chmod +x {proxy}")
    ecospy.EcosLib.set_log_level("warn")
    parameter_set = plan.parameter_set
    if parameter_set is None and len(plan.parameter_sets) == 1:
        parameter_set = plan.parameter_sets[0]
    try:
        with _child_environment(plan.proxied, path_prefix=binaries):
            simulation = ecospy.EcosSimulation(step_size=plan.step, ssp_path=plan.ssp)
    except Exception as exc:  # noqa: BLE001  (ecospy raises bare Exception with ecos's error)
        raise InteropError(f"ecos rejected {plan.ssp}: {exc}") from None
    try:
        if not simulation.init(0.0, parameter_set):
            raise InteropError(f"ecos failed to initialize {plan.ssp}: "
                               f"{ecospy.EcosLib.get_last_error()}")
        getters = {"Real": simulation.get_real, "Integer": simulation.get_integer}
        readers = [(getters[kind], f"{comp}::{var}") for comp, var, kind in plan.observed]
        rows = plan.steps + 1
        time = np.empty(rows)
        columns = np.empty((rows, len(readers)))
        time[0] = simulation.get_time()
        columns[0] = [get(identifier) for get, identifier in readers]
        for k in range(1, rows):
            time[k] = simulation.step(1)
            if not time[k] > time[k - 1]:
                raise InteropError(f"ecos did not advance past t = {time[k - 1]} s: "
                                   f"{ecospy.EcosLib.get_last_error()}")
            columns[k] = [get(identifier) for get, identifier in readers]
        simulation.terminate()
    except InteropError:
        raise
    except Exception as exc:  # noqa: BLE001  (ecospy raises bare Exception with ecos's error)
        raise InteropError(f"ecos failed running {plan.ssp}: {exc}") from None
    finally:
        simulation.free()
    return _result(plan, time, columns, "ecos")


# --------------------------------------------------------------------------------------
# Isolated runs: a fresh Python worker per run


#: Longest a third-party run may take before its worker process is stopped (s).
WORKER_TIMEOUT_S = 1800.0


def _run_isolated(tool: str, plan: _Plan) -> np.ndarray:
    root = Path(__file__).resolve().parents[2]  # the folder holding the cosim package
    env = dict(os.environ)
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([str(root), *paths])
    with tempfile.TemporaryDirectory(prefix="cosim-interop-") as tmp:
        plan_file = Path(tmp) / "plan.json"
        out_file = Path(tmp) / "result.npy"
        plan_file.write_text(plan.to_json())
        # a session of its own, so that processes the tool leaves behind (proxyfmu) can be
        # ended with the worker
        proc = subprocess.Popen(
            [sys.executable, "-m", "cosim.interop.runners", "--worker", tool, str(plan_file),
             str(out_file)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        try:
            stdout, stderr = proc.communicate(timeout=WORKER_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            _end_process_group(proc)
            raise InteropError(f"{tool} worker for {plan.ssp} did not finish within {WORKER_TIMEOUT_S:g} s "
                               "and was stopped") from None
        finally:
            _end_process_group(proc)
        if proc.returncode != 0:
            detail = (stderr.strip() or stdout.strip()).splitlines()[-12:]
            raise InteropError(f"{tool} worker for {plan.ssp} exited with status "
                               f"{proc.returncode}: " + "\n".join(detail))
        return np.load(out_file)


def _end_process_group(proc: subprocess.Popen) -> None:
    """Kill the worker and whatever it started in its session (its process group)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _worker_main(argv: Sequence[str]) -> int:
    tool, plan_file, out_file = argv
    plan = _Plan.from_json(Path(plan_file).read_text())
    try:
        run = {"libcosim": _run_libcosim_here, "ecos": _run_ecos_here}[tool]
        result = run(plan)
    except InteropError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    np.save(out_file, result)
    return 0


def _worker_exit(status: int) -> None:
    """End the worker without interpreter finalization.

    Once the result is saved nothing is left to do, and what finalization would do can
    crash: pythonfmu's library destructors, and a garbage collection of FMU-side Python
    objects after the tool unloaded the FMU libraries (seen with ecos as SIGSEGV in
    Py_FinalizeEx). Neither must fail a run whose result is complete.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--worker":
        _worker_exit(_worker_main(sys.argv[2:]))
    print("usage: python -m cosim.interop.runners --worker TOOL PLAN.json OUT.npy (internal)",
          file=sys.stderr)
    raise SystemExit(2)

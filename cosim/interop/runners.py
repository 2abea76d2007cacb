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
import json
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cosim.interop import ecos, libcosim, toolbox
from cosim.interop.plan import InteropError, Plan, make_plan

__all__ = [
    "InteropError",
    "run_ecos",
    "run_libcosim",
    "run_toolbox",
]


def run_libcosim(ssp_path: str | os.PathLike[str], step: float, stop_time: float,
                 record: Sequence[str] = (), *, isolated: bool = True) -> np.ndarray:
    """Co-simulate an SSP system with libcosim's fixed-step algorithm (libcosimpy).

    ``step`` and ``stop_time`` are seconds (``stop_time`` a whole number of steps; the tool
    gets them as integer nanoseconds). Returns ``steps + 1`` rows, ``time`` exactly ``k*h``.
    Raises :class:`InteropError` if libcosimpy is missing, the system is rejected, a bound
    parameter was not applied or a step fails. See the module docstring for what is
    reported at each communication point.
    """
    plan = make_plan(ssp_path, step, stop_time, record)
    if isolated:
        return _run_isolated("libcosim", plan)
    return libcosim.run_here(plan)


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
    plan = make_plan(ssp_path, step, stop_time, record, parameter_set)
    if parameter_set is None and len(plan.parameter_sets) > 1:
        raise InteropError(f"{plan.ssp} binds parameters in several ParameterSets "
                           f"({', '.join(map(repr, plan.parameter_sets))}); ecos applies one "
                           "named set, so pass parameter_set")
    if isolated:
        return _run_isolated("ecos", plan)
    return ecos.run_here(plan)


def run_toolbox(ssp_path: str | os.PathLike[str], step: float, stop_time: float,
                record: Sequence[str] = (), *, sequential: bool = False, order: Sequence[str] | None = None,
                isolated: bool = True) -> np.ndarray:
    """Co-simulate an SSP system as fmu-manipulation-toolbox's container FMU, run by FMPy.

    The container is built from the system's components, connections and parameter bindings
    (:mod:`cosim.interop.toolbox`); ``sequential`` selects its sequential mode, stepping the
    components in ``order`` (default: the system's). Returns ``steps + 1`` rows, ``time`` as
    FMPy reports it. Raises :class:`InteropError` as :func:`run_libcosim` does.
    """
    plan = make_plan(ssp_path, step, stop_time, record)
    options = {"sequential": bool(sequential), "order": None if order is None else list(order)}
    if isolated:
        return _run_isolated("toolbox", plan, options)
    return toolbox.run_here(plan, **options)


# --------------------------------------------------------------------------------------
# Isolated runs: a fresh Python worker per run


#: Longest a third-party run may take before its worker process is stopped (s).
WORKER_TIMEOUT_S = 1800.0


def _run_isolated(tool: str, plan: Plan, options: dict | None = None) -> np.ndarray:
    root = Path(__file__).resolve().parents[2]  # the folder holding the cosim package
    env = dict(os.environ)
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([str(root), *paths])
    with tempfile.TemporaryDirectory(prefix="cosim-interop-") as tmp:
        plan_file = Path(tmp) / "plan.json"
        out_file = Path(tmp) / "result.npy"
        plan_file.write_text(plan.to_json())
        (Path(tmp) / "options.json").write_text(json.dumps(options or {}))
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
    plan = Plan.from_json(Path(plan_file).read_text())
    options = json.loads((Path(plan_file).parent / "options.json").read_text())
    try:
        run = {"libcosim": libcosim.run_here, "ecos": ecos.run_here, "toolbox": toolbox.run_here}[tool]
        result = run(plan, **options)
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

"""The worker side of a sweep: the cases a worker process runs, in batches, and the system they run on.

Nothing here depends on where the worker runs: :mod:`cosim.studies.local` starts worker
processes of the command's own, :mod:`cosim.studies.on_dask` runs the same batches as Dask
tasks. Either one hands this module the system's archive (:func:`install_system`) before the
first batch. See :mod:`cosim.studies.sweep` for how the pieces fit.
"""

from __future__ import annotations

import os
import tempfile
import time
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

# What a worker runs: imported here, so that worker processes forked from the command start
# with it loaded.
from cosim.engine.master import RunSettings
from cosim.engine.results import write_csv
from cosim.engine.system import System
from cosim.files import atomic_write
from cosim.runs import Outcome, continuous, simulate
from cosim.spiral.summary import summary_record
from cosim.ssp.archive import read_system
from cosim.studies.cases import CONTINUOUS
from cosim.studies.pool import InstancePool
from cosim.studies.store import ID, rows_table
from cosim.studies.shared import FAILED, OK, SweepError, SystemPackage, flatten, metric_columns


def store_package(folder: Path, package: SystemPackage) -> Path:
    """``folder/<digest>.ssp``, written unless it is already there."""
    path = Path(folder) / f"{package.digest}.ssp"
    return path if path.is_file() else atomic_write(path, package.data, durable=False)


#: digest -> the archive's path in this process (see :func:`install_system`).
_SYSTEM_FILES: dict[str, Path] = {}


def install_system(digest: str, path: Path) -> None:
    """Make the archive at ``path`` (the system of sha256 ``digest``) the one this process runs
    the batches of ``digest`` on, and read it now."""
    _SYSTEM_FILES[digest] = Path(path)
    _worker_system(digest)


def uninstall_system(digest: str) -> None:
    """Free the FMU instances of the system ``digest`` in this process (unless its
    interpreter is damaged) and forget it."""
    context = _WORKER_SYSTEMS.pop(digest, None)
    _SYSTEM_FILES.pop(digest, None)
    if context is not None and not context.pool.poisoned:
        context.pool.close()


def installed(digest: str) -> bool:
    return digest in _SYSTEM_FILES


@dataclass(frozen=True)
class CaseJob:
    """What a worker needs to run one case."""

    case_id: str
    system_digest: str
    parameters: Mapping[str, Any]  # fixed and case bindings, component.variable -> value
    step: float
    stop_time: float
    algorithm: str
    keep_results: bool = False
    columns: Mapping[str, Any] = field(default_factory=dict)  # the case's own table columns (values, labels)
    interfaces: Mapping[str, str] = field(default_factory=dict)  # RunSettings.interfaces
    integration: Any = None  # RunSettings.integration (None: the default)


@dataclass
class CaseOutcome:
    row: dict[str, Any]  # case id, status, error, the summary metrics, elapsed_s, worker
    results_csv: bytes | None = None  # zlib-compressed results.csv, if asked for
    summary: dict[str, Any] | None = None
    poisoned: bool = False  # the worker process must run nothing more (see InstancePool.poisoned)


@dataclass(frozen=True)
class BatchJob:
    """Cases a worker runs one after the other, and the schema of their rows."""

    cases: tuple[CaseJob, ...]
    schema: pa.Schema


@dataclass
class BatchOutcome:
    table: pa.Table  # one row per case run, in the batch's order
    kept: dict[str, tuple[bytes | None, dict[str, Any] | None]]  # case id -> (results.csv, summary)
    unrun: tuple[str, ...] = ()  # case ids left unrun because the worker's interpreter is damaged
    poisoned: bool = False
    worker: str = ""


@dataclass
class _WorkerSystem:
    system: System  # with its components' interfaces, read once in this process
    pool: InstancePool
    #: the bound names and value types the pre-flight check passed for (see :func:`_binding_key`)
    checked: set[tuple[tuple[str, str], ...]] = field(default_factory=set)
    order: list[str] | None = None  # the execution order (the same for every parameter set)


#: digest -> the system read once in this process, with its instance pool.
_WORKER_SYSTEMS: dict[str, _WorkerSystem] = {}


def _worker_system(digest: str) -> _WorkerSystem:
    if digest in _WORKER_SYSTEMS:
        return _WORKER_SYSTEMS[digest]
    path = _SYSTEM_FILES.get(digest)
    if path is None or not path.is_file():
        raise SweepError(f"system {digest[:16]} was not shipped to this worker process (pid {os.getpid()})")
    _WORKER_SYSTEMS[digest] = _WorkerSystem(read_system(path).with_interfaces(), InstancePool())
    return _WORKER_SYSTEMS[digest]


def _binding_key(parameters: Mapping[str, Any]) -> tuple[tuple[str, str], ...]:
    """What the pre-flight check of a system with these bindings depends on: the bound names
    and the Python types of their values (a binding's value is checked only for its type)."""
    return tuple(sorted((name, type(value).__name__) for name, value in parameters.items()))


def poisoned() -> bool:
    """Whether an FMU left this process's interpreter unable to run more cases
    (:attr:`~cosim.studies.pool.InstancePool.poisoned`)."""
    return any(ws.pool.poisoned for ws in _WORKER_SYSTEMS.values())


def _simulate(job: CaseJob, progress: Callable[[float], None] | None = None) -> Outcome:
    """One co-simulation case on this worker (:func:`cosim.runs.simulate`), its instances from the
    pool; ``progress`` is called with the time reached now and then."""
    context = _worker_system(job.system_digest)
    try:
        key = _binding_key(job.parameters)
        check = key not in context.checked
        outcome = simulate(context.system.with_parameters(job.parameters),
                           RunSettings(step=job.step, stop_time=job.stop_time, algorithm=job.algorithm,
                                       interfaces=dict(job.interfaces),
                                       **({"integration": job.integration} if job.integration else {})),
                           instance_factory=context.pool, check=check, order=context.order,
                           progress=progress)
        context.checked.add(key)
        context.order = outcome.order
        return outcome
    finally:
        context.pool.settle()


def job_steps(job: CaseJob) -> int:
    """The communication steps of a case, as the command counts them for its batches
    (:func:`cosim.studies.sweep.case_steps`)."""
    return max(1, round(job.stop_time / job.step))


def run_case(job: CaseJob, worker: str = "", progress: Callable[[int], None] | None = None) -> CaseOutcome:
    """Run one case on the worker named ``worker`` and summarise it; ``progress`` is called with
    the steps done now and then. Every error of the case itself (a bad value, an FMU that fails,
    a diverging run) is the case's result, recorded with its message."""
    started = time.perf_counter()
    result, error, summary, missing = None, None, None, ()
    try:
        if job.algorithm == CONTINUOUS:
            result, error, summary = continuous(job.parameters, stop_time=job.stop_time, step=job.step)
        else:
            report = None
            if progress is not None:
                start, total = _worker_system(job.system_digest).system.start_time, job_steps(job)

                def report(t: float) -> None:
                    progress(min(total, max(0, round((t - start) / job.step))))
            outcome = _simulate(job, report)
            result, error, summary, missing = outcome.run.result, outcome.error, outcome.summary, outcome.missing
    except Exception as exc:  # the task boundary: whatever stopped the case is its recorded error
        error = str(exc).strip() or type(exc).__name__
    row = {ID: job.case_id, **job.columns, "status": OK if error is None else FAILED, "error": error}
    row.update(dict.fromkeys(metric_columns()))
    row.update(stop_time_s=float(job.stop_time), step_s=float(job.step), algorithm=job.algorithm, steps=0,
               wall_time_s=0.0, loop=None)
    if summary is not None:
        row.update(flatten(summary))
        if missing and error is None:
            row["error"] = f"no metrics: the system has no {', '.join(missing)}"
        summary = summary_record(summary, status="completed" if error is None else "failed", error=error)
    csv = None
    if job.keep_results and result is not None:
        fd, tmp = tempfile.mkstemp(prefix="auv_cosim_case_", suffix=".csv")
        os.close(fd)
        try:
            write_csv(result, tmp)
            csv = zlib.compress(Path(tmp).read_bytes(), 1)
        finally:
            os.unlink(tmp)
    row["elapsed_s"] = time.perf_counter() - started
    row["worker"] = worker or f"pid {os.getpid()}"
    return CaseOutcome(row, csv, summary, poisoned())


def run_batch(batch: BatchJob, worker: str = "", progress: Callable[[int], None] | None = None) -> BatchOutcome:
    """Run the cases of ``batch`` in order on the worker named ``worker``; their rows as one
    table of ``batch.schema``. ``progress`` is called with the communication steps of the batch
    done so far, now and then (when each case ends, and as the master reports its progress). A
    case that leaves the interpreter damaged ends the batch: the cases after it are returned
    unrun, and the outcome says ``poisoned``."""
    worker = worker or f"pid {os.getpid()}"
    rows, kept = [], {}
    poisoned = False
    done = 0
    for job in batch.cases:
        within = None if progress is None else (lambda steps, before=done: progress(before + steps))
        outcome = run_case(job, worker, within)
        done += job_steps(job)
        if progress is not None:
            progress(done)
        rows.append(outcome.row)
        if job.keep_results and (outcome.results_csv is not None or outcome.summary is not None):
            kept[job.case_id] = (outcome.results_csv, outcome.summary)
        if outcome.poisoned:
            poisoned = True
            break
    unrun = tuple(job.case_id for job in batch.cases[len(rows):])
    return BatchOutcome(rows_table(rows, batch.schema), kept, unrun, poisoned, worker)


__all__ = ["BatchJob", "BatchOutcome", "CaseJob", "CaseOutcome", "install_system", "installed",
           "job_steps", "poisoned", "run_batch", "run_case", "store_package", "uninstall_system"]

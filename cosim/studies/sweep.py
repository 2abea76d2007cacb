"""Studies at scale: the cases of a sweep in batches on worker processes, and the table of their results.

Each case is one run as ``auv-cosim run`` makes it (:func:`cosim.runs.simulate`) or, for the
algorithm :data:`~cosim.studies.cases.CONTINUOUS`, one continuous-time run. :func:`run_sweep`
hands batches of cases to the command's own worker processes (:mod:`cosim.studies.local`) or to
a Dask cluster (:mod:`cosim.studies.on_dask`) through one driver (:func:`_run_batches`); a worker
runs them (:mod:`cosim.studies.worker`), and every finished batch is kept at once
(:mod:`cosim.studies.store`), so a rerun runs only the cases it lacks. How the cases are
batched, how workers reuse instances and what happens when one fails or dies:
``docs/sweeps.md``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import threading
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
from tqdm import tqdm

from cosim.engine.params import settable_parameter_kinds
from cosim.engine.system import System
from cosim.errors import CosimError
from cosim.files import FolderLock, atomic_write
from cosim.spiral.summary import TRANSIENT_END_S, write_summary
from cosim.ssp.archive import read_system
from cosim.studies.cases import Case, SweepSettings, check_steps, unique_cases
from cosim.studies.shared import FAILED, OK, SYSTEM_FILE, SweepError, SystemPackage, flatten, metric_columns
from cosim.studies.store import ID, CaseStore, rows_table, schema_for
from cosim.version import package_version

# deferred, for the start-up of a rerun with nothing to run: the executors
# (cosim.studies.local, cosim.studies.on_dask with Dask) and what a worker runs
# (cosim.studies.worker, the master), imported when there is something to run

# deferred below: cosim.spiral.continuous (scipy), for the continuous-time cases only

#: Files of a sweep folder.
MANIFEST = "sweep.json"
RESULTS_DIR = "results"


#: Communication steps a batch of cases aims at (about a quarter of a second of the spiral's
#: loop): a 300-s case at h = 0.05 s is a batch of its own, 1-s cases go 250 to a batch.
BATCH_STEPS = 5000

#: Where the cases run by default (see the module doc): the command's own worker processes
#: ("local") or a local Dask cluster ("dask"); with a scheduler address, on that cluster.
EXECUTORS = ("local", "dask")


# ============================================================================ the system


# ============================================================================ the table's columns


# ============================================================================ the sweep (client side)


@dataclass
class SweepReport:
    folder: Path
    rows: list[dict[str, Any]]  # the sweep's cases in their order (finished ones)
    total: int  # cases in the sweep
    skipped: int  # finished before this run
    ran: int  # finished by this run
    failed: int  # failed cases in the table
    interrupted: bool
    wall_time_s: float
    workers: int

    @property
    def complete(self) -> bool:
        return len(self.rows) == self.total


def study_system(system_path: Path, study: str, *, stop_time: float, steps: Sequence[float],
                 needs: Sequence[str] = (), steady: bool = False, step_option: str = "--step",
                 ) -> tuple[System, dict[str, dict[str, str]]]:
    """The system a built-in study runs, with what ``--param`` may set in it ({component:
    {variable: FMI type}}), after the checks every study makes: each of ``steps`` (the option
    ``step_option``) divides the run into whole steps with cases that fit in memory, the system has the parameters the study ``needs``, and with ``steady`` the
    run reaches the steady state its metrics are measured in."""
    if steady and stop_time < TRANSIENT_END_S:
        raise CosimError(f"the {study} study measures after {TRANSIENT_END_S:g} s: the stop time must be "
                         f"at least that, got {stop_time:g} s")
    system = read_system(system_path).with_interfaces()
    check_steps(system, stop_time, steps, step_option)
    kinds = settable_parameter_kinds(system)
    missing = [name for name in needs if name.partition(".")[2] not in kinds.get(name.partition(".")[0], {})]
    if missing:
        raise CosimError(f"the system lacks the parameters {', '.join(missing)} that the {study} study sets")
    return system, kinds


@dataclass
class Study:
    """What a built-in study made of its sweep: the study's table (rows and text) and its files."""

    report: SweepReport
    rows: list[dict[str, Any]]
    text: str
    table_path: Path
    figure_path: Path | None

    @classmethod
    def written(cls, report: SweepReport, rows: list[dict[str, Any]], text: str, table_path: Path,
                figure_path: Path | None) -> Study:
        """The study, after writing its text into ``summary.txt`` beside its table."""
        atomic_write(table_path.parent / "summary.txt", text + "\n")
        return cls(report, rows, text, table_path, figure_path)


def _check_manifest(folder: Path, settings: SweepSettings, names: Sequence[str]) -> None:
    path = folder / MANIFEST
    identity = settings.identity()
    if path.is_file():
        old = json.loads(path.read_text(encoding="utf-8"))
        differ = [k for k in identity if old.get("settings", {}).get(k) != identity[k]]
        if differ:
            detail = "; ".join(f"{k}: {old.get('settings', {}).get(k)!r} there, {identity[k]!r} now" for k in differ)
            raise SweepError(f"{folder} holds a sweep with other settings ({detail}); "
                             f"give another --out or remove the folder")
        names = list(dict.fromkeys([*old.get("names", []), *names]))
    text = json.dumps({"settings": identity, "names": list(names), "version": package_version()}, indent=2)
    atomic_write(path, text + "\n")


def _write_case_results(folder: Path, case_id: str, csv: bytes | None, summary: Mapping[str, Any] | None) -> None:
    target = folder / RESULTS_DIR / case_id
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{case_id}-", dir=target.parent))
    try:
        if csv is not None:
            (staging / "results.csv").write_bytes(zlib.decompress(csv))
        if summary is not None:
            write_summary(summary, staging / "summary.json")
        if target.exists():
            shutil.rmtree(target)
        os.replace(staging, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def column_types(names: Sequence[str], kinds: Mapping[str, str], metrics: Sequence[str] = ()) -> dict[str, Any]:
    """The Arrow type of each column of a sweep's table (varied names by their FMI type;
    ``metrics``: further metric columns, floats)."""
    arrow = {"Real": pa.float64(), "Integer": pa.int64(), "Enumeration": pa.int64(), "Boolean": pa.bool_(),
             "String": pa.string()}
    types = {ID: pa.string(), "status": pa.string(), "error": pa.string(), "algorithm": pa.string(),
             "steps": pa.int64(), "loop": pa.string(), "worker": pa.string(), "elapsed_s": pa.float64()}
    for name in names:
        if name in kinds:
            types[name] = arrow.get(kinds[name], pa.float64())
    for name in (*metric_columns(), *metrics):
        types.setdefault(name, pa.float64())
    return types


def table_columns(names: Sequence[str], metrics: Sequence[str] = ()) -> list[str]:
    """The columns of a sweep's table, in order (``metrics``: further metric columns, after the others)."""
    return [ID, *names, "status", "error", *metric_columns(), *metrics, "elapsed_s", "worker"]


def resolve_executor(workers: int | None, scheduler: str | None, executor: str | None) -> str:
    """The executor (one of :data:`EXECUTORS`) that ``run_sweep`` uses with these arguments;
    :class:`SweepError` naming the option (``--workers``, ``--scheduler``, ``--executor``) that no
    sweep can use."""
    if workers is not None and workers < 1:
        raise SweepError(f"--workers {workers}: expected 1 or more worker processes")
    if executor is not None and executor not in EXECUTORS:
        raise SweepError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    if scheduler and executor not in (None, "dask"):
        raise SweepError(f"--scheduler {scheduler} runs the sweep on Dask, not on {executor!r} workers: "
                         f"leave out --executor {executor}")
    return executor or ("dask" if scheduler else "local")


def _start_workers(package: SystemPackage, executor: str, workers: int | None, scheduler: str | None, wanted: int,
                   before_start: Callable[[], None]):
    """The executor of a sweep (see the module doc), its workers up."""
    n = max(1, min(workers or os.cpu_count() or 1, wanted))
    if executor == "local":
        from cosim.studies.local import LocalWorkers

        return LocalWorkers(package, n, before_start)
    from cosim.studies.on_dask import DaskWorkers

    return DaskWorkers(package, n, scheduler)


def case_steps(case: Case, settings: SweepSettings) -> int:
    """The communication steps of a case (for the size of batches)."""
    return max(1, round(settings.stop_time / case.step(settings)))


def batches(case_ids: Sequence[str], steps: Mapping[str, int], workers: int,
            target_steps: int = BATCH_STEPS) -> list[list[str]]:
    """``case_ids`` cut into consecutive batches (see the module doc): each about
    ``target_steps`` steps (one case at least), none larger than the cases still to come over
    twice the number of workers."""
    out, k, n = [], 0, len(case_ids)
    while k < n:
        limit = max(1, math.ceil((n - k) / (2 * max(workers, 1))))
        batch, total = [], 0
        while k < n and len(batch) < limit and (not batch or total + steps[case_ids[k]] <= target_steps):
            batch.append(case_ids[k])
            total += steps[case_ids[k]]
            k += 1
        out.append(batch)
    return out


def run_sweep(package: SystemPackage, cases: Sequence[Case], settings: SweepSettings, folder: Path, *,
              kinds: Mapping[str, str] | None = None, workers: int | None = None, scheduler: str | None = None,
              executor: str | None = None, keep_results: bool = False, retry_failed: bool = False,
              progress: bool = True, on_case: Callable[[dict[str, Any]], None] | None = None,
              batch_steps: int = BATCH_STEPS, background: Callable[[], None] | None = None,
              metrics: Sequence[str] = ()) -> SweepReport:
    """Run the ``cases`` of a sweep into ``folder`` (see the module doc); returns what it did.

    ``kinds`` gives the FMI type of each varied name (for the table's column types);
    ``workers`` the number of local worker processes (default: one per core), ``scheduler`` the
    address of an existing Dask cluster to use instead; ``executor`` ("local" or "dask", see
    :data:`EXECUTORS`) where local workers run (default "local"; "dask" with a scheduler);
    ``keep_results`` keeps each case's ``results.csv`` (a finished case that lacks it is run
    again); ``retry_failed`` runs failed cases again; ``on_case`` is called with each new row;
    ``batch_steps`` sizes the batches; ``background`` is work of the caller's for the time the
    cases run (importing what its report needs, say): it runs in a thread started once the
    workers are up (so never while local workers are forked) and joined before a worker is
    started anew and before this returns. ``metrics``: metric columns the table keeps besides
    :func:`metric_columns` (a mission's, :func:`cosim.studies.shared.mission_metric_columns`).
    A KeyboardInterrupt stops the sweep cleanly: finished cases are kept, and the report says
    ``interrupted``.
    """
    if settings.system_digest != package.digest:
        raise SweepError("the settings name another system than the package given")
    executor = resolve_executor(workers, scheduler, executor)
    started = time.perf_counter()
    folder = Path(folder)
    lock = FolderLock(folder, "sweep")
    try:
        by_id = unique_cases(cases, settings)
        names = list(dict.fromkeys(n for c in by_id.values() for n in (*c.labels, *c.values)))
        _check_manifest(folder, settings, names)
        if not (folder / SYSTEM_FILE).is_file():
            atomic_write(folder / SYSTEM_FILE, package.data)
        types = column_types(names, kinds or {}, metrics)
        store = CaseStore(folder, types)
        store.load()
        order = list(by_id)

        def finished(case_id: str) -> bool:
            status = store.status.get(case_id, False)
            if status is False or (retry_failed and status != OK):
                return False
            return not (keep_results and status == OK and not (folder / RESULTS_DIR / case_id).is_dir())

        todo = [i for i in order if not finished(i)]
        tally = _Tally(skipped=len(order) - len(todo))
        try:
            if todo:
                sample = [dict(by_id[i].labels) | dict(by_id[i].values) for i in todo[:1000]]
                schema = schema_for(table_columns(names, metrics), types, sample)
                _run_batches(package, settings, by_id, todo, schema, folder, store, tally, order=order, names=names,
                             executor=executor, workers=workers, scheduler=scheduler, keep_results=keep_results,
                             progress=progress, on_case=on_case, batch_steps=batch_steps, background=background)
        except KeyboardInterrupt:
            tally.interrupted = True
        finally:
            store.write_table(order=order, column_order=names)
        table = store.table(order=order, column_order=names)
        wanted = set(order)
        rows = [r for r in table.to_pylist() if r[ID] in wanted]
    finally:
        lock.release()
    return SweepReport(folder, rows, len(order), tally.skipped, tally.ran, sum(r.get("status") != OK for r in rows),
                       tally.interrupted, time.perf_counter() - started, tally.workers)


@dataclass
class _Tally:
    skipped: int = 0
    ran: int = 0
    workers: int = 0
    interrupted: bool = False


class _Bar(tqdm):
    """The progress bar, without tqdm's monitor thread: a worker process may be forked while
    the bar runs (to replace one), and a fork must not happen while another thread runs."""

    monitor_interval = 0


def _run_batches(package: SystemPackage, settings: SweepSettings, by_id: Mapping[str, Case], todo: Sequence[str],
                 schema: pa.Schema, folder: Path, store: CaseStore, tally: _Tally, *, order: Sequence[str],
                 names: Sequence[str], executor: str, workers: int | None, scheduler: str | None,
                 keep_results: bool, progress: bool, on_case: Callable[[dict[str, Any]], None] | None,
                 batch_steps: int, background: Callable[[], None] | None = None) -> None:
    """Submit the ``todo`` cases in batches, record each batch as it finishes, always close
    what was opened."""
    # imported before local workers are forked, so that they start with it loaded
    from cosim.studies.worker import BatchJob, BatchOutcome, CaseJob

    def job(case_id: str) -> CaseJob:
        case = by_id[case_id]
        return CaseJob(case_id, package.digest, {**settings.fixed, **case.parameters()}, case.step(settings),
                       settings.stop_time, case.algorithm_of(settings), keep_results,
                       {**dict(case.labels), **dict(case.values)}, dict(settings.interfaces), settings.integration)

    helper = threading.Thread(target=background, name="auv-cosim-sweep-background", daemon=True)

    def quiet() -> None:  # no thread of ours may be mid-import while a worker is forked
        if helper.is_alive():
            helper.join()

    pool = _start_workers(package, executor, workers, scheduler, len(todo), quiet)
    tally.workers = pool.workers
    bar = _Bar(total=len(order), initial=tally.skipped, unit="case", desc="sweep", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    again = set(todo)
    failed = sum(store.status.get(i) != OK for i in order if i in store.status and i not in again)
    outstanding: dict[str, tuple[str, ...]] = {}  # batch key -> its case ids
    try:
        steps = {i: case_steps(by_id[i], settings) for i in todo}
        serial = 0

        def submit(ids: Sequence[str]) -> None:
            nonlocal serial
            serial += 1
            key = f"auv-cosim-batch-{serial}-{ids[0]}"
            outstanding[key] = tuple(ids)
            pool.submit(key, BatchJob(tuple(job(i) for i in ids), schema))

        for ids in batches(todo, steps, tally.workers, batch_steps):
            submit(ids)
        if background is not None:
            helper.start()
        while outstanding:
            key, outcome = pool.next_result()
            ids = outstanding.pop(key)
            if isinstance(outcome, BaseException):  # the batch was lost (workers died running it)
                if len(ids) > 1:  # find the case at fault: run them one by one
                    for case_id in ids:
                        submit([case_id])
                    continue
                outcome = BatchOutcome(rows_table([_lost_row(ids[0], by_id[ids[0]], settings, outcome)], schema), {})
            for case_id, (csv, summary) in outcome.kept.items():
                _write_case_results(folder, case_id, csv, summary)
            store.append(outcome.table, order=order, column_order=names)
            tally.ran += outcome.table.num_rows
            failed += outcome.table.num_rows - outcome.table.column("status").to_pylist().count(OK)
            bar.set_postfix(failed=failed, refresh=False)
            bar.update(outcome.table.num_rows)
            if on_case is not None:
                for row in outcome.table.to_pylist():
                    on_case(row)
            if outcome.unrun:
                submit(list(outcome.unrun))
            if outcome.poisoned:
                quiet()
                pool.restart(outcome.worker)
    finally:
        quiet()
        bar.close()
        pool.close()


def _lost_row(case_id: str, case: Case, settings: SweepSettings, exc: BaseException) -> dict[str, Any]:
    row = {ID: case_id, **dict(case.labels), **dict(case.values), "status": FAILED,
           "error": f"the case's task was lost: {type(exc).__name__}: {exc}"}
    row.update(dict.fromkeys(metric_columns()))
    row.update(stop_time_s=float(settings.stop_time), step_s=case.step(settings), algorithm=case.algorithm_of(settings),
               steps=0)
    return row


__all__ = [
    "BATCH_STEPS",
    "SweepError",
    "SweepReport",
    "SystemPackage",
    "batches",
    "column_types",
    "flatten",
    "metric_columns",
    "resolve_executor",
    "run_sweep",
    "table_columns",
]

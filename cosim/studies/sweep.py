"""Studies at scale: the cases of a sweep as Dask tasks, and the table of their results.

Each case is one co-simulation as ``auv-cosim run`` does it (or, for the algorithm
``reference``, one continuous-time reference run as ``auv-cosim reference`` does it).

Where the cases run
    By default on a :class:`distributed.LocalCluster` of worker *processes* with one thread
    each (pythonfmu FMUs share one Python interpreter per process, so threads give nothing:
    ``docs/fmi-notes.md``, "One interpreter per process").
    On Linux the worker processes are forked from the client after it has imported what a
    worker needs, which starts them in a fraction of the time fresh interpreters take. With a
    scheduler address the cases run on that existing cluster, unchanged.

Tasks are batches of cases
    One Dask task runs a batch of cases one after the other and returns their rows as one
    Arrow table (the summary of each case is computed on the worker, in the flattened form
    the table keeps), so the scheduler, the network and the client see one round trip per
    batch, not per case. Batches hold about :data:`BATCH_STEPS` communication steps (one case
    at least), and shrink towards the end of the sweep (guided scheduling: a batch is at most
    the remaining cases over twice the number of workers), so that the workers finish together.
    A worker that joins mid-sweep takes the next batches the scheduler holds.

How the FMUs get to the workers
    Never through a shared disk: the system is one ``.ssp`` archive (its FMUs inside), sent
    to every worker by a worker plugin (:class:`SystemFiles`, registered under a name keyed
    by the archive's sha256) that writes it into the worker's local directory and reads it
    there. The scheduler keeps the plugin, so a worker that joins or is restarted mid-sweep
    gets it too. Tasks carry only the digest and the cases' values.

How workers reuse what they can
    A worker process reads the archive and the model descriptions once per system and keeps
    one :class:`~cosim.studies.pool.InstancePool`: every case after the first resets the
    instances of the previous case (``fmi2Reset``) instead of instantiating new ones; only an
    instance that failed is freed and replaced. The pre-flight check of the system runs once
    per set of bound names and value types (what it depends on besides the system), not once
    per case.

A worker whose FMU failed fatally
    The case is recorded as failed with its message, and the worker replaces the abandoned
    instance by a fresh one at once. If that instantiation fails, the worker's interpreter is
    damaged (seen with pythonfmu 0.7.0 before the adapters balanced its reference counting:
    every later instantiation failed in findClass): the worker returns the rest of its batch
    unrun and hands any further task back to the scheduler (``Reschedule``); the client runs
    the rest elsewhere and restarts the worker through its nanny (a worker without a nanny is
    retired instead).

Where the code lives
    This module is the command's side; :mod:`cosim.studies.worker` the workers' (the plugin,
    the jobs, :func:`~cosim.studies.worker.run_batch`). The command imports the latter, and
    Dask, only when it starts a cluster, so a rerun with nothing to run starts in the time it
    takes to read the table.

What is kept
    See :mod:`cosim.studies.store`: each finished batch is one Parquet part file, durable
    before the next batch is looked at; ``DIR/cases.parquet`` is the consolidated table. Case
    ids hash all that decides a result, so a rerun runs only the cases it lacks. A worker
    killed mid-batch makes the scheduler run that batch again elsewhere; its rows are written
    once, by the client. A batch that kills workers repeatedly is split into single cases, so
    that only the case at fault is recorded as failed.
"""

from __future__ import annotations

import fcntl
import json
import logging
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

from cosim.files import atomic_write
from cosim.spiral.summary import write_summary
from cosim.studies.cases import Case, SweepSettings, unique_cases
from cosim.studies.shared import FAILED, OK, SYSTEM_FILE, SweepError, SystemPackage, flatten, metric_columns
from cosim.studies.store import ID, CaseStore, rows_table, schema_for
from cosim.version import package_version

# deferred, for the start-up of a rerun with nothing to run: Dask, the master and the
# worker side (cosim.studies.worker), imported when a cluster is started

# deferred below: cosim.spiral.reference (scipy), for the reference cases only

#: Files of a sweep folder.
MANIFEST = "sweep.json"
RESULTS_DIR = "results"
LOCK_FILE = ".sweep.lock"


#: Communication steps a batch of cases aims at (about a quarter of a second of the spiral's
#: loop): a 300-s case at h = 0.05 s is a batch of its own, 1-s cases go 250 to a batch.
BATCH_STEPS = 5000

#: How worker processes of the local cluster are started: forked from the client where that is
#: safe (Linux), fresh interpreters elsewhere.
LOCAL_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"

#: Dask settings of the local cluster: forked workers (above), and as little periodic work as
#: a cluster of single-threaded workers allows, since on a machine whose cores all run cases each
#: such callback takes its time from a case (measured on 2 cores, 48 cases of 300 s, with the
#: profiler off: Dask's own threads took 6.2 % of a core in the command's process and 2.6 % in
#: each worker, 5.0 % and 1.3 % with these): the statistical profiler samples the task thread
#: every 10 ms and takes the GIL from the loop; the event loops' health check ("tick", which
#: only logs) runs every 20 ms in the scheduler, in each nanny and in each worker; the system
#: monitor and the memory checks read /proc several times a second; the active memory manager
#: scans the cluster's data every 2 s, where a sweep keeps none (each batch's table is released
#: once it is written).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.multiprocessing-method": LOCAL_START_METHOD,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.active-memory-manager.start": False,
}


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


def column_types(names: Sequence[str], kinds: Mapping[str, str]) -> dict[str, Any]:
    """The Arrow type of each column of a sweep's table (varied names by their FMI type)."""
    arrow = {"Real": pa.float64(), "Integer": pa.int64(), "Enumeration": pa.int64(), "Boolean": pa.bool_(),
             "String": pa.string()}
    types = {ID: pa.string(), "status": pa.string(), "error": pa.string(), "algorithm": pa.string(),
             "steps": pa.int64(), "loop": pa.string(), "worker": pa.string(), "elapsed_s": pa.float64()}
    for name in names:
        if name in kinds:
            types[name] = arrow.get(kinds[name], pa.float64())
    for name in metric_columns():
        types.setdefault(name, pa.float64())
    return types


def table_columns(names: Sequence[str]) -> list[str]:
    """The columns of a sweep's table, in order."""
    return [ID, *names, "status", "error", *metric_columns(), "elapsed_s", "worker"]


def _open_client(workers: int | None, scheduler: str | None, wanted: int):
    """(client, cluster or None, worker count): a LocalCluster of processes, or the cluster
    at ``scheduler``."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            client.close()
            raise SweepError(f"the Dask cluster at {scheduler} has no workers (waited 60 s)") from None
        return client, None, sum(client.nthreads().values())
    n = workers or os.cpu_count() or 1
    n = max(1, min(n, wanted))
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster, n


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


class _FolderLock:
    """An exclusive lock on a sweep folder while a sweep writes it."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / LOCK_FILE
        self.handle = open(self.path, "a+")
        try:
            fcntl.flock(self.handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.handle.close()
            raise SweepError(f"another sweep is writing {folder} (it holds {self.path}); wait for it to end "
                             f"or give another --out") from None

    def release(self) -> None:
        fcntl.flock(self.handle, fcntl.LOCK_UN)
        self.handle.close()


def run_sweep(package: SystemPackage, cases: Sequence[Case], settings: SweepSettings, folder: Path, *,
              kinds: Mapping[str, str] | None = None, workers: int | None = None, scheduler: str | None = None,
              keep_results: bool = False, retry_failed: bool = False, progress: bool = True,
              on_case: Callable[[dict[str, Any]], None] | None = None,
              batch_steps: int = BATCH_STEPS, background: Callable[[], None] | None = None) -> SweepReport:
    """Run the ``cases`` of a sweep into ``folder`` (see the module doc); returns what it did.

    ``kinds`` gives the FMI type of each varied name (for the table's column types);
    ``workers`` the size of the local cluster (default: one per core), ``scheduler`` the
    address of an existing cluster to use instead; ``keep_results`` keeps each case's
    ``results.csv`` (a finished case that lacks it is run again); ``retry_failed`` runs failed
    cases again; ``on_case`` is called with each new row; ``batch_steps`` sizes the batches;
    ``background`` is work of the caller's for the time the cases run (importing what its report
    needs, say): it runs in a thread started once the workers are up (never while the local
    cluster forks them) and joined before a worker is restarted and before this returns. A
    KeyboardInterrupt stops the sweep cleanly: finished cases are kept, and the report says
    ``interrupted``.
    """
    if settings.system_digest != package.digest:
        raise SweepError("the settings name another system than the package given")
    started = time.perf_counter()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = _FolderLock(folder)
    try:
        by_id = unique_cases(cases, settings)
        names = list(dict.fromkeys(n for c in by_id.values() for n in (*c.labels, *c.values)))
        _check_manifest(folder, settings, names)
        if not (folder / SYSTEM_FILE).is_file():
            atomic_write(folder / SYSTEM_FILE, package.data)
        types = column_types(names, kinds or {})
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
                schema = schema_for(table_columns(names), types, sample)
                _run_on_dask(package, settings, by_id, todo, schema, folder, store, tally, order=order, names=names,
                             workers=workers, scheduler=scheduler, keep_results=keep_results, progress=progress,
                             on_case=on_case, batch_steps=batch_steps, background=background)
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


def _run_on_dask(package: SystemPackage, settings: SweepSettings, by_id: Mapping[str, Case], todo: Sequence[str],
                 schema: pa.Schema, folder: Path, store: CaseStore, tally: _Tally, *, order: Sequence[str],
                 names: Sequence[str], workers: int | None, scheduler: str | None, keep_results: bool,
                 progress: bool, on_case: Callable[[dict[str, Any]], None] | None, batch_steps: int,
                 background: Callable[[], None] | None = None) -> None:
    """Submit the ``todo`` cases in batches, record each batch as it finishes, always close
    what was opened."""
    from distributed import as_completed

    # imported before the local cluster forks its workers, so that they start with it loaded
    from cosim.studies.worker import BatchJob, BatchOutcome, CaseJob, SystemFiles, run_batch

    def job(case_id: str) -> CaseJob:
        case = by_id[case_id]
        return CaseJob(case_id, package.digest, {**settings.fixed, **case.parameters()}, case.step(settings),
                       settings.stop_time, case.algorithm_of(settings), keep_results,
                       {**dict(case.labels), **dict(case.values)})

    client, cluster, tally.workers = _open_client(workers, scheduler, len(todo))
    plugin = SystemFiles(package, os.getpid() if cluster is not None else None)
    bar = tqdm(total=len(order), initial=tally.skipped, unit="case", desc="sweep", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    again = set(todo)
    failed = sum(store.status.get(i) != OK for i in order if i in store.status and i not in again)
    pending = as_completed()
    helper = None
    outstanding: dict[str, tuple[Any, tuple[str, ...]]] = {}  # task key -> (future, its case ids)
    try:
        client.register_plugin(plugin, name=plugin.name)
        steps = {i: case_steps(by_id[i], settings) for i in todo}
        serial = 0

        def submit(ids: Sequence[str]) -> None:
            nonlocal serial
            serial += 1
            future = client.submit(run_batch, BatchJob(tuple(job(i) for i in ids), schema),
                                   key=f"auv-cosim-batch-{serial}-{ids[0]}", pure=False)
            outstanding[future.key] = (future, tuple(ids))
            pending.add(future)

        for ids in batches(todo, steps, tally.workers, batch_steps):
            submit(ids)
        helper = threading.Thread(target=background, name="auv-cosim-sweep-background", daemon=True)
        if background is not None:
            helper.start()
        for future in pending:
            _, ids = outstanding.pop(future.key)
            try:
                outcome = future.result()
            except Exception as exc:  # the task was lost (e.g. KilledWorker after repeated crashes)
                future.release()
                if len(ids) > 1:  # find the case at fault: run them one by one
                    for case_id in ids:
                        submit([case_id])
                    continue
                outcome = BatchOutcome(rows_table([_lost_row(ids[0], by_id[ids[0]], settings, exc)], schema), {})
            future.release()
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
                if helper.is_alive():  # a restart forks the worker again: no thread may be mid-import
                    helper.join()
                _restart_worker(client, outcome.worker)
    finally:
        if helper is not None and helper.is_alive():
            helper.join()
        bar.close()
        for future, _ in outstanding.values():
            future.cancel()
        try:
            client.unregister_worker_plugin(plugin.name)
        except (ValueError, KeyError, OSError, TimeoutError):  # never registered, or the cluster is gone
            pass
        client.close()
        if cluster is not None:
            cluster.close()


def _restart_worker(client, address: str) -> None:
    """Restart a worker whose FMU interpreter failed fatally (through its nanny); retire it
    where that is impossible, unless it is the last one."""
    try:
        status = client.restart_workers([address], timeout=120, raise_for_error=False).get(address)
    except Exception as exc:  # no nanny, or the worker is already gone
        status = f"{type(exc).__name__}: {exc}"
    if status == "OK":
        return
    workers = client.nthreads()
    if address in workers and len(workers) > 1:
        client.retire_workers([address], close_workers=True)
        print(f"auv-cosim sweep: worker {address} had a fatal FMU error and could not be restarted "
              f"({status}); retired it", file=sys.stderr)
    elif address in workers:
        raise SweepError(f"the only worker, {address}, had a fatal FMU error and could not be restarted "
                         f"({status}); start the Dask workers with a nanny")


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
    "run_sweep",
    "table_columns",
]

"""Sweeps on Dask: an existing cluster (``--scheduler``) or a local Dask cluster (``--executor dask``).

:class:`DaskWorkers` is the executor :func:`cosim.studies.sweep.run_sweep` drives (the interface
of :class:`cosim.studies.local.LocalWorkers`): each batch of cases is one Dask task running
:func:`run_batch_on_dask`. The system reaches the workers as one ``.ssp`` archive sent by a worker
plugin (:class:`SystemFiles`), never through a shared disk; a poisoned worker hands its tasks
back (``Reschedule``) and is restarted through its nanny (:func:`restart_worker`). Imported only
when a sweep runs on Dask. Details: ``docs/sweeps.md``, "On an existing Dask cluster".
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import dask
from distributed import Client, LocalCluster, Reschedule, as_completed, get_worker
from distributed.diagnostics.plugin import WorkerPlugin

from cosim.studies.local import LOCAL_START_METHOD
from cosim.studies.shared import SweepError, SystemPackage
from cosim.studies.worker import (BatchJob, BatchOutcome, install_system, installed, poisoned, run_batch,
                                  store_package, uninstall_system)

#: Folder of the shipped systems inside a worker's local directory.
SYSTEMS_DIR = "auv-cosim-systems"

#: Dask settings of the local Dask cluster: forked workers where that is safe (Linux), and as
#: little periodic work as a cluster of single-threaded workers allows, since on a machine whose
#: cores all run cases each such callback takes its time from a case (measured on 2 cores, 48
#: cases of 300 s, with the profiler off: Dask's own threads took 6.2 % of a core in the
#: command's process and 2.6 % in each worker, 5.0 % and 1.3 % with these): the statistical
#: profiler samples the task thread every 10 ms and takes the GIL from the loop; the event loops'
#: health check ("tick", which only logs) runs every 20 ms in the scheduler, in each nanny and in
#: each worker; the system monitor and the memory checks read /proc several times a second; the
#: active memory manager scans the cluster's data every 2 s, where a sweep keeps none (each
#: batch's table is released once it is written).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.multiprocessing-method": LOCAL_START_METHOD,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.active-memory-manager.start": False,
}

#: Pause of a damaged worker before it hands a task back (while the command restarts it).
_RESCHEDULE_PAUSE_S = 0.5


def plugin_name(digest: str) -> str:
    return f"auv-cosim-system-{digest[:16]}"


class SystemFiles(WorkerPlugin):
    """Ships a :class:`SystemPackage` to every worker, present and future."""

    def __init__(self, package: SystemPackage, command_pid: int | None = None) -> None:
        self.package = package
        self.name = plugin_name(package.digest)
        self.command_pid = command_pid  # the command whose local cluster this worker belongs to

    def setup(self, worker) -> None:
        if self.command_pid is not None and os.getppid() == self.command_pid:
            _end_with(self.command_pid)
        path = store_package(Path(worker.local_directory) / SYSTEMS_DIR, self.package)
        install_system(self.package.digest, path)  # read it now, while the client is still submitting

    def teardown(self, worker) -> None:
        """Free the system's FMU instances in this worker (unless its interpreter is damaged)."""
        uninstall_system(self.package.digest)


def _end_with(parent: int) -> None:
    """End this worker process when ``parent`` (the command that forked it) is gone, even if
    it was killed without a chance to close its cluster (SIGKILL)."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="auv-cosim-end-with-the-command", daemon=True).start()


def run_batch_on_dask(batch: BatchJob) -> BatchOutcome:
    """:func:`~cosim.studies.worker.run_batch` as a Dask task. A worker whose interpreter is
    damaged hands the task back to the scheduler before it starts."""
    worker = get_worker()
    if poisoned():
        time.sleep(_RESCHEDULE_PAUSE_S)
        raise Reschedule()  # to a sound worker; this one is being restarted
    digest = batch.cases[0].system_digest if batch.cases else ""
    if digest and not installed(digest):  # the plugin's setup ran in an earlier life of this process
        candidate = Path(worker.local_directory) / SYSTEMS_DIR / f"{digest}.ssp"
        if not candidate.is_file():
            raise SweepError(f"system {digest[:16]} was not shipped to worker {worker.address} "
                             f"(worker plugin {plugin_name(digest)} missing)")
        install_system(digest, candidate)
    return run_batch(batch, worker.address)


def _open_client(workers: int, scheduler: str | None) -> tuple[Client, LocalCluster | None, int]:
    """(client, cluster or None, worker count): a LocalCluster of ``workers`` processes, or
    the cluster at ``scheduler``."""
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
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster, workers


class DaskWorkers:
    """The cases' batches as tasks on a Dask cluster: the one at ``scheduler``, or a
    :class:`distributed.LocalCluster` of ``workers`` single-threaded processes."""

    def __init__(self, package: SystemPackage, workers: int, scheduler: str | None = None) -> None:
        self.client, self.cluster, self.workers = _open_client(workers, scheduler)
        self.plugin = SystemFiles(package, os.getpid() if self.cluster is not None else None)
        self._futures: dict[str, Any] = {}
        self._pending = as_completed()
        try:
            self.client.register_plugin(self.plugin, name=self.plugin.name)
        except BaseException:
            self.close()
            raise

    def submit(self, key: str, job: BatchJob) -> None:
        future = self.client.submit(run_batch_on_dask, job, key=key, pure=False)
        self._futures[key] = future
        self._pending.add(future)

    def next_result(self) -> tuple[str, BatchOutcome | BaseException]:
        """The next batch to finish: its key and its outcome (or why it was lost)."""
        future = next(self._pending)
        self._futures.pop(future.key, None)
        try:
            outcome: BatchOutcome | BaseException = future.result()
        except Exception as exc:  # the task was lost (e.g. KilledWorker after repeated crashes)
            outcome = exc
        future.release()
        return future.key, outcome

    def restart(self, worker: str) -> None:
        restart_worker(self.client, worker)

    def close(self) -> None:
        for future in self._futures.values():
            future.cancel()
        self._futures.clear()
        try:
            self.client.unregister_worker_plugin(self.plugin.name)
        except (ValueError, KeyError, OSError, TimeoutError):  # never registered, or the cluster is gone
            pass
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def restart_worker(client: Client, address: str) -> None:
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


__all__ = ["LOCAL_CLUSTER_CONFIG", "DaskWorkers", "SystemFiles", "plugin_name", "restart_worker",
           "run_batch_on_dask"]

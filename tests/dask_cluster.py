"""A real Dask cluster for tests: ``dask scheduler`` and ``dask worker`` subprocesses on
127.0.0.1, each in its own process group, stopped (and killed if need be) at the end."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

STARTUP_TIMEOUT_S = 60.0


def _dask(*args: str) -> list[str]:
    """The ``dask`` command of this Python (``dask scheduler ...``, ``dask worker ...``)."""
    beside = Path(sys.executable).parent / "dask"
    command = str(beside) if beside.is_file() else shutil.which("dask")
    if command is None:
        raise RuntimeError("the dask command is not installed (pip install 'dask[distributed]')")
    return [command, *args]


class LoopbackCluster:
    """A scheduler and ``n_workers`` single-threaded workers (each with a nanny, which
    restarts its worker process if it dies), every worker with its own local directory."""

    def __init__(self, folder: Path, n_workers: int = 2) -> None:
        self.folder = Path(folder)
        self.scheduler_file = self.folder / "scheduler.json"
        self.processes: list[subprocess.Popen] = []
        self.worker_dirs = [self.folder / f"worker-{i}" for i in range(n_workers)]
        self._log = open(self.folder / "cluster.log", "w")
        try:
            self._start(n_workers)
        except BaseException:
            self.stop()
            raise

    def _spawn(self, command: list[str]) -> subprocess.Popen:
        process = subprocess.Popen(command, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                   start_new_session=True, cwd=self.folder)
        self.processes.append(process)
        return process

    def _start(self, n_workers: int) -> None:
        self._spawn(_dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                          "--scheduler-file", str(self.scheduler_file)))
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while not self.scheduler_file.is_file():
            if time.monotonic() > deadline or self.processes[0].poll() is not None:
                raise RuntimeError(f"dask scheduler did not start; see {self.folder / 'cluster.log'}")
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written in one go, but let it be complete
        self.address = json.loads(self.scheduler_file.read_text())["address"]
        assert self.address.startswith("tcp://127.0.0.1:"), self.address
        self.workers: list[subprocess.Popen] = []
        for d in self.worker_dirs:
            self._start_worker(d)
        self.wait_for_workers(n_workers)

    def _start_worker(self, folder: Path) -> subprocess.Popen:
        folder.mkdir()
        process = self._spawn(_dask("worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                                    "--nworkers", "1", "--no-dashboard", "--local-directory", str(folder),
                                    "--death-timeout", "60"))
        self.workers.append(process)
        return process

    def wait_for_workers(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(n, timeout=STARTUP_TIMEOUT_S)

    def add_worker(self) -> int:
        """Start one more ``dask worker`` (as a user would, mid-sweep); returns its index."""
        self.worker_dirs.append(self.folder / f"worker-{len(self.worker_dirs)}")
        self._start_worker(self.worker_dirs[-1])
        return len(self.workers) - 1

    def stop_worker(self, index: int) -> None:
        """Stop a ``dask worker`` the way a user or a batch system does (SIGTERM): it leaves the
        cluster, and the scheduler runs its unfinished tasks elsewhere."""
        process = self.workers[index]
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=60)

    def stop(self) -> None:
        for process in reversed(self.processes):
            if process.poll() is None:
                try:
                    os.killpg(process.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 20
        for process in reversed(self.processes):
            try:
                process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            try:  # the process group too: a nanny's worker process outlives a killed nanny
                os.killpg(process.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            if process.poll() is None:
                process.wait(timeout=10)
        self._log.close()

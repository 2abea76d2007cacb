"""Worker processes of the command's own: where a sweep's cases run on one machine by default.

:class:`LocalWorkers` starts ``N`` worker processes (forked from the command on Linux, fresh
interpreters elsewhere) and drives them over one pipe each, one batch of cases
(:class:`~cosim.studies.worker.BatchJob`) at a time, with the semantics of a sweep on Dask: a
worker that dies is replaced and its batch run again, a batch that :data:`ALLOWED_FAILURES`
processes died running is handed back as lost (:class:`WorkerLost`), a poisoned worker ends
after its outcome, workers that cannot start stop the sweep, and the workers end with the
command. The details and why: ``docs/sweeps.md``, "Where the cases run".
"""

from __future__ import annotations

import ctypes
import gc
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cosim.engine.interrupts import start_child
from cosim.files import scratch_dir
from cosim.limits import setting
from cosim.studies.shared import SweepError, SystemPackage
from cosim.studies.worker import BatchJob, BatchOutcome, install_system, job_steps, run_batch, store_package

#: How worker processes are started: forked from the command where that is safe (Linux), fresh
#: interpreters elsewhere.
LOCAL_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"

#: Worker processes that may die while running one batch before it is handed back as lost
#: (Dask's ``distributed.scheduler.allowed-failures``).
ALLOWED_FAILURES = 3

#: Seconds a worker is given to end after it was asked to (or terminated) before it is killed.
_END_TIMEOUT_S = 5.0

#: The signals a worker process starts with blocked, until it has set its own handlers (below).
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}

#: What a worker sends once it has read the system (or could not); batches sent before wait in its pipe.
_READY, _UNREADY = "auv-cosim-worker-ready", "auv-cosim-worker-unready"
#: What a worker sends as its batch goes: the communication steps of the batch done so far.
_PROGRESS = "auv-cosim-worker-progress"
#: Seconds between two progress reports of a worker, at least.
PROGRESS_INTERVAL_S = 1.0

#: A batch may take this many times what its steps take at the slowest rate (seconds per step)
#: measured in the sweep so far, and at least :data:`DEADLINE_FLOOR_S` seconds.
DEADLINE_FACTOR = 20
DEADLINE_FLOOR_S = 60.0
#: The environment variable that gives every batch a deadline of this many seconds instead.
DEADLINE_ENV = "AUV_COSIM_BATCH_DEADLINE_S"
#: A worker process found stopped (SIGSTOP, SIGTSTP, a debugger) this long is taken for lost (s).
STOPPED_GRACE_S = 10.0
#: How often the command looks at the running batches while it waits for one (s).
_WATCH_INTERVAL_S = 1.0


class WorkerLost(RuntimeError):
    """A batch was running in :data:`ALLOWED_FAILURES` worker processes that died."""


@dataclass
class _Worker:
    process: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    name: str
    key: str | None = None  # the batch it runs
    ready: bool = False  # it has read the system
    ending: bool = False  # it ends by itself (damaged interpreter); its replacement is started by restart()
    started: float = 0.0  # when it was sent its batch (time.monotonic)
    steps: int = 0  # the communication steps of its batch
    stopped_since: float | None = None  # when it was first seen stopped
    killed_for: str | None = None  # why the command killed it (it took too long, it was stopped)


def batch_steps(job: BatchJob) -> int:
    """The communication steps of the cases of a batch."""
    return sum(job_steps(case) for case in job.cases)


def deadline_override() -> float | None:
    """``$AUV_COSIM_BATCH_DEADLINE_S`` as seconds, if it is set (:func:`cosim.limits.setting`)."""
    return setting(DEADLINE_ENV, "seconds")


def _stopped(pid: int) -> bool:
    """Whether the process ``pid`` is stopped (Linux: its state in /proc is T or t)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return text[text.rindex(")") + 2:][:1] in ("T", "t")


def _exit_description(code: int | None) -> str:
    if code is None:
        return "an unknown status"
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


class LocalWorkers:
    """``workers`` local worker processes for the batches of one system (see the module doc).

    ``before_start`` is called before each worker process is started after the first ones (to
    replace one that died or ended): the caller's threads must not be in the middle of anything
    a forked child would inherit half-done.
    """

    def __init__(self, package: SystemPackage, workers: int,
                 before_start: Callable[[], None] | None = None) -> None:
        self.workers = max(1, int(workers))
        self._digest = package.digest
        self._context = multiprocessing.get_context(LOCAL_START_METHOD)
        self._before_start = before_start
        self._queue: deque[tuple[str, BatchJob]] = deque()
        self._jobs: dict[str, BatchJob] = {}
        self._deaths: Counter[str] = Counter()
        self._lost: deque[tuple[str, BaseException]] = deque()
        self._pool: list[_Worker] = []
        self._serial = 0
        self._unready = 0  # workers in a row that ended before they were ready
        self._fixed_deadline = deadline_override()
        self._rate: float | None = None  # the slowest seconds per communication step measured so far
        # the archive in the command's scratch folder, where the workers make theirs: a worker
        # gets its path, not its bytes. With "spawn", multiprocessing writes the arguments into a
        # pipe whose reading end it still holds (CPython gh-118981, fixed in later releases), so
        # a fresh interpreter that fails before it has read more than a pipe's buffer (64 kB)
        # leaves the command blocked in that write for ever.
        self._archive = store_package(scratch_dir() / "systems", package)
        try:
            for _ in range(self.workers):
                self._pool.append(self._start())
        except OSError as exc:  # fork or spawn refused (no memory, too many processes)
            self.close()
            raise SweepError(f"cannot start local worker process {len(self._pool) + 1} of {self.workers}: "
                             f"{exc}") from None
        except BaseException:
            self.close()
            raise

    # ---------------------------------------------------------------- the processes

    def _start(self) -> _Worker:
        self._serial += 1
        ours, theirs = self._context.Pipe(duplex=True)
        process = self._context.Process(target=_serve,
                                        args=(theirs, self._serial, self._digest, str(self._archive), os.getpid()),
                                        name=f"auv-cosim-worker-{self._serial}", daemon=True)
        # the command's handlers of SIGINT and SIGTERM raise KeyboardInterrupt: a signal in the
        # instant after the fork (a worker terminated as soon as it is started, Ctrl-C at that
        # moment) would raise it into the command's own code, running in the child; the child
        # unblocks them in _serve once its own handlers are set
        start_child(process, _STOP_SIGNALS)
        theirs.close()
        return _Worker(process, ours, _worker_name(self._serial, process.pid))

    def _replace(self, worker: _Worker) -> None:
        """End ``worker`` (already dead, or ending) and start another in its place; go on with
        one worker fewer if that is refused, unless it was the last one."""
        index = self._pool.index(worker)
        self._pool.pop(index)
        self._end(worker)
        if self._before_start is not None:
            self._before_start()
        try:
            self._pool.insert(index, self._start())
        except OSError as exc:
            if not self._pool:
                raise SweepError(f"cannot start a worker process in place of {worker.name}, the last one: "
                                 f"{exc}") from None
            print(f"auv-cosim sweep: cannot start a worker process in place of {worker.name} ({exc}); going on "
                  f"with {len(self._pool)}", file=sys.stderr)

    def _end(self, worker: _Worker, ask: bool = False) -> None:
        """End ``worker``: asked to (an idle one), waited for (one that ends by itself), or
        terminated; killed if it has not ended within :data:`_END_TIMEOUT_S`."""
        process = worker.process
        if process.is_alive() and (ask or worker.ending):
            if ask:
                try:
                    worker.conn.send(None)
                except OSError:
                    pass
            process.join(_END_TIMEOUT_S)
        if process.is_alive():
            process.terminate()
            process.join(_END_TIMEOUT_S)
        if process.is_alive():
            process.kill()
        process.join()
        worker.conn.close()
        process.close()

    # ---------------------------------------------------------------- the batches

    def submit(self, key: str, job: BatchJob) -> None:
        self._jobs[key] = job
        self._queue.append((key, job))
        self._dispatch()

    def _dispatch(self) -> None:
        for worker in self._pool:
            if not self._queue:
                return
            if worker.key is None and not worker.ending:
                key, job = self._queue.popleft()
                worker.key, worker.started, worker.steps = key, time.monotonic(), batch_steps(job)
                try:
                    worker.conn.send((key, job))
                except OSError:  # it died idle: its death is seen by next_result
                    pass

    def next_result(self) -> tuple[str, BatchOutcome | BaseException]:
        """The next batch to finish: its key and its outcome, or :class:`WorkerLost`."""
        while True:
            if self._lost:
                return self._lost.popleft()
            busy = [w for w in self._pool if w.key is not None]
            if not busy:
                raise RuntimeError("no batch is running or waiting")
            ready = set(multiprocessing.connection.wait([w.conn for w in busy] + [w.process.sentinel for w in busy],
                                                        timeout=_WATCH_INTERVAL_S))
            for worker in busy:
                if worker.conn in ready or worker.process.sentinel in ready:
                    result = self._receive(worker)
                    if result is not None:
                        return result
                else:
                    self._watch(worker)

    # ---------------------------------------------------------------- stuck batches

    def deadline(self, worker: _Worker) -> float | None:
        """The seconds the batch of ``worker`` may take: :data:`DEADLINE_FACTOR` times its steps at
        the slowest rate measured so far, at least :data:`DEADLINE_FLOOR_S` (``$AUV_COSIM_BATCH_DEADLINE_S``
        instead, if set); None while no rate is measured (a stopped worker is still found)."""
        if self._fixed_deadline is not None:
            return self._fixed_deadline
        if self._rate is None:
            return None
        return max(DEADLINE_FLOOR_S, DEADLINE_FACTOR * worker.steps * self._rate)

    def _measure(self, seconds: float, steps: int) -> None:
        if steps > 0 and seconds > 0:
            rate = seconds / steps
            self._rate = rate if self._rate is None else max(self._rate, rate)

    def _watch(self, worker: _Worker) -> None:
        """Kill the worker of a batch that is stopped or past its deadline (its death is then seen
        like any other, and its batch runs again)."""
        now = time.monotonic()
        if _stopped(worker.process.pid):
            worker.stopped_since = worker.stopped_since or now
            if now - worker.stopped_since >= STOPPED_GRACE_S:
                self._kill(worker, f"was stopped for {now - worker.stopped_since:.0f} s (SIGSTOP or the like)")
            return
        worker.stopped_since = None
        deadline = self.deadline(worker)
        if deadline is not None and now - worker.started > deadline:
            how = (f"set by {DEADLINE_ENV}" if self._fixed_deadline is not None else
                   f"{DEADLINE_FACTOR} times its {worker.steps} steps at the slowest {self._rate * 1e3:.3g} ms a step "
                   f"measured in this sweep, at least {DEADLINE_FLOOR_S:g} s; {DEADLINE_ENV} sets another")
            self._kill(worker, f"ran its batch for {now - worker.started:.0f} s, past its deadline of {deadline:.0f} s "
                               f"({how})")

    def _kill(self, worker: _Worker, why: str) -> None:
        worker.killed_for = why
        worker.process.kill()  # a stopped process is killed too
        worker.process.join(_END_TIMEOUT_S)

    def _receive(self, worker: _Worker) -> tuple[str, BatchOutcome | BaseException] | None:
        key = worker.key
        try:
            while worker.conn.poll():
                sent_key, outcome = worker.conn.recv()
                if sent_key == _READY:
                    worker.ready, self._unready = True, 0
                elif sent_key == _UNREADY:
                    raise SweepError(outcome)
                elif sent_key == _PROGRESS:
                    self._measure(time.monotonic() - worker.started, outcome)
                elif sent_key == key:
                    worker.key = None
                    self._jobs.pop(key, None)
                    self._measure(time.monotonic() - worker.started, worker.steps)
                    if isinstance(outcome, BatchOutcome) and outcome.poisoned:
                        worker.ending = True
                    self._dispatch()
                    return key, outcome
        except (EOFError, OSError):
            pass
        if worker.process.is_alive():
            return None
        # the process died while running the batch ``key``, or before it could start it
        worker.key = None
        cause = worker.killed_for or _exit_description(worker.process.exitcode)
        if not worker.ready:  # not the batch's fault
            self._unready += 1
            if self._unready >= ALLOWED_FAILURES:
                raise SweepError(f"local worker processes do not start: {self._unready} in a row ended with {cause} "
                                 f"before they had read the system (their messages, if any, are above)")
            self._queue.appendleft((key, self._jobs[key]))
        else:
            self._deaths[key] += 1
            if self._deaths[key] >= ALLOWED_FAILURES:
                self._jobs.pop(key, None)
                ended = f"was killed: it {cause}" if worker.killed_for else f"died with {cause}"
                self._lost.append((key, WorkerLost(f"{self._deaths[key]} worker processes died running it, the "
                                                   f"last one ({worker.name}) {ended}")))
            else:
                ended = f"was killed: it {cause}" if worker.killed_for else f"died with {cause}"
                print(f"auv-cosim sweep: worker {worker.name} {ended}; running its batch again", file=sys.stderr)
                self._queue.appendleft((key, self._jobs[key]))
        self._replace(worker)
        self._dispatch()
        return None

    def restart(self, worker: str) -> None:
        """Replace the worker named ``worker`` (one whose outcome said ``poisoned``)."""
        for w in self._pool:
            if w.name == worker:
                self._replace(w)
                self._dispatch()
                return

    def close(self) -> None:
        """End every worker: idle ones are asked to, busy ones are terminated."""
        self._queue.clear()
        for worker in self._pool:
            self._end(worker, ask=worker.key is None)
        self._pool.clear()


# -------------------------------------------------------------------- in the worker process


def _die_with(parent: int) -> None:
    """Have the kernel kill this process when ``parent`` (the command) ends (Linux)."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG (libc is loaded)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # it ended before that took effect
        os._exit(1)


def _worker_name(serial: int, pid: int) -> str:
    """How a worker is named in the table's ``worker`` column and in messages."""
    return f"local {serial} (pid {pid})"


def _serve(conn: multiprocessing.connection.Connection, serial: int, digest: str, archive: str, parent: int) -> None:
    """A worker process: read the system, say so, then run the batches the command sends until
    it sends None or goes away."""
    _die_with(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)  # blocked by LocalWorkers._start
    gc.freeze()  # what the command made before the fork is never collected here (nor copied by it)
    name = _worker_name(serial, os.getpid())
    try:
        install_system(digest, Path(archive))
    except Exception as exc:
        conn.send((_UNREADY, f"worker {name} could not read the system {archive}: {type(exc).__name__}: {exc}"))
        return
    conn.send((_READY, None))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        key, job = message
        last = time.monotonic()

        def progress(steps: int) -> None:  # at most one report a second
            nonlocal last
            now = time.monotonic()
            if now - last >= PROGRESS_INTERVAL_S:
                last = now
                conn.send((_PROGRESS, steps))

        try:
            outcome: BatchOutcome | BaseException = run_batch(job, name, progress)
        except Exception as exc:  # what a case does not catch itself (its rows could not be built)
            outcome = RuntimeError(f"{type(exc).__name__}: {exc}")
        conn.send((key, outcome))
        if isinstance(outcome, BatchOutcome) and outcome.poisoned:
            return


__all__ = ["ALLOWED_FAILURES", "DEADLINE_ENV", "DEADLINE_FACTOR", "DEADLINE_FLOOR_S", "LOCAL_START_METHOD", "LocalWorkers",
           "STOPPED_GRACE_S", "WorkerLost", "batch_steps", "deadline_override"]

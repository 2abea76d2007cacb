"""One run of a system, as ``auv-cosim run``, a sweep's case and the Python API make it.

:func:`simulate` plans the recording from the system's interfaces (in memory, or streamed to
``results.csv`` when the rows would not fit: :func:`cosim.engine.results.plan_recording`),
builds the master once, runs it, says how the run ended and summarises it
(:func:`cosim.spiral.summary.run_summary`, which decides what every summary holds).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.engine.interrupts import StopRequest, signal_name
from cosim.engine.master import (InstanceFactory, Master, RunInterrupted, RunResult, RunSettings, SimulationError,
                                 step_count)
from cosim.engine.results import RecordingPlan, plan_recording, read_csv_blocks, write_csv
from cosim.engine.system import System
from cosim.limits import LimitError, count_text, memory_limit, size_text
from cosim.spiral.scenario import CONTINUOUS_ALGORITHM
from cosim.spiral.summary import missing_tracking_columns, run_summary

__all__ = ["COMPLETED", "FAILED", "INTERRUPTED", "Outcome", "PreparedRun", "RESULTS_FILE", "check_continuous_size",
           "continuous", "simulate"]

#: How a run ended (``summary.json``'s ``status``).
COMPLETED, INTERRUPTED, FAILED = "completed", "interrupted", "failed"

#: The results file of a run written into a folder.
RESULTS_FILE = "results.csv"


@dataclass
class Outcome:
    """A run and how it ended: ``status`` is :data:`COMPLETED`, :data:`INTERRUPTED` or
    :data:`FAILED` (``error`` says why, ``signum`` is the signal of an interrupted run)."""

    run: RunResult
    status: str
    error: str | None
    signum: int | None
    summary: dict[str, Any]  # cosim.spiral.summary.run_summary
    missing: tuple[str, ...]  # the tracking columns the system lacks (none: a tracking system)
    order: list[str]  # the execution order the master used
    plan: RecordingPlan | None = None  # how the rows were recorded, for a run written into a folder
    results_path: Path | None = None  # the results CSV, for a run written into a folder
    #: the interfaces and the integration when a component ran as model exchange (provenance), else None
    model_exchange: dict[str, Any] | None = None
    brief: str | None = None  # ``error`` in one line (an FMU's log reduced to the first line of each message)

    @property
    def tracking(self) -> bool:
        return not self.missing

    @property
    def streamed(self) -> bool:
        return self.plan is not None and self.plan.stream


def _rows(run: RunResult) -> Callable[[Sequence[str]], Iterator[np.ndarray]]:
    """The rows of a run in blocks: the result in memory, else the streamed file a block at a time."""
    def rows(columns: Sequence[str]) -> Iterator[np.ndarray]:
        if run.results_path is None:
            yield run.result
        else:
            yield from read_csv_blocks(run.results_path, columns)
    return rows


class PreparedRun:
    """A run checked and set up, not started: its master, and how its rows will be recorded.

    ``out``, ``stop``, ``progress``, ``instance_factory``, ``check`` and ``order`` as for
    :func:`simulate`; a problem found here (a bad system, a stop time off the grid, a run whose
    results would not fit on the disk) raises.
    """

    def __init__(self, system: System, settings: RunSettings, *, out: Path | None = None,
                 stop: StopRequest | None = None, progress: Callable[[float], None] | None = None,
                 instance_factory: InstanceFactory | None = None, check: bool = True,
                 order: Sequence[str] | None = None) -> None:
        self.stop = stop
        self.master = master = Master(system, settings, check=check, order=order,
                                      instance_factory=instance_factory, stop=stop, progress=progress)
        self.plan: RecordingPlan | None = None
        self.results_path = None if out is None else Path(out) / RESULTS_FILE
        if out is not None:
            s = master.settings
            self.plan = plan_recording(master.n + 1, len(master.columns), out,
                                       what=f"--step {s.step:g} s to {s.stop_time:g} s")
            if self.plan.stream:
                master.stream_to(self.results_path)

    def run(self, ended: Callable[[RunResult, str], None] | None = None) -> Outcome:
        """Run it; an error while it runs is the outcome's (``status``, ``error``), not raised.
        ``ended(run, status)`` is called once the loop has ended, before the results are written
        (to start what can run beside the writing: the figures)."""
        stop = self.stop
        status, error, signum, brief = COMPLETED, None, None, None
        try:
            run = self.master.run()
        except RunInterrupted as exc:
            run, status, error, signum, brief = exc.partial, INTERRUPTED, str(exc), exc.signum, str(exc)
        except SimulationError as exc:
            run, status, error, brief = exc.partial, FAILED, str(exc), exc.brief
            if stop is not None and stop.requested:  # a second Ctrl-C broke into an FMU call
                status, signum = INTERRUPTED, stop.signum
                error = f"interrupted by signal {signal_name(signum)} during an FMU call: {exc}"
                brief = f"interrupted by signal {signal_name(signum)} during an FMU call: {exc.brief}"
        if ended is not None:
            ended(run, status)
        if self.results_path is not None and run.results_path is None:
            write_csv(run.result, self.results_path)
        s = self.master.settings
        summary = run_summary(run.columns, _rows(run), stop_time=s.stop_time, step=s.step, algorithm=s.algorithm,
                              wall_time_s=run.wall_time_s, steps=run.steps, completed=status == COMPLETED,
                              loop=run.loop, time_reached=run.time_reached)
        return Outcome(run, status, error, signum, summary, tuple(missing_tracking_columns(run.columns)),
                       self.master.order, self.plan, self.results_path, self.master.interface_record(), brief)


#: Memory a continuous-time run takes per output row (bytes): the solver's states at the output
#: times, the closed loop's record of them and the result's columns, about 130 float64.
CONTINUOUS_ROW_BYTES = 1024


def check_continuous_size(stop_time: float, step: float, start_time: float = 0.0) -> None:
    """Refuse (:class:`~cosim.limits.LimitError`, with the figures) a continuous-time run whose
    rows would not fit in the memory limit: they are held in memory, never streamed."""
    rows = step_count(start_time, stop_time, step) + 1
    size = rows * CONTINUOUS_ROW_BYTES
    limit = memory_limit()
    if size > limit.bytes:
        raise LimitError(f"the continuous-time run would hold {count_text(rows)} rows of output every "
                         f"{step:g} s to {stop_time:g} s in memory (about {size_text(size)} at "
                         f"{size_text(CONTINUOUS_ROW_BYTES)} a row), above {limit}; choose a larger --step "
                         f"or a shorter --stop-time")


def continuous(bindings: Mapping[str, Any], *, stop_time: float, step: float, mission: bool = False,
               progress: Callable[[float], None] | None = None) -> tuple[np.ndarray, str | None, dict[str, Any]]:
    """The continuous-time run of the spiral scenario with these bindings, sampled every ``step``:
    its result, its error (None if it completed) and its summary, as ``auv-cosim reference``
    and a sweep's continuous-time case make it; with ``mission``, of the mission the bindings
    give (:func:`cosim.spiral.continuous.run_continuous`; ``progress`` is called with the time the
    solver reached now and then). A run whose rows would not fit in memory is refused first
    (:func:`check_continuous_size`)."""
    from cosim.spiral.continuous import run_continuous  # scipy

    check_continuous_size(stop_time, step)
    result, record, wall = run_continuous(bindings, stop_time=stop_time, output_step=step, mission=mission,
                                          progress=progress)
    error = None if record.completed else f"reference run failed: {record.error}"
    summary = run_summary(result.dtype.names[1:], lambda columns: [result], stop_time=stop_time, step=step,
                          algorithm=CONTINUOUS_ALGORITHM, wall_time_s=wall, steps=len(result) - 1,
                          completed=record.completed)
    return result, error, summary


def simulate(system: System, settings: RunSettings, *, out: Path | None = None, stop: StopRequest | None = None,
             progress: Callable[[float], None] | None = None, instance_factory: InstanceFactory | None = None,
             check: bool = True, order: Sequence[str] | None = None,
             announce: Callable[[PreparedRun], None] | None = None,
             ended: Callable[[RunResult, str], None] | None = None) -> Outcome:
    """Run ``system`` and summarise it: :class:`PreparedRun`, then its :meth:`~PreparedRun.run`.

    With ``out`` the results go to ``out/results.csv``, streamed there as the run goes when they
    would not fit in memory. ``stop``, ``progress``, ``instance_factory``, ``check`` and
    ``order`` are the :class:`~cosim.engine.master.Master`'s; ``announce`` is called with the
    prepared run before it starts (to say how its rows will be recorded, say); ``ended`` as for
    :meth:`PreparedRun.run`.
    """
    prepared = PreparedRun(system, settings, out=out, stop=stop, progress=progress,
                           instance_factory=instance_factory, check=check, order=order)
    if announce is not None:
        announce(prepared)
    return prepared.run(ended)

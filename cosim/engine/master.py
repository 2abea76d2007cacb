"""The co-simulation master on ``fmpy.fmi2`` and ``fmpy.fmi3``; its semantics: ``docs/cosimulation.md``.

Time is an integer tick count, t_k = t0 + k h. ``gauss-seidel`` (the default) reads the outputs
that depend on no connected input, then sets the early inputs of the feedthrough components and
reads their outputs in dependency order, then sets every other (late) input, then steps every FMU
(:mod:`cosim.engine.preflight` for early and late); ``jacobi`` reads every output, sets every
input, then steps (as libcosim and ecos do). Initialization runs the Gauss-Seidel exchange until
the outputs stop changing (an output's initial value may depend on an input that the exchange
sets after reading it: the plant's nu_r on the current's v_c, see :meth:`Master._initial_exchange`).
Every FMU steps from the same inputs, so their order within a step changes no result; they step in
the reverse of the exchange order, consumers before the components they read, so that an FMU
that could not compute its outputs (which keeps the last valid ones and fails its next step, as
the project's do) refuses the step before another integrates its stale outputs and fails in
their place. A component runs as co-simulation, or as model exchange integrated by the master
(:mod:`cosim.engine.model_exchange`; ``RunSettings.interfaces``). An FMU error stops the run with
a :class:`SimulationError` that keeps the rows recorded; instances are always freed.
"""

from __future__ import annotations

import time as _time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from auv_model import timegrid
from fmpy.model_description import ModelDescription

from cosim.errors import CosimError, FMUError, SystemCheckError, brief
from cosim.engine.interrupts import StopRequest, signal_name
from cosim.engine import preflight
from cosim.engine.fmi import INTERFACE_NAMES, MODEL_EXCHANGE, FmiInstance, RealBuffer, instance_for
from cosim.engine.interfaces import REAL_TYPES, unsupported_fmi_version
from cosim.engine.model_exchange import (INTERFACE_CHOICES, NONFINITE, STEP_EVENT as EVENT_ASKED, TERMINATE,
                                         Integration, interface_problems, model_exchange_instance, run_interfaces)
from cosim.engine.loop import (NONFINITE_STATE, STEP, STEP_EVENT, TERMINATED, CompiledLoop, compiled_loop_library,
                               unavailable_reason)
from cosim.engine.results import Recorder, result_dtype
from cosim.engine.system import System

ALGORITHMS = ("gauss-seidel", "jacobi")

#: Communication points between two looks at the progress (and, in the compiled loop, between
#: two returns to Python, where signal handlers run).
PROGRESS_POINTS = 4096

#: The stepping loops a run may use (:attr:`RunResult.loop`).
COMPILED_LOOP, PYTHON_LOOP = "compiled", "python"

#: Makes the instance of a component: (component, FMU path, model description) -> instance.
InstanceFactory = Callable[[str, Path, ModelDescription], FmiInstance]


class CompiledLoopWarning(RuntimeWarning):
    """The compiled loop is not used for a run (the Python loop gives the same results, slower)."""


_warned_reasons: set[str] = set()


def _warn_once(reason: str) -> None:
    """Say once per process and reason why the compiled loop is not used."""
    if reason not in _warned_reasons:
        _warned_reasons.add(reason)
        warnings.warn(f"the compiled stepping loop is not used ({reason}); running the Python loop "
                      "(same results, slower)", CompiledLoopWarning, stacklevel=3)


class SimulationError(CosimError, RuntimeError):
    """A co-simulation stopped early; ``partial`` holds the :class:`RunResult` recorded so far."""

    def __init__(self, message: str, partial: "RunResult", cause: Exception | None = None) -> None:
        super().__init__(message)
        self.partial = partial
        self.cause = cause

    @property
    def brief(self) -> str:
        """The message in one line (:func:`cosim.errors.brief` of the cause)."""
        return brief(self.cause) if self.cause is not None else brief(Exception(str(self)))


class RunInterrupted(SimulationError):
    """A stop was requested (Ctrl-C, SIGTERM: :mod:`cosim.engine.interrupts`); the run ended
    at the communication point ``time`` after recording it. ``signum`` is the signal."""

    def __init__(self, partial: "RunResult", signum: int | None, time: float) -> None:
        self.signum = signum
        self.time = time
        cause = f"signal {signal_name(signum)}" if signum else "a stop request"
        super().__init__(f"interrupted at t = {time:.12g} s by {cause}", partial)


class _Stopped(CosimError):
    """Raised by the loops when the stop request is seen (turned into :class:`RunInterrupted`)."""

    def __init__(self, time: float) -> None:
        super().__init__(f"stopped at t = {time!r} s")
        self.time = time


@dataclass(frozen=True)
class RunSettings:
    """How to run a system; ``step`` and ``stop_time`` default to the system's default experiment."""

    step: float | None = None  # the communication step h (s); None: the system's
    stop_time: float | None = None  # s; None: the system's
    algorithm: str = "gauss-seidel"
    start_time: float | None = None  # default: the system's start time
    stream_to: Path | None = None  # stream results to this CSV instead of keeping them in memory
    chunk_rows: int = 65536  # rows held in memory between writes when streaming
    logging_on: bool = True  # pythonfmu FMUs report errors only with logging on
    #: {component: "cs" or "me"}: the interface a component runs as (default: co-simulation where
    #: its FMU offers it, else model exchange)
    interfaces: Mapping[str, str] = field(default_factory=dict)
    #: how the master integrates the model-exchange components
    integration: Integration = Integration()

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise CosimError(f"unknown algorithm {self.algorithm!r}; valid: {', '.join(ALGORITHMS)}")
        bad = {name: choice for name, choice in self.interfaces.items() if choice not in INTERFACE_CHOICES}
        if bad:
            raise CosimError(", ".join(f"interface {name}={choice}" for name, choice in bad.items())
                             + f": the interface must be one of {', '.join(INTERFACE_CHOICES)}")
        if self.step is not None:
            timegrid.seconds(self.step, "step", CosimError)

    def resolved(self, system: System) -> RunSettings:
        """These settings with the system's step and stop time where they leave them open; a
        :class:`CosimError` if neither says."""
        if self.step is not None and self.stop_time is not None:
            return self
        missing = [f"{name} (RunSettings({name}=...); the system's default experiment names none)"
                   for name, mine, its in (("step", self.step, system.step), ("stop_time", self.stop_time,
                                                                               system.stop_time))
                   if mine is None and its is None]
        if missing:
            raise CosimError(f"system '{system.name}': no {' and no '.join(missing)}")
        return replace(self, step=system.step if self.step is None else self.step,
                       stop_time=system.stop_time if self.stop_time is None else self.stop_time)


def unsupported(system: System, start_time: float) -> list[str]:
    """What the master cannot run in ``system`` (carrying its interfaces) started at
    ``start_time`` although the system is valid: an FMI version it does not run, a start time
    a pythonfmu3 FMU would not receive, a connection of a type other than Real."""
    interfaces = system.interfaces
    problems = []
    for name, interface in interfaces.items():
        tool = interface.model_description.generationTool or ""
        if start_time != 0.0 and tool.startswith("PythonFMU3"):
            problems.append(
                f"component '{name}': start time {start_time!r} s, but {tool} FMUs do not "
                "receive the start time (their outputs before the first step are those of t = 0); "
                "start at 0 s"
            )
        reason = unsupported_fmi_version(interface.model_description.fmiVersion)
        if reason is not None:
            problems.append(f"component '{name}': {reason}")
    for c in system.connections:
        interface = interfaces.get(c.start_component)
        v = interface.variables.get(c.start_variable) if interface is not None else None
        if v is not None and v.type not in REAL_TYPES:
            problems.append(f"connection {c}: only Real/Float64 connections are supported, "
                            f"{c.start_variable} is {v.type}")
    return problems


def step_count(start_time: float, stop_time: float, step: float) -> int:
    """The number of steps n with t0 + n h = stop time; a :class:`CosimError` if that is not a
    whole number (:func:`auv_model.timegrid.step_count`)."""
    return timegrid.step_count(start_time, stop_time, step, CosimError)


@dataclass
class RunResult:
    result: np.ndarray  # structured array: time, then component.variable columns
    settings: RunSettings
    steps: int  # communication steps completed
    wall_time_s: float  # the simulation loop alone (initialization excluded)
    completed: bool = True
    error: str | None = None
    columns: tuple[str, ...] = field(default=())
    results_path: Path | None = None  # the streamed CSV, when RunSettings.stream_to was given
    loop: str | None = None  # the stepping loop that ran: COMPILED_LOOP or PYTHON_LOOP (None: none ran)
    time_reached: float | None = None  # the time of the last row recorded, in memory or streamed (None: no row)


@dataclass(frozen=True)
class _Node:
    """One component of a run: its instance, its Real ports and where each input comes from."""

    name: str
    inst: FmiInstance
    outputs: RealBuffer  # every Real output, model-description order
    output_names: tuple[str, ...]
    inputs: RealBuffer  # the connected Real inputs, the early ones first
    input_names: tuple[str, ...]
    feedthrough: bool  # some output depends on a connected input
    independent: bool  # some output depends on no connected input (final before any input is set)
    n_early: int  # the inputs some output depends on (set before the outputs are read), inputs[:n_early]
    # the connections into this node, one per input: (source node index, source output position)
    input_sources: tuple[tuple[int, int], ...]
    # the same connections grouped by source node for the Python loop's copies:
    # (source output values, source positions, destination positions)
    gather: tuple[tuple[np.ndarray, slice | np.ndarray, slice | np.ndarray], ...] = field(default=(), repr=False)
    early: RealBuffer | None = field(default=None, repr=False)  # inputs[:n_early]
    late: RealBuffer | None = field(default=None, repr=False)  # inputs[n_early:]


def _gather_plan(input_sources: Sequence[tuple[int, int]], nodes: Sequence[_Node]):
    """``input_sources`` grouped by source node, with consecutive positions as slices."""
    by_source: dict[int, tuple[list[int], list[int]]] = {}
    for destination, (source, position) in enumerate(input_sources):
        s, d = by_source.setdefault(source, ([], []))
        s.append(position)
        d.append(destination)
    return tuple((nodes[i].outputs.values, _index(s), _index(d)) for i, (s, d) in by_source.items())


class Master:
    """Runs one :class:`System` with given :class:`RunSettings`."""

    def __init__(self, system: System, settings: RunSettings = RunSettings(),
                 model_descriptions: Mapping[str, ModelDescription] | None = None, *, check: bool = True,
                 validate_fmus: bool = False, instance_factory: InstanceFactory | None = None,
                 compiled_loop: bool = True, order: Sequence[str] | None = None,
                 stop: StopRequest | None = None, progress: Callable[[float], None] | None = None) -> None:
        self.system = system
        # checked at every communication point: a set request ends the run there (RunInterrupted);
        # the command line passes cosim.engine.interrupts.STOP, which its signal handlers set
        self.stop = stop
        # called with the time reached every PROGRESS_POINTS communication points or so
        self.progress = progress
        # run the communication points in the compiled loop of cosim.engine.loop where it builds
        self.use_compiled_loop = compiled_loop
        # how the instances of a run are made: a reusing cosim.studies.pool.InstancePool, say
        self.instance_factory = instance_factory or instance_for
        self.settings = settings = settings.resolved(system)
        self.t0 = system.start_time if settings.start_time is None else settings.start_time
        self.n = timegrid.step_count(self.t0, settings.stop_time, settings.step, CosimError)
        # each component's interface is loaded once (or taken from the system) and handed down
        system = self.system = system.with_interfaces(model_descriptions)
        mds = self.model_descriptions = {name: i.model_description for name, i in system.interfaces.items()}
        #: {component: "coSimulation" or "modelExchange"}: the interface each component runs as
        self.interfaces = run_interfaces(mds, settings.interfaces)
        # the interfaces the settings ask for that the FMUs do not offer or the master cannot integrate
        interface_problems_found = interface_problems(mds, settings.interfaces, self.interfaces) if check else []
        self._dependencies = None  # {component: {output: the connected inputs it depends on}}
        if check or order is None:
            # the execution order depends on the connections and the interfaces only: a caller
            # running many parameter sets of one system (a sweep's worker) passes the first order
            found = preflight.check(system, validate_fmus=validate_fmus, wiring=check)
            problems = found.problems
            if check:  # what this master cannot run although the system is valid
                problems += interface_problems_found + unsupported(system, self.t0)
            if problems:
                raise SystemCheckError(problems, system.name)
            order, self._dependencies = found.order, found.dependencies
        elif len(system.interfaces) < len(system.components):
            raise SystemCheckError(system.load_interfaces()[1], system.name)
        self.order = list(order)
        self._outputs = {name: system.interfaces[name].real_outputs for name in self.order}
        #: the recorded columns after ``time``: every Real output, ``component.variable``, in execution order
        self.columns = tuple(f"{name}.{v.name}" for name, outputs in self._outputs.items() for v in outputs)

    @property
    def model_exchange(self) -> list[str]:
        """The components that run as model exchange, integrated by the master."""
        return [name for name in self.order if self.interfaces.get(name) == MODEL_EXCHANGE]

    def interface_record(self) -> dict[str, object] | None:
        """What summary.json's provenance says of the interfaces: the components run as model
        exchange and the integration's settings; None when every component is co-simulation."""
        if not self.model_exchange:
            return None
        return {"components": {name: INTERFACE_NAMES[self.interfaces[name]] for name in self.order},
                **self.settings.integration.record()}

    def stream_to(self, path: Path | str) -> None:
        """Record the rows of the coming run into the CSV file ``path`` as it goes, instead of
        memory (as ``RunSettings(stream_to=path)``); for a caller that decides once it knows the
        run's size (:attr:`n`, :attr:`columns`)."""
        self.settings = replace(self.settings, stream_to=Path(path))

    # -- set-up -----------------------------------------------------------------------

    def _build_nodes(self) -> list[_Node]:
        index = {name: i for i, name in enumerate(self.order)}
        outputs = self._outputs
        output_position = {(name, v.name): i for name, outs in outputs.items() for i, v in enumerate(outs)}
        effective = self._dependencies or preflight.effective_dependencies(self.system, self.system.interfaces)
        nodes: list[_Node] = []
        for name in self.order:
            outs = outputs[name]
            deps = effective[name]
            early = frozenset().union(*(deps[v.name] for v in outs))
            into = [c for c in self.system.connections if c.end_component == name]
            into.sort(key=lambda c: c.end_variable not in early)  # the early inputs first (a stable sort)
            n_early = sum(c.end_variable in early for c in into)
            variables = self.system.interfaces[name].variables
            output_values = RealBuffer([v.valueReference for v in outs])
            inputs = RealBuffer([variables[c.end_variable].valueReference for c in into])
            early_inputs, late_inputs = inputs.part(0, n_early), inputs.part(n_early, inputs.n)
            md, source = self.model_descriptions[name], self.system.sources[name]
            if self.interfaces[name] == MODEL_EXCHANGE:
                inst = model_exchange_instance(name, source, md, self.settings.integration)
            else:
                inst = self.instance_factory(name, source, md)
            nodes.append(_Node(
                name, inst,
                outputs=output_values, output_names=tuple(v.name for v in outs),
                inputs=inputs, input_names=tuple(c.end_variable for c in into),
                feedthrough=any(deps[v.name] for v in outs), independent=any(not deps[v.name] for v in outs),
                n_early=n_early,
                input_sources=tuple((index[c.start_component], output_position[(c.start_component, c.start_variable)])
                                    for c in into),
                early=early_inputs, late=late_inputs,
            ))
        return [replace(node, gather=_gather_plan(node.input_sources, nodes)) for node in nodes]

    # -- data exchange ----------------------------------------------------------------

    @staticmethod
    def _gather(node: _Node) -> None:
        values = node.inputs.values
        for src_values, src, dst in node.gather:
            values[dst] = src_values[src]

    def _propagate(self, nodes: Sequence[_Node]) -> None:
        """Gauss-Seidel exchange at one communication point (see module doc)."""
        gather = self._gather
        for node in nodes:  # outputs that depend on no input are final now (a mixed node is read again)
            if node.independent:
                node.inst.get(node.outputs)
        for node in nodes:  # the early inputs, then the outputs that depend on them
            if node.feedthrough:
                gather(node)
                node.inst.set(node.early)
                node.inst.get(node.outputs)
        for node in nodes:  # the late inputs, every output being read
            if node.late.n:
                gather(node)
                node.inst.set(node.late)

    def _initial_exchange(self, nodes: Sequence[_Node]) -> None:
        """The Gauss-Seidel exchange in initialization mode, repeated until no output changes.

        The order of the exchange is that of the communication points, where an output without
        feedthrough depends on no input. In initialization mode such an output may still depend
        on inputs (its InitialUnknown dependencies: the plant's nu_r on the current it is in), and
        the exchange sets those inputs after it has read the output; a second pass reads it
        anew. A chain of such dependencies through ``n`` components settles within ``n + 1``
        passes; more than that is a loop the system does not resolve, and the last values stand.
        """
        before = None
        for _ in range(len(nodes) + 1):
            self._propagate(nodes)
            after = [node.outputs.values.copy() for node in nodes]
            if before is not None and all(np.array_equal(b, a) for b, a in zip(before, after)):
                return
            before = after

    # -- run --------------------------------------------------------------------------

    def run(self) -> RunResult:
        s = self.settings
        nodes: list[_Node] = []
        columns: tuple[str, ...] = ()
        recorder: Recorder | None = None
        self.steps_done = 0  # communication steps completed; the loops keep it current
        self.loop = None  # the stepping loop, once chosen
        wall = 0.0
        try:
            lib = compiled_loop_library() if self.use_compiled_loop else None
            columns = self.columns
            recorder = Recorder(columns, self.n + 1, stream_to=s.stream_to, chunk_rows=s.chunk_rows)
            nodes = self._build_nodes()
            bindings = {c.name: c.parameters for c in self.system.components}
            for node in nodes:
                node.inst.instantiate(logging_on=s.logging_on)
            for node in nodes:
                node.inst.set_start_values(bindings[node.name])
                node.inst.setup_experiment(self.t0, s.stop_time)
            for node in nodes:
                node.inst.enter_initialization_mode()
            self._initial_exchange(nodes)
            for node in nodes:
                node.inst.exit_initialization_mode()

            loop = self._usable_loop(lib, nodes)
            self.loop = PYTHON_LOOP if loop is None else COMPILED_LOOP
            started = _time.perf_counter()
            try:
                if loop is not None:
                    self._run_compiled(loop, nodes, recorder)
                else:
                    self._run_python(nodes, recorder)
            finally:
                wall = _time.perf_counter() - started
        except _Stopped as stopped:
            signum = self.stop.signum if self.stop is not None else None
            interrupted = RunInterrupted(self._result(recorder, columns, self.steps_done, wall, error=""),
                                         signum, stopped.time)
            interrupted.partial.error = str(interrupted)
            raise interrupted from None
        except (FMUError, CosimError, OSError) as exc:
            partial = self._result(recorder, columns, self.steps_done, wall, error=str(exc))
            raise SimulationError(str(exc), partial, exc) from exc
        finally:
            for node in nodes:
                try:
                    node.inst.terminate_and_free()
                except Exception:  # freeing must not hide the original error
                    pass
            if recorder is not None:
                recorder.finish()
        return self._result(recorder, columns, self.steps_done, wall)

    def _usable_loop(self, lib, nodes: Sequence[_Node]):
        """The compiled loop library ``lib`` if it can run these instances (initialized), or None
        (saying why once, unless the caller asked for the Python loop: ``lib`` is None)."""
        if not self.use_compiled_loop:
            return None
        if lib is None:
            _warn_once(unavailable_reason() or "the compiled loop is unavailable")
            return None
        lacking = [node.name for node in nodes if not hasattr(node.inst, "loop_handles")]
        if lacking:
            _warn_once(f"the instances of {', '.join(lacking)} offer no loop handles")
            return None
        adaptive = [node.name for node in nodes if self.interfaces[node.name] == MODEL_EXCHANGE
                    and node.inst.loop_handles() is None]
        if adaptive:
            _warn_once(f"the model-exchange component(s) {', '.join(adaptive)} are integrated by "
                       f"{self.settings.integration.solver}, which runs in Python")
            return None
        return lib

    def _run_python(self, nodes: Sequence[_Node], recorder: Recorder) -> None:
        """The communication points in Python, keeping ``self.steps_done`` current (also when an
        FMU error ends the run)."""
        s = self.settings
        gauss_seidel = s.algorithm == "gauss-seidel"
        h, t0, n_steps = s.step, self.t0, self.n
        record = recorder.record
        stop = self.stop.flag if self.stop is not None else None
        progress = self.progress
        insts = [node.inst for node in nodes]
        row = np.empty(sum(node.outputs.n for node in nodes))
        slices, start = [], 0
        for node in nodes:
            slices.append((node, slice(start, start + node.outputs.n)))
            start += node.outputs.n
        for k in range(n_steps + 1):
            t = t0 + k * h
            for inst in insts:  # so that an error in the exchange names this time
                inst.time = t
            if gauss_seidel:
                self._propagate(nodes)
            else:
                for node in nodes:
                    node.inst.get(node.outputs)
                for node in nodes:
                    if node.inputs.n:
                        self._gather(node)
                        node.inst.set(node.inputs)
            for node, sl in slices:
                row[sl] = node.outputs.values
            record(t, row)
            if k == n_steps:
                break
            if stop is not None and stop.value:
                raise _Stopped(t)
            if progress is not None and k % PROGRESS_POINTS == 0:
                progress(t)
            for inst in reversed(insts):  # consumers first: see the module doc
                inst.do_step(t, h)
            self.steps_done = k + 1

    def _run_compiled(self, lib, nodes: Sequence[_Node], recorder: Recorder) -> None:
        """The communication points in the compiled loop of :mod:`cosim.engine.loop`, writing the rows
        straight into the recorder's buffer, a block at a time; same semantics as
        :meth:`_run_python`."""
        s = self.settings
        loop = CompiledLoop(lib, nodes, jacobi=s.algorithm == "jacobi")
        stop = self.stop.flag if self.stop is not None else None
        k, last = 0, self.n
        while k <= last:
            # a block at a time, so that signal handlers and the progress report run in between
            block = recorder.reserve(min(last + 1 - k, PROGRESS_POINTS))
            written = loop.run(self.t0, s.step, k, block, last, stop)
            if written < 0:
                f = loop.failure
                failed_in_step = f.function == STEP
                recorder.commit(f.tick - k + (1 if failed_in_step else 0))
                self.steps_done = f.tick
                inst = nodes[f.node].inst
                inst.time = self.t0 + f.tick * s.step
                function = loop.failed_function()
                if failed_in_step and self.interfaces[inst.component] == MODEL_EXCHANGE and f.status in (
                        TERMINATED, STEP_EVENT, NONFINITE_STATE):
                    raise inst.step_failure({TERMINATED: TERMINATE, STEP_EVENT: EVENT_ASKED,
                                             NONFINITE_STATE: NONFINITE}[f.status])
                if f.status == TERMINATED:
                    raise FMUError(inst.component, function, "fmi3OK with terminateSimulation = true", inst.time,
                                   inst.last_log, fmu=inst.fmu_path.name, messages=inst.last_messages)
                inst.note_status(f.status)
                raise inst.error(function, f.status)
            recorder.commit(written)
            k += written
            self.steps_done = min(k, last)
            if k <= last and stop is not None and stop.value:
                self.steps_done = k - 1
                raise _Stopped(self.t0 + (k - 1) * s.step)
            if self.progress is not None and k <= last:
                self.progress(self.t0 + (k - 1) * s.step)

    def _result(self, recorder, columns, steps, wall, error=None) -> RunResult:
        """The run's result; when streaming, the rows are in the CSV file only (reading them
        back would cost the memory streaming saves), and ``result`` has no rows."""
        if recorder is None or self.settings.stream_to is not None:
            result = np.empty(0, dtype=result_dtype(columns))
        else:
            result = recorder.result()
        return RunResult(result, self.settings, steps, wall, error is None, error, columns,
                         results_path=self.settings.stream_to, loop=self.loop,
                         time_reached=recorder.last_time if recorder is not None else None)


def _index(positions: list[int]) -> slice | np.ndarray:
    """A slice where the positions are consecutive (cheaper to copy through), else an index array."""
    start = positions[0]
    if positions == list(range(start, start + len(positions))):
        return slice(start, start + len(positions))
    return np.array(positions)


def run_system(system: System, settings: RunSettings = RunSettings(), **kwargs) -> RunResult:
    """Pre-flight check and co-simulate ``system``; see :class:`Master`."""
    return Master(system, settings, **kwargs).run()

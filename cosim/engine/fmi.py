"""FMI 2.0 and 3.0 co-simulation instances on fmpy: batched, preallocated access and safe teardown.

This is the layer under the master: one instance per component, :class:`Fmi2Instance`
(wrapping ``fmpy.fmi2.FMU2Slave``) or :class:`Fmi3Instance` (wrapping ``fmpy.fmi3.FMU3Slave``),
with the same interface; :func:`instance_for` picks the class from the model description's
``fmiVersion``, so one system may mix FMI 2.0 and 3.0 components. The hot calls
(``fmi2GetReal``/``fmi3GetFloat64``, ``fmi2SetReal``/``fmi3SetFloat64``, ``fmi2DoStep``/
``fmi3DoStep``) go straight to the library with preallocated ctypes buffers of float64; every
status is checked and a non-OK one raises :class:`~cosim.errors.FMUError` naming component,
function, status, time and the FMU's last log message.
"""

from __future__ import annotations

import contextlib
import ctypes
import enum
import itertools
import threading
import weakref
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi2 import calloc as fmi2_calloc, free as fmi2_free
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from fmpy.model_description import ModelDescription

from cosim.archives import unpack
from cosim.engine.interfaces import unsupported_fmi_version
from cosim.errors import FMUError, FMULoadError
from cosim.files import scratch_dir

try:  # fmpy's C logger proxy, missing on some platforms
    from fmpy.logging import addLoggerProxy
except Exception:  # pragma: no cover - fmpy raises whatever loading its library raises
    addLoggerProxy = None

OK, WARNING, DISCARD, ERROR, FATAL = range(5)

#: The interfaces, by the attribute of fmpy's model description that describes each.
CO_SIMULATION, MODEL_EXCHANGE = "coSimulation", "modelExchange"
#: ... and by name in messages.
INTERFACE_NAMES = {CO_SIMULATION: "co-simulation", MODEL_EXCHANGE: "model exchange"}


def offered_interfaces(model_description: ModelDescription) -> tuple[str, ...]:
    """The interfaces (:data:`CO_SIMULATION`, :data:`MODEL_EXCHANGE`) an FMU offers."""
    return tuple(i for i in (CO_SIMULATION, MODEL_EXCHANGE) if getattr(model_description, i) is not None)

_lock = threading.Lock()
_extracted: dict[tuple[str, float], Path] = {}


def extracted(fmu: Path) -> Path:
    """The FMU unpacked into this process's scratch folder (:func:`cosim.files.scratch_dir`,
    removed when the process ends), once per file and modification time; the archive is
    checked first (:func:`cosim.archives.unpack`: no member outside it, bounded size)."""
    fmu = Path(fmu).resolve()
    key = (str(fmu), fmu.stat().st_mtime)
    with _lock:
        if key not in _extracted:
            _extracted[key] = unpack(fmu, scratch_dir() / f"fmu{len(_extracted)}_{fmu.stem}", "FMU")
        return _extracted[key]


class RealBuffer:
    """Value references and a value buffer that ctypes and numpy share."""

    def __init__(self, vrs: Sequence[int]) -> None:
        n = len(vrs)
        self.n = n
        self.vr = (ctypes.c_uint * n)(*vrs)
        self.c_values = (ctypes.c_double * max(n, 1))()
        self.values = np.ctypeslib.as_array(self.c_values)[:n]

    def part(self, start: int, stop: int) -> RealBuffer:
        """The references and values ``start`` to ``stop`` (excluded), sharing this buffer's memory."""
        part = object.__new__(RealBuffer)
        part.n = n = stop - start
        part.vr = (ctypes.c_uint * max(n, 1)).from_buffer(self.vr, start * ctypes.sizeof(ctypes.c_uint)) \
            if n else (ctypes.c_uint * 1)()
        part.c_values = (ctypes.c_double * max(n, 1)).from_buffer(self.c_values, start * 8) \
            if n else (ctypes.c_double * 1)()
        part.values = self.values[start:stop]
        part._whole = self  # keep the memory alive
        return part


class State(enum.Enum):
    """Where an instance is in its life; one attribute, :attr:`_Instance.state`, owned by the
    instance (the pool asks it, and calls the instance's methods to change it)."""

    NEW = "not instantiated"
    LIVE = "instantiated"  # every FMI call allowed
    DISCARDED = "a call was discarded"  # may terminate and free; never reused
    ERROR = "a call returned error"  # only fmi*FreeInstance allowed
    FATAL = "a call returned fatal"  # nothing may be called any more
    TERMINATED = "terminated"  # may be reset (back to LIVE) or freed
    FREED = "freed"


#: The state a failed call's status leads to.
_FAILURE_STATES = {DISCARD: State.DISCARDED, ERROR: State.ERROR, FATAL: State.FATAL}
#: How bad each state is: a later failure never makes the state less severe.
_SEVERITY = {State.DISCARDED: 1, State.ERROR: 2, State.FATAL: 3}


class _Instance:
    """What the FMI 2.0 and 3.0 instances share: model description, log, errors, the lifecycle.

    Subclasses create ``self.fmu`` (an fmpy ``FMU2Slave`` or ``FMU3Slave``). Every call but the
    hot ones goes through fmpy's typed methods inside :meth:`_calling`, which turns fmpy's
    ``FMICallException`` into :class:`FMUError` (component, function, status, time, log) and
    updates :attr:`state`; the hot calls (get, set, step) are bound by hand once per
    instantiation and checked by :meth:`_check`.
    """

    #: FMI function name prefix, e.g. "fmi2"
    prefix = ""
    #: the fmpy class of the FMU (FMU2Slave, FMU3Slave; FMU2Model, FMU3Model for model exchange)
    slave_class: type = FMU2Slave
    #: the interface the instance runs, by the model description's attribute of it
    interface = CO_SIMULATION

    def __init__(self, component: str, fmu_path: Path, model_description: ModelDescription | None = None,
                 *, log_depth: int = 20) -> None:
        self.component = component
        self.fmu_path = Path(fmu_path)
        self.md = model_description or read_model_description(str(fmu_path))
        described = getattr(self.md, self.interface)
        if described is None:
            offered = ", ".join(INTERFACE_NAMES[i] for i in offered_interfaces(self.md)) or "no interface"
            raise FMUError(component, f"{self.prefix}Instantiate",
                           f"the FMU offers no {INTERFACE_NAMES[self.interface]} (it offers {offered})",
                           fmu=self.fmu_path.name)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.log: deque[tuple[int, str]] = deque(maxlen=log_depth)  # (status, message)
        self.time: float | None = None
        self.state = State.NEW
        self.unzipdir = extracted(self.fmu_path)
        try:
            self.fmu = self.slave_class(
                guid=self.md.guid, unzipDirectory=str(self.unzipdir),
                modelIdentifier=described.modelIdentifier, instanceName=component,
            )
        except Exception as exc:  # fmpy raises a bare Exception for a missing or unloadable library
            raise FMULoadError(component, self.fmu_path.name,
                               str(exc).replace(str(self.unzipdir) + "/", "").rstrip(".")) from None

    # -- logging --------------------------------------------------------------------

    def _record(self, status: int, message: bytes | str) -> None:
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.log.append((int(status), text.strip()))

    @property
    def last_messages(self) -> list[str]:
        """The FMU's last messages of warning status or worse (up to three, oldest first),
        or else its last message; none if it logged nothing."""
        if not self.log:
            return []
        # a cause reported again (a get that could not compute the outputs, then the step that
        # fails for it; the FMU's own message, then its native layer's report of the exception)
        # is given once, in its first words
        serious, causes = [], set()
        for status, text in self.log:
            if status >= WARNING and _cause(text) not in causes:
                causes.add(_cause(text))
                serious.append(text)
        return serious[-3:] or [self.log[-1][1]]

    @property
    def last_log(self) -> str | None:
        """:attr:`last_messages` joined by `` | ``; None if the FMU logged nothing."""
        return " | ".join(self.last_messages) or None

    # -- errors ---------------------------------------------------------------------

    def error(self, function: str, status: int | str) -> FMUError:
        return FMUError(self.component, function, status, self.time, self.last_log, fmu=self.fmu_path.name,
                        messages=self.last_messages)

    def note_status(self, status: int) -> None:
        """Move :attr:`state` on after a call returned ``status`` (discard, error or fatal)."""
        failed = _FAILURE_STATES.get(status)
        if failed is not None and _SEVERITY.get(self.state, 0) < _SEVERITY[failed]:
            self.state = failed

    def _check(self, function: str, status: int) -> None:
        """The status of a hand-bound (hot) call: a failure raises :class:`FMUError`."""
        if status > WARNING:
            self.note_status(status)
            raise self.error(function, status)

    @contextlib.contextmanager
    def _calling(self, function: str) -> Iterator[None]:
        """Around a call of fmpy's typed API: its ``FMICallException`` becomes :class:`FMUError`."""
        try:
            yield
        except FMICallException as exc:
            self.note_status(exc.status)
            raise self.error(exc.function, exc.status) from None

    # -- lifecycle ------------------------------------------------------------------

    def instantiate(self, logging_on: bool = True) -> None:
        """Instantiate the FMU (``logging_on`` is passed on: pythonfmu FMUs deliver even their
        error messages only when it is true, so it is on by default) and bind the hot calls."""
        if self.state not in (State.NEW, State.FREED):
            raise FMUError(self.component, f"{self.prefix}Instantiate", f"the instance is {self.state.value}",
                           fmu=self.fmu_path.name)
        try:
            self._instantiate(logging_on)
        except Exception as exc:  # fmpy raises a bare Exception when the FMU returns no instance
            raise FMUError(self.component, self._instantiate_function, "failed", None,
                           self.last_log or str(exc), fmu=self.fmu_path.name,
                           messages=self.last_messages or [str(exc)]) from None
        self.state = State.LIVE
        self._c = self.fmu.component
        self._bind_hot_calls(ctypes.PyDLL(self.fmu.dll._name))

    def reset(self) -> None:
        """Back to the state right after instantiation (``fmi2Reset``/``fmi3Reset``)."""
        with self._calling(f"{self.prefix}Reset"):
            self.fmu.reset()
        self.state = State.LIVE

    def terminate(self) -> bool:
        """Terminate a live instance; True if it is now terminated (reusable by :meth:`reset`)."""
        if self.state is not State.LIVE and self.state is not State.DISCARDED:
            return False
        try:
            with self._calling(f"{self.prefix}Terminate"):
                self.fmu.terminate()
        except FMUError:
            return False
        if self.state is State.LIVE:
            self.state = State.TERMINATED
        return self.state is State.TERMINATED

    def free(self) -> None:
        """Terminate and free, as far as the state allows: after an error status only free
        (FMI allows nothing else then), after a fatal one nothing at all."""
        if self.state in (State.NEW, State.FREED, State.FATAL):
            return
        try:
            if self.state in (State.LIVE, State.DISCARDED):
                self.terminate()
        finally:
            if self.state is not State.FATAL:  # a fatal terminate: nothing more may be called
                self._free_instance()  # fmpy's typed binding, without unloading the library
                self.fmu.component = None
                self.state = State.FREED

    def terminate_and_free(self) -> None:
        """End of a run: terminate and free (see :meth:`free`)."""
        self.free()


def _fmi2_log_dispatch(env, instance_name, status, category, message) -> None:
    instance = _FMI2_LOGGERS.get(env or 0)
    if instance is not None:
        instance._logger(env, instance_name, status, category, message)


#: FMI 2.0 instances by the componentEnvironment their FMU passes back to the logger. fmpy's
#: printf proxy (``addLoggerProxy``) keeps one logger for the whole process, the last one it
#: was given, so every FMI 2.0 instance registers this one dispatcher, which hands each
#: message to the instance it belongs to (a per-instance callback would receive the messages
#: of every FMU instantiated before it).
_FMI2_LOGGERS: weakref.WeakValueDictionary[int, Fmi2Instance] = weakref.WeakValueDictionary()
_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_fmi2_log_dispatch)
_FMI2_ENVIRONMENTS = itertools.count(1)


class Fmi2Instance(_Instance):
    """One FMI 2.0 co-simulation instance of a component."""

    prefix = "fmi2"
    slave_class = FMU2Slave

    def _logger(self, env, instance_name, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self._record(status, text.replace("%%", "%"))  # FMI 2.0 messages are printf formats

    # -- lifecycle ------------------------------------------------------------------

    _instantiate_function = "fmi2Instantiate"

    def _instantiate(self, logging_on: bool) -> None:
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _FMI2_LOGGER
        self._environment = next(_FMI2_ENVIRONMENTS)
        _FMI2_LOGGERS[self._environment] = self
        callbacks.componentEnvironment = self._environment
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmi2_calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmi2_free)
        if addLoggerProxy is not None:  # fmpy's C proxy formats the printf-style arguments of the log message
            addLoggerProxy(ctypes.byref(callbacks))
        self._callbacks = callbacks  # keep the ctypes callbacks alive as long as the instance
        self.fmu.instantiate(visible=False, callbacks=callbacks, loggingOn=logging_on)

    def _bind_hot_calls(self, dll: ctypes.PyDLL) -> None:
        self._get_real, self._set_real, self._do_step = dll.fmi2GetReal, dll.fmi2SetReal, dll.fmi2DoStep
        self._get_real.restype = self._set_real.restype = self._do_step.restype = ctypes.c_int
        buffers = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t, ctypes.POINTER(ctypes.c_double)]
        self._get_real.argtypes = self._set_real.argtypes = buffers
        self._do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]

    def _free_instance(self) -> None:
        self.fmu.fmi2FreeInstance(self.fmu.component)

    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        self.time = start_time
        with self._calling("fmi2SetupExperiment"):
            self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)

    def enter_initialization_mode(self) -> None:
        with self._calling("fmi2EnterInitializationMode"):
            self.fmu.enterInitializationMode()

    def exit_initialization_mode(self) -> None:
        with self._calling("fmi2ExitInitializationMode"):
            self.fmu.exitInitializationMode()

    def set_start_values(self, values: dict[str, object]) -> None:
        """Set parameters and start values by name (before initialization)."""
        for name, value in values.items():
            var = self.variables[name]
            with self._calling(f"fmi2Set{var.type}"):
                if var.type == "Real":
                    self.fmu.setReal([var.valueReference], [float(value)])
                elif var.type in ("Integer", "Enumeration"):
                    self.fmu.setInteger([var.valueReference], [int(value)])
                elif var.type == "Boolean":
                    self.fmu.setBoolean([var.valueReference], [bool(value)])
                else:
                    self.fmu.setString([var.valueReference], [str(value)])

    # -- hot path -------------------------------------------------------------------

    def get(self, buf: RealBuffer) -> None:
        if buf.n:
            self._check("fmi2GetReal", self._get_real(self._c, buf.vr, buf.n, buf.c_values))

    def set(self, buf: RealBuffer) -> None:
        if buf.n:
            self._check("fmi2SetReal", self._set_real(self._c, buf.vr, buf.n, buf.c_values))

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        status = self._do_step(self._c, t, h, 1)
        if status > WARNING:
            self._check("fmi2DoStep", status)

    def loop_handles(self) -> tuple[int, int, int, int, int]:
        """(FMI major version, instance, fmi2GetReal, fmi2SetReal, fmi2DoStep) as addresses,
        for the compiled stepping loop of :mod:`cosim.engine.loop`."""
        return (2, self._c, *(ctypes.cast(f, ctypes.c_void_p).value for f in (self._get_real, self._set_real, self._do_step)))


class Fmi3Instance(_Instance):
    """One FMI 3.0 co-simulation instance of a component; the interface of :class:`Fmi2Instance`.

    FMI 3.0 has no ``setupExperiment``: :meth:`setup_experiment` keeps start and stop time
    for ``fmi3EnterInitializationMode``. Steps are taken without event mode or early return;
    an FMU that asks to terminate the simulation in ``fmi3DoStep`` raises :class:`FMUError`.
    """

    prefix = "fmi3"
    slave_class = FMU3Slave
    _start_time = 0.0  # of the experiment, kept by setup_experiment for fmi3EnterInitializationMode
    _stop_time: float | None = None

    def _logger(self, env, status, category, message) -> None:
        self._record(status, message)  # FMI 3.0 messages are plain text

    # -- lifecycle ------------------------------------------------------------------

    _instantiate_function = "fmi3InstantiateCoSimulation"

    def _instantiate(self, logging_on: bool) -> None:
        self.fmu.instantiate(visible=False, loggingOn=logging_on, logMessage=self._logger)

    def _bind_hot_calls(self, dll: ctypes.PyDLL) -> None:
        self._get_float64, self._set_float64, self._do_step = dll.fmi3GetFloat64, dll.fmi3SetFloat64, dll.fmi3DoStep
        self._get_float64.restype = self._set_float64.restype = self._do_step.restype = ctypes.c_int
        buffers = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t, ctypes.POINTER(ctypes.c_double),
                   ctypes.c_size_t]
        self._get_float64.argtypes = self._set_float64.argtypes = buffers
        self._do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                                  ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_bool),
                                  ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_double)]
        self._event = ctypes.c_bool(False)
        self._terminate = ctypes.c_bool(False)
        self._early = ctypes.c_bool(False)
        self._last_time = ctypes.c_double(0.0)
        self._step_flags = (ctypes.byref(self._event), ctypes.byref(self._terminate),
                            ctypes.byref(self._early), ctypes.byref(self._last_time))

    def _free_instance(self) -> None:
        self.fmu.fmi3FreeInstance(self.fmu.component)

    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        self.time = self._start_time = start_time
        self._stop_time = stop_time

    def enter_initialization_mode(self) -> None:
        with self._calling("fmi3EnterInitializationMode"):
            self.fmu.enterInitializationMode(startTime=self._start_time, stopTime=self._stop_time)

    def exit_initialization_mode(self) -> None:
        with self._calling("fmi3ExitInitializationMode"):
            self.fmu.exitInitializationMode()

    def set_start_values(self, values: dict[str, object]) -> None:
        """Set parameters and start values by name (before initialization), with fmpy's setter
        of the variable's type (an Enumeration is an Int64)."""
        for name, value in values.items():
            var = self.variables[name]
            kind = "Int64" if var.type == "Enumeration" else var.type
            convert = {"Boolean": bool, "String": str}.get(kind, float if kind.startswith("Float") else int)
            with self._calling(f"fmi3Set{kind}"):
                getattr(self.fmu, f"set{kind}")([var.valueReference], [convert(value)])

    # -- hot path -------------------------------------------------------------------

    def get(self, buf: RealBuffer) -> None:
        if buf.n:
            self._check("fmi3GetFloat64", self._get_float64(self._c, buf.vr, buf.n, buf.c_values, buf.n))

    def set(self, buf: RealBuffer) -> None:
        if buf.n:
            self._check("fmi3SetFloat64", self._set_float64(self._c, buf.vr, buf.n, buf.c_values, buf.n))

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        status = self._do_step(self._c, t, h, True, *self._step_flags)
        if status > WARNING:
            self._check("fmi3DoStep", status)
        if self._terminate.value:
            raise FMUError(self.component, "fmi3DoStep", "fmi3OK with terminateSimulation = true", t,
                           self.last_log, fmu=self.fmu_path.name, messages=self.last_messages)

    def loop_handles(self) -> tuple[int, int, int, int, int]:
        """(FMI major version, instance, fmi3GetFloat64, fmi3SetFloat64, fmi3DoStep) as
        addresses, for the compiled stepping loop of :mod:`cosim.engine.loop`."""
        return (3, self._c, *(ctypes.cast(f, ctypes.c_void_p).value
                              for f in (self._get_float64, self._set_float64, self._do_step)))


#: Instance class per major FMI version.
INSTANCE_CLASSES: dict[str, type[_Instance]] = {"2": Fmi2Instance, "3": Fmi3Instance}

FmiInstance = Fmi2Instance | Fmi3Instance


def unsupported_version(model_description: ModelDescription) -> str | None:
    """Why an FMU of this model description cannot run here (its FMI version), or None."""
    return unsupported_fmi_version(model_description.fmiVersion)


def instance_class(component: str, fmu_path: Path, model_description: ModelDescription,
                   classes: Mapping[str, type] = INSTANCE_CLASSES) -> type:
    """The class among ``classes`` (by major FMI version) of a component's instances; an
    :class:`~cosim.errors.FMUError` for a version that is not supported."""
    reason = unsupported_version(model_description)
    if reason is not None:
        raise FMUError(component, "instantiate", reason, fmu=Path(fmu_path).name)
    return classes[model_description.fmiVersion.split(".")[0]]


def instance_for(component: str, fmu_path: Path, model_description: ModelDescription | None = None,
                 **kwargs) -> FmiInstance:
    """The :class:`Fmi2Instance` or :class:`Fmi3Instance` for an FMU, by its ``fmiVersion``."""
    md = model_description or read_model_description(str(fmu_path))
    return instance_class(component, fmu_path, md)(component, fmu_path, md, **kwargs)


def _cause(text: str) -> str:
    """What the first line of a log message says after its "<model> '<instance>': <where>: " head."""
    parts = text.split("\n", 1)[0].split(": ", 2)
    return parts[2] if len(parts) == 3 else text

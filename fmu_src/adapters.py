"""The adapter logic of the project's FMUs, independent of the FMI version.

Each adapter (:class:`PlantAdapter`, :class:`ControllerAdapter`, :class:`ReferenceAdapter`,
:class:`OceanCurrentAdapter`) registers its variables from the port tuples of
:mod:`fmu_src.interface` and the parameter tables of the pure packages, builds the pure
model from the parameters, gathers inputs, calls the pure code and scatters outputs, and
saves and restores its complete state. What differs between FMI 2.0 and FMI 3.0 (the
variable classes, the names of the get/set calls, the log status) is supplied by a *binding*
base class: :class:`fmu_src.slave.Fmi2Slave` (pythonfmu) or :class:`fmu_src.slave3.Fmi3Slave`
(pythonfmu3). An FMU's slave class is then one line in its script, an adapter combined with
a binding::

    class AUVPlant(PlantAdapter, Fmi2Slave)     # fmu_src/auv_plant.py
    class AUVPlant(PlantAdapter, Fmi3Slave)     # fmu_src/auv_plant_fmi3.py

A binding provides ``_declare(name, vr, start, causality, description)`` (create and register
the FMI variable whose value lives in ``self._values[vr]``) and ``log_error(message)``.
This module imports neither pythonfmu nor pythonfmu3, so the same file serves both.
"""

from __future__ import annotations

import ctypes
import functools
import json
import math
import os
import traceback
from collections.abc import Callable, Sequence
from typing import Any

from auv_model import AUVModel, PlantSettings, VehicleParameters, relative_velocity, settings_table
from auv_model import parameter_table as vehicle_table
from auv_model.current import CurrentParameters, OceanCurrent, current_table
from auv_model.errors import NonFiniteError, ParameterError
from auv_model.kinetics import ZERO3
from auv_model.integrators import substep_count
from auv_model.parameters import SUBSTEP_LIMIT_MESSAGE, check_initial_state, initial_state_problems
from auv_model.tables import from_values, names
from controller import BacksteppingController, ControllerParameters
from controller.sampling import DigitalController
from controller import parameter_table as controller_table
from controller.reference import Spiral, reference_table

from .interface import (CONTROLLER_INPUTS, CONTROLLER_OUTPUTS, CURRENT, ETA0, NU0, PLANT_INPUTS, PLANT_OUTPUTS,
                        REFERENCE_OUTPUTS, STATE_DERIVATIVES, TAU, V_C, described)

#: Resource file with the parameter defaults an FMU was built with (name -> value).
START_VALUES_FILE = "start_values.json"

#: Causalities, as the names of pythonfmu's and pythonfmu3's causality enums.
INPUT, OUTPUT, PARAMETER, INDEPENDENT, LOCAL = "input", "output", "parameter", "independent", "local"

#: The variable types of the adapters (FMI 2.0 names; the FMI 3.0 binding says Float64 for Real
#: and Int32 for Integer). A variable's type is that of its start value: float, bool, int, str.
REAL, BOOLEAN, INTEGER, STRING = "Real", "Boolean", "Integer", "String"

#: The range of an FMI Integer (FMI 2.0 fmi2Integer, FMI 3.0 Int32: 32-bit signed).
INTEGER_RANGE = (-2**31, 2**31 - 1)


def variable_kind(start: Any) -> str:
    """The variable type (:data:`REAL`, ...) of a variable whose start value is ``start``."""
    if isinstance(start, bool):
        return BOOLEAN
    if isinstance(start, int):
        return INTEGER
    if isinstance(start, str):
        return STRING
    return REAL


def typed_value(kind: str, value: Any) -> Any:
    """``value`` as a value of a variable of type ``kind`` (bool, int or str), or ValueError saying
    what was expected: an Integer takes a whole number in :data:`INTEGER_RANGE`, a String a str."""
    if kind == BOOLEAN:
        return bool(value)
    if kind == INTEGER:
        low, high = INTEGER_RANGE
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ValueError(f"must be a whole number from {low} to {high}, got {value!r}")
        return int(value)
    if kind == STRING:
        if not isinstance(value, str):
            raise ValueError(f"must be a string, got {value!r}")
        return value
    return value

#: Lifecycle phases of an instance.
INSTANTIATED, INITIALIZING, STEPPING, FAILED = "instantiated", "initialization", "step", "failed"


class FmuCallError(ValueError):
    """An importer's call the FMU refuses (unknown value reference, wrong type, a variable that
    cannot be set); the message says which and why."""


def _article(word: str) -> str:
    return "an" if word[0].lower() in "aeiou" else "a"  # (Integer, Int32, input, output, ...)


def _listed(vrs: list[Any]) -> str:
    return str(vrs[0]) if len(vrs) == 1 else str(vrs)


def causality_name(causality: Any) -> str:
    """``"input"`` for ``"input"``, ``Fmi2Causality.input`` or ``Fmi3Causality.input``."""
    return getattr(causality, "name", causality)


def _run(vrs: list[int], size: int) -> slice | None:
    """The slice that ``vrs`` spells out if it is a run of consecutive value references below ``size``."""
    if vrs and vrs[0] >= 0 and vrs[-1] < size and vrs == list(range(vrs[0], vrs[0] + len(vrs))):
        return slice(vrs[0], vrs[-1] + 1)
    return None


class AdapterCore:
    """State and lifecycle shared by every adapter, for either FMI version.

    Every variable's value lives in ``self._values[vr]`` (value references are assigned in
    registration order); the binding's batched get/set calls work on that list. Adapters
    implement :meth:`_initialize` (build the pure model from the parameters), :meth:`_refresh`
    (recompute outputs after inputs changed), :meth:`_step` and
    :meth:`_internal_state`/:meth:`_restore_internal_state`.
    """

    author = "auv-cosim"
    license = "MIT"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._values: list[Any] = []
        self._start_values: list[Any] = []  # by value reference, as registered (for reset_instance)
        self._vr: dict[str, int] = {}
        self._names: list[str] = []  # by value reference
        self._kinds: list[str] = []  # REAL, BOOLEAN, INTEGER or STRING, by value reference
        self._causalities: list[str] = []  # by value reference
        #: value reference -> the check of a value set for it (parameters and initial states):
        #: returns the value as stored, raises ParameterError naming the variable and its range
        self._checks: dict[int, Callable[[Any], Any]] = {}
        self._time_vr: int | None = None
        self._start_overrides = self._read_start_overrides()
        self._clear()

    def _clear(self) -> None:
        """The state of a new instance besides its variables' values, set at construction and by
        :meth:`reset_instance` (adapters extend it with what their initialization builds)."""
        self._phase = INSTANTIATED
        self._dirty = True
        self.time = 0.0
        self.start_time = 0.0
        # the last value references of a get and of a set, and the slice they form if consecutive
        self._get_key: list[int] | None = None
        self._get_slice: slice | None = None
        self._set_key: list[int] | None = None
        self._set_slice: slice | None = None

    def reset_instance(self) -> None:
        """FMI Reset: back to the state right after instantiation (every variable at its start
        value, no model built), keeping the registered variables. The native FMI layer calls it
        for fmi2Reset/fmi3Reset instead of creating a new slave, which costs a registration of
        every variable."""
        self._values[:] = self._start_values
        self._clear()

    def _read_start_overrides(self) -> dict[str, Any]:
        """Parameter defaults this FMU was built with, where they differ from the tables
        (``resources/start_values.json``, written by ``auv-cosim build --param``)."""
        if not self.resources:
            return {}
        path = os.path.join(self.resources, START_VALUES_FILE)
        if not os.path.isfile(path):
            return {}
        with open(path, encoding="utf-8") as f:
            return dict(json.load(f))

    # -- registration -------------------------------------------------------------------

    def _register(self, name: str, start: Any, causality: Any, description: str) -> int:
        """Register one variable; ``causality`` is a name or a pythonfmu/pythonfmu3 enum member."""
        causality = causality_name(causality)
        if causality == PARAMETER and name in self._start_overrides:
            override = self._start_overrides[name]
            start = type(start)(override) if variable_kind(start) == REAL else typed_value(variable_kind(start), override)
        vr = len(self._values)
        self._values.append(start)
        self._start_values.append(start)
        self._vr[name] = vr
        self._names.append(name)
        self._kinds.append(variable_kind(start))
        self._causalities.append(causality)
        if causality == INDEPENDENT:
            self._time_vr = vr
        self._declare(name, vr, start, causality, description)
        return vr

    def _declare(self, name: str, vr: int, start: Any, causality: str, description: str) -> None:
        raise NotImplementedError("provided by the FMI binding (fmu_src.slave or fmu_src.slave3)")

    def register_table(self, table: Sequence[tuple[str, Any, str, str]],
                       check: Callable[[str, Any], Any] | None = None) -> list[int]:
        """Register (name, default, unit, description) rows as parameters; ``check(name, value)``
        validates a value set for one of them (see :attr:`_checks`)."""
        vrs = [
            self._register(name, default, PARAMETER, f"{desc} [{unit}]" if unit else desc)
            for name, default, unit, desc in table
        ]
        if check is not None:
            for vr, (name, *_) in zip(vrs, table):
                self._checks[vr] = functools.partial(check, name)
        return vrs

    def register_ports(self, names: Sequence[str], causality: Any) -> slice:
        """Register consecutive ports; returns the slice of their value references."""
        start = 0.0 if causality_name(causality) == INPUT else None
        vrs = [self._register(n, start, causality, described(n)) for n in names]
        return slice(vrs[0], vrs[-1] + 1)

    def parameter_values(self, names: Sequence[str]) -> dict[str, Any]:
        return {n: self._values[self._vr[n]] for n in names}

    # -- batched access (the bindings' get/set calls) ---------------------------------
    #
    # Every typed get and set of either binding comes here with the FMI function's name and
    # the type it reads or writes. The value references of a call are checked once (known,
    # of that type, settable); an importer that repeats a call with the same references (the
    # master, every step) takes the fast path. A refused call logs one line naming the FMU,
    # the function and the cause, and raises: the importer gets an error status.

    def _get_floats(self, vrs: list[int], function: str = "fmi2GetReal") -> list[float]:
        if self._dirty and self._phase in (INITIALIZING, STEPPING):
            self._safe_refresh(function)
        values = self._values
        if self._time_vr is not None:
            values[self._time_vr] = self.time
        if vrs == self._get_key:  # the importer asks for the same run of value references again
            return values[self._get_slice] if self._get_slice is not None else [values[vr] for vr in vrs]
        self._check_references(vrs, REAL, function)
        result = [values[vr] for vr in vrs]
        self._check_available(vrs, result, function)
        self._get_key, self._get_slice = vrs, _run(vrs, len(values))
        return result

    def _set_floats(self, vrs: list[int], values: list[float], function: str = "fmi2SetReal") -> None:
        store = self._values
        if vrs == self._set_key:  # the same inputs as last time (checked then)
            if self._set_slice is not None:
                store[self._set_slice] = values
            else:
                for vr, x in zip(vrs, values):
                    store[vr] = x
        else:
            checked = self._checked_values(vrs, values, REAL, function)
            for vr, x in zip(vrs, checked):
                store[vr] = x
            if not any(vr in self._checks for vr in vrs):  # inputs only: remember for the fast path
                self._set_key, self._set_slice = vrs, _run(vrs, len(store))
        self._dirty = True

    def _get_typed(self, vrs: list[int], kind: str, function: str) -> list[Any]:
        """A get of any type but Real (Boolean, Integer, String); outputs among them are
        recomputed first if the inputs changed."""
        self._check_references(vrs, kind, function)
        if (self._dirty and self._phase in (INITIALIZING, STEPPING)
                and any(self._causalities[vr] == OUTPUT for vr in vrs)):
            self._safe_refresh(function)
        result = [self._values[vr] for vr in vrs]
        self._check_available(vrs, result, function)
        return result

    def _set_typed(self, vrs: list[int], values: list[Any], kind: str, function: str) -> None:
        """A set of any type but Real: each value is converted (Boolean) or checked (Integer,
        String) as its type requires, then against its variable's range."""
        self._check_references(vrs, kind, function)
        typed = []
        for vr, x in zip(vrs, values):
            try:
                typed.append(typed_value(kind, x))
            except ValueError as exc:
                self._refuse(function, f"{self._names[vr]} (value reference {vr}) {exc}")
        checked = self._checked_values(vrs, typed, kind, function)
        for vr, x in zip(vrs, checked):
            self._values[vr] = x
        self._dirty = True

    def _check_references(self, vrs: list[int], kind: str, function: str) -> None:
        """Refuse value references this FMU does not have, or whose variable is not of ``kind``."""
        n = len(self._values)
        unknown = [vr for vr in vrs if not (isinstance(vr, int) and 0 <= vr < n)]
        if unknown:
            self._refuse(function, f"no variable has value reference {_listed(unknown)} "
                                   f"(the value references of this FMU are 0 to {n - 1})")
        wrong = [vr for vr in vrs if self._kinds[vr] != kind]
        if wrong:
            self._refuse(function, ", ".join(
                f"value reference {vr} ({self._names[vr]}) is {_article(self._type_name(self._kinds[vr]))} "
                f"{self._type_name(self._kinds[vr])} variable"
                for vr in wrong) + f", not {_article(self._type_name(kind))} {self._type_name(kind)}")

    def _checked_values(self, vrs: list[int], values: list[Any], kind: str, function: str) -> list[Any]:
        """``values`` for a set of ``vrs`` as they are stored: references known, of ``kind`` and
        settable in this phase, and each value inside its variable's valid range."""
        self._check_references(vrs, kind, function)
        causalities = self._causalities
        fixed = [vr for vr in vrs if causalities[vr] not in (INPUT, PARAMETER)]
        if fixed:
            self._refuse(function, ", ".join(
                f"{self._names[vr]} (value reference {vr}) is {_article(causalities[vr])} {causalities[vr]} "
                "and cannot be set" for vr in fixed))
        if self._phase in (STEPPING, FAILED):
            late = [vr for vr in vrs if causalities[vr] == PARAMETER]
            if late:
                self._refuse(function, ", ".join(
                    f"parameter {self._names[vr]} (value reference {vr}) is fixed after initialization"
                    for vr in late))
        checks = self._checks
        try:
            return [checks[vr](x) if vr in checks else x for vr, x in zip(vrs, values)]
        except ParameterError as exc:
            self._refuse(function, str(exc), exc)

    def _check_available(self, vrs: list[int], result: list[Any], function: str) -> None:
        """Refuse a get of outputs that have no value yet (before initialization mode)."""
        if None in result:
            missing = [vr for vr, x in zip(vrs, result) if x is None]
            self._refuse(function, ", ".join(f"{self._names[vr]} (value reference {vr})" for vr in missing)
                         + " has no value before initialization mode (outputs are computed from then on)")

    def _refuse(self, function: str, message: str, cause: Exception | None = None):
        """Log that ``function`` is refused because of ``message`` and raise (an error status)."""
        self.log_error(f"{self.modelName} '{self.instance_name}': {function}: {message}")
        self._before_escaping()
        raise (cause if cause is not None else FmuCallError(message))

    def _type_name(self, kind: str) -> str:
        """The FMI type name of ``kind`` in this binding's FMI version."""
        return kind

    def _before_escaping(self) -> None:
        """Called just before an exception leaves a method that pythonfmu or pythonfmu3 called.

        Both answer such an exception with an error status and by releasing their references
        to the slave, its class and its log queue (``cleanPyObject``) without forgetting the
        pointers: the importer's next call on the instance uses them, and freeing the instance
        releases them a second time, which frees live objects (seen as crashes in the garbage
        collector). One extra reference to each, never given back, keeps them valid for that.
        """
        for obj in (self, type(self), self.log_queue):
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))

    # -- lifecycle ----------------------------------------------------------------------

    def setup_experiment(self, start_time: float, stop_time: float | None = None, tolerance: float | None = None) -> None:
        self.start_time = self.time = float(start_time)

    def enter_initialization_mode(self) -> None:
        self._phase = INITIALIZING
        self._dirty = True

    def exit_initialization_mode(self) -> None:
        """Build the pure model from the parameters as set by the importer (after construction).

        An invalid parameter is logged as an error and raised: the importer gets an error
        status from ExitInitializationMode and the message names the parameter.
        """
        try:
            self._initialize()
        except Exception as exc:
            self._phase = FAILED
            self.log_error(f"{self.modelName} '{self.instance_name}': initialization failed: {exc}")
            self._before_escaping()
            raise
        self._phase = STEPPING
        self._dirty = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        """One communication step. Exceptions never escape (pythonfmu would lose them): the traceback goes to
        the FMI logger and the step is refused (Discard), leaving the state as it was."""
        if self._phase != STEPPING:
            self.log_error(f"{self.modelName} '{self.instance_name}': do_step at t = {current_time!r} s "
                           f"in phase '{self._phase}' (initialization missing or failed)")
            return False
        try:
            if not (step_size > 0.0 and math.isfinite(step_size)):
                raise ValueError(f"communication step size must be a finite number > 0 s, got {step_size!r}")
            self._step(current_time, step_size)
        except Exception as exc:
            self.log_error(
                f"{self.modelName} '{self.instance_name}': step from t = {current_time!r} s over {step_size!r} s "
                f"failed: {exc}\n{traceback.format_exc()}"
            )
            return False
        self.time = current_time + step_size
        self._dirty = True
        return True

    def _safe_refresh(self, function: str) -> None:
        try:
            self._refresh()
            self._dirty = False
        except Exception as exc:
            if self._phase == INITIALIZING:  # no outputs yet: the get is refused with the cause
                self._refuse(function, f"the outputs cannot be computed in initialization mode: {exc}", exc)
            # in a step: the outputs keep their last valid values, and the next do_step fails
            self.log_error(f"{self.modelName} '{self.instance_name}': outputs at t = {self.time!r} s "
                           f"could not be computed: {exc}")

    def log_error(self, message: str) -> None:
        raise NotImplementedError("provided by the FMI binding (fmu_src.slave or fmu_src.slave3)")

    # -- complete FMU state (internal state included) -------------------------------------------

    def _get_fmu_state(self) -> dict[str, Any]:
        return {
            "values": list(self._values), "phase": self._phase, "time": self.time, "dirty": self._dirty,
            "internal": self._internal_state(),
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self._values[:] = state["values"]
        self._phase = state["phase"]
        self.time = state["time"]
        self._dirty = True
        if self._phase == STEPPING:
            self._initialize(keep_state=True)
        self._restore_internal_state(state["internal"])

    # -- to be provided by the adapters ---------------------------------------------

    def _initialize(self, keep_state: bool = False) -> None:
        raise NotImplementedError

    def _refresh(self) -> None:
        """Recompute the outputs from the current inputs and state."""

    def _step(self, t: float, h: float) -> None:
        raise NotImplementedError

    def _internal_state(self) -> Any:
        return None

    def _restore_internal_state(self, state: Any) -> None:
        pass


# ================================================================================ plant

VEHICLE_NAMES = tuple(row[0] for row in vehicle_table())
SETTING_NAMES = tuple(row[0] for row in settings_table())



class PlantAdapter(AdapterCore):
    """Underactuated AUV plant of :mod:`auv_model` (inputs X, M, N and the ocean current;
    outputs eta, nu and nu_r).

    No direct feedthrough: outputs at t_k are the state at t_k. A step integrates the 6-DOF
    equations with tau held (zero-order hold) and the current v_c(t) = v_c(t_k) + v_c_dot(t_k)
    (t - t_k) (first-order hold) by the shared RK4 in ceil(h / max_substep) substeps, at most
    ``max_substeps`` of them. The velocity through the water nu_r at t_k is that of the state at
    t_k in the current the plant integrated with, at t_k (at the start: the current inputs of
    initialization).

    Model exchange (the native layer's protocol: :meth:`model_exchange` and the methods after it):
    the continuous states are x = [eta, nu], their derivatives the variables ``der(eta.x)`` ...
    ``der(nu.r)`` (:meth:`AUVModel.derivative_list`, or ``derivative_in_current`` in a current),
    computed from the states and the inputs as set; nu_r is that of the states in the current
    input (feedthrough). No events.
    """

    description = ("6-DOF underactuated AUV (Fossen model, Table 1 parameters) in an ocean current, "
                   "fixed-step RK4 over each step")

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._in = self.register_ports(PLANT_INPUTS, INPUT)
        self._out = self.register_ports(PLANT_OUTPUTS, OUTPUT)
        self.register_table(vehicle_table(), VehicleParameters.check_value)
        self._x0 = [self._register(n, 0.0, PARAMETER, described(n)) for n in ETA0 + NU0]
        for i, (vr, name) in enumerate(zip(self._x0, ETA0 + NU0)):
            self._checks[vr] = functools.partial(check_initial_state, i, name)
        self.register_table(settings_table(), PlantSettings.check_value)
        self._v_c = slice(self._in.start + len(TAU), self._in.start + len(TAU) + len(V_C))
        derivatives = [self._register(n, None, LOCAL, described(n)) for n in STATE_DERIVATIVES]
        self._der = slice(derivatives[0], derivatives[-1] + 1)
        self._model_exchange = False  # instantiated for model exchange (model_exchange())

    def _clear(self) -> None:
        super()._clear()
        self.model: AUVModel | None = None
        self.state = [0.0] * 12
        self.current: Sequence[float] = ZERO3  # the current (NED) the plant integrated with, at the state's time

    def _initialize(self, keep_state: bool = False) -> None:
        params = VehicleParameters(**self.parameter_values(VEHICLE_NAMES))
        settings = PlantSettings(**self.parameter_values(SETTING_NAMES))
        self.model = AUVModel(params, five_dof=settings.five_dof)
        self.max_substep, self.max_substeps = settings.max_substep, settings.max_substeps
        if keep_state:
            return
        x0 = [check_initial_state(i, n, self._values[vr]) for i, (n, vr) in enumerate(zip(ETA0 + NU0, self._x0))]
        problems = initial_state_problems(x0, {"five_dof": settings.five_dof}, ETA0 + NU0)
        if problems:
            raise ParameterError("; ".join(problems))
        self.state = x0
        self.current = self._checked_inputs(self._v_c, self.start_time)
        self._publish()

    def _refresh(self) -> None:
        if self.model is None:  # initialization mode: the initial state, in the current inputs as set
            x0 = [self._values[vr] for vr in self._x0]
            self._values[self._out] = [*x0, *relative_velocity(x0[:6], x0[6:], self._values[self._v_c])]
        elif self._model_exchange:  # the states as set, in the current input as it is now
            x = self.state
            self._values[self._out] = [*x, *relative_velocity(x, x[6:], self._values[self._v_c])]

    def _get_floats(self, vrs: list[int], function: str = "fmi2GetReal") -> list[float]:
        der = self._der
        if self._phase in (INITIALIZING, STEPPING) and any(der.start <= vr < der.stop for vr in vrs):
            self._values[der] = self._derivatives_for(function)  # the derivatives, computed when asked for
        return super()._get_floats(vrs, function)

    def _publish(self) -> None:
        x = self.state
        self._values[self._out] = [*x, *relative_velocity(x, x[6:], self.current)]

    def _checked_inputs(self, ports: slice, t: float) -> list[float]:
        """The values of the inputs ``ports``, checked to be finite."""
        inputs = self._values[ports]
        if not all(map(math.isfinite, inputs)):
            names = self._names[ports]
            bad = ", ".join(f"{n} = {x!r}" for n, x in zip(names, inputs) if not math.isfinite(x))
            raise NonFiniteError(f"input(s) {bad} at t = {t!r} s: each must be a finite number")
        return inputs

    def _step(self, t: float, h: float) -> None:
        inputs = self._checked_inputs(self._in, t)
        tau, v_c, a_c = inputs[0:3], inputs[3:6], inputs[6:9]
        n = substep_count(h, self.max_substep)
        if n > self.max_substeps:
            raise ParameterError(SUBSTEP_LIMIT_MESSAGE.format(h=repr(h), n=n, max_substep=repr(self.max_substep),
                                                              limit=repr(self.max_substeps)))
        try:
            self.state = self.model.advance(self.state, tau, h, self.max_substep, t, v_c, a_c)
        except NonFiniteError as exc:  # name the inputs that drove the state out of range
            raise self._named_inputs(exc) from None
        self.current = v_c if not any(a_c) else [c + a * h for c, a in zip(v_c, a_c)]
        self._publish()

    def _named_inputs(self, error: NonFiniteError) -> NonFiniteError:
        """``error`` with the inputs named by their variables: "... (the inputs not 0: tau.X = 1e+308)"
        (or "every input is 0") in place of the model's unnamed tail ("under the input tau_a = (...)")."""
        named = [f"{n} = {x:.6g}" for n, x in zip(self._names[self._in], self._values[self._in]) if x != 0.0]
        text = str(error)
        text = text[:text.index(" under the input ")] if " under the input " in text else text
        return NonFiniteError(f"{text} ({'the inputs not 0: ' + ', '.join(named) if named else 'every input is 0'})")

    # -- model exchange --------------------------------------------------------------------

    def model_exchange(self) -> None:
        """Run as model exchange (the native layer calls this right after instantiation)."""
        self._model_exchange = True

    def continuous_state_count(self) -> int:
        return len(self.state)

    def get_continuous_states(self) -> list[float]:
        if self.model is None:  # before ExitInitializationMode: the initial state as set
            return [self._values[vr] for vr in self._x0]
        return list(self.state)

    def set_continuous_states(self, x: list[float]) -> None:
        self.state = [float(v) for v in x]
        self._dirty = True

    def set_time(self, t: float) -> None:
        self.time = float(t)

    def get_derivatives(self) -> list[float]:
        return self._derivatives_for("get_derivatives")

    def _derivatives_for(self, function: str) -> list[float]:
        """x_dot at the states and inputs as set (in initialization mode: of the initial state, the
        model built from the parameters as set); the inputs checked to be finite."""
        model, x = self.model, self.state
        if model is None:
            settings = PlantSettings(**self.parameter_values(SETTING_NAMES))
            model = AUVModel(VehicleParameters(**self.parameter_values(VEHICLE_NAMES)), five_dof=settings.five_dof)
            x = self.get_continuous_states()
        inputs = self._checked_inputs(self._in, self.time)
        tau, v_c, a_c = inputs[0:3], inputs[3:6], inputs[6:9]
        try:
            if any(v_c) or any(a_c):
                return model.derivative_in_current(x, tau, v_c, a_c)
            return model.derivative_list(x, tau)
        except NonFiniteError as exc:
            raise self._named_inputs(exc) from None

    def _internal_state(self):
        return {"state": list(self.state), "current": list(self.current)}

    def _restore_internal_state(self, state) -> None:
        self.state = [float(x) for x in state["state"]]
        self.current = [float(x) for x in state["current"]]
        self._publish()


# =========================================================================== controller

CONTROLLER_NAMES = names(ControllerParameters)


class ControllerAdapter(AdapterCore):
    """Guidance and backstepping of :mod:`controller` (outputs X, M, N and diagnostics).

    Direct feedthrough: tau at t_k is computed from the inputs at t_k and the filter state, so
    a get after a set returns outputs recomputed from the new inputs. The controller runs as
    :class:`controller.sampling.DigitalController`: with ``compensate_sampling`` (the default)
    the output held over a step is chosen so that the loop tracks like the continuous law,
    using the last communication step size; a step advances the five tracking-differentiator
    states over [t_k, t_k + h] exactly. Outputs read after a step before any input is set
    (a Jacobi master, libcosim, ecos) come from inputs one step old, which the compensation
    detects (``input_delay_steps`` = -1). The filters start at the raw commands computed from
    the inputs of the first step (zero rates).
    """

    description = (
        "3-D trajectory tracking of an underactuated AUV: kinematic guidance, attitude and dynamic "
        "backstepping with tracking differentiators (sampled-data with sampling compensation, direct feedthrough)"
    )

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._in = self.register_ports(CONTROLLER_INPUTS, INPUT)
        self._out = self.register_ports(CONTROLLER_OUTPUTS, OUTPUT)
        self.register_table(controller_table(), ControllerParameters.check_value)
        self.register_table(vehicle_table(), VehicleParameters.check_value)

    def _clear(self) -> None:
        super()._clear()
        self.law: BacksteppingController | None = None
        self.digital: DigitalController | None = None
        self._last: tuple | None = None  # DigitalController.output for the current inputs
        self._fresh = True  # inputs set since the last step
        self._stale: tuple | None = None  # the output computed from inputs not set since the last step
        # what each of them was computed from: (the input values, stale), for a saved FMU state
        self._last_from: tuple[list[float], bool] | None = None
        self._stale_from: tuple[list[float], bool] | None = None

    def _initialize(self, keep_state: bool = False) -> None:
        params = from_values(ControllerParameters, self.parameter_values(CONTROLLER_NAMES))
        model = VehicleParameters(**self.parameter_values(VEHICLE_NAMES))
        self.law = BacksteppingController(params, model)
        state = self.digital.state() if keep_state and self.digital is not None else None
        self.digital = DigitalController(self.law)
        if state is not None:
            self.digital.restore(state)

    def _set_floats(self, vrs: list[int], values: list[float], function: str = "fmi2SetReal") -> None:
        super()._set_floats(vrs, values, function)
        self._fresh = True

    def _inputs(self):
        """(eta, nu, p_d, p_d_dot, p_d_ddot, nu_r), as :meth:`DigitalController.output` takes them."""
        x = self._values[self._in]
        return x[0:6], x[6:12], x[15:18], x[18:21], x[21:24], x[12:15]

    def _evaluate(self):
        """DigitalController.output for the current inputs, computed once per input change."""
        if self._dirty or self._last is None:
            self._last = self.digital.output(self.time, *self._inputs(), stale=not self._fresh)
            self._last_from = (list(self._values[self._in]), not self._fresh)
            if not self._fresh and self._stale is None:
                self._stale, self._stale_from = self._last, self._last_from
            self._dirty = False
        return self._last

    def _refresh(self) -> None:
        if self.law is None:  # initialization mode: a provisional law from the parameters as set so far
            self._initialize()
        out = self._evaluate()[1]
        values = self._values
        values[self._out] = (*out.tau, out.u_d, out.theta_d, out.psi_d, out.q_d, out.r_d, *out.e, *out.v_c_hat)

    def _step(self, t: float, h: float) -> None:
        if self._stale is not None and self._fresh:
            # outputs read before the inputs were set (a Jacobi master): those were held over
            # the step, whatever was read after the inputs changed (ecos re-reads them)
            self.digital.step(h, self._stale, self._inputs())
        elif self._last is None:  # no output given at this time: the one for the current inputs
            self.digital.step(h, self._evaluate())
        elif self._dirty:  # inputs set after the output was given: the filters follow them
            self.digital.step(h, self._last, self._inputs())
        else:
            self.digital.step(h, self._last)
        self._last = self._stale = self._last_from = self._stale_from = None
        self._fresh = False

    def _internal_state(self):
        # the outputs given since the last step are part of the state: the step holds one of
        # them (a master that rolls back takes the state after reading the outputs, then sets
        # the inputs and steps); each is kept as the inputs it was computed from
        return {"digital": None if self.digital is None else self.digital.state(), "fresh": self._fresh,
                "dirty": self._dirty, "last": self._last_from,
                "stale": None if self._stale is None else ("last" if self._stale is self._last else self._stale_from)}

    def _restore_internal_state(self, state) -> None:
        if state["digital"] is not None:
            self.digital.restore(state["digital"])
        self._fresh = state["fresh"]
        self._last = self._stale = self._last_from = self._stale_from = None
        if self.digital is None:
            return
        last, stale = state.get("last"), state.get("stale")
        if last is not None:
            self._last, self._last_from = self._output_from(*last), (list(last[0]), bool(last[1]))
        if stale == "last":
            self._stale, self._stale_from = self._last, self._last_from
        elif stale is not None:
            self._stale, self._stale_from = self._output_from(*stale), (list(stale[0]), bool(stale[1]))
        self._dirty = bool(state.get("dirty", True)) or self._last is None

    def _output_from(self, inputs: Sequence[float], stale: bool):
        """DigitalController.output for the input values ``inputs`` (as saved with a state): the
        output is a function of the controller's state and its inputs, and computing it again
        changes nothing (the observer's correction is pure, the divergence watch notes the same
        error at the same time)."""
        current = list(self._values[self._in])
        self._values[self._in] = [float(x) for x in inputs]
        try:
            return self.digital.output(self.time, *self._inputs(), stale=bool(stale))
        finally:
            self._values[self._in] = current


# ============================================================================ reference

SPIRAL_NAMES = names(Spiral)


class ReferenceAdapter(AdapterCore):
    """Spiral (helix) reference of :mod:`controller.reference`; no inputs, outputs at t are
    the analytic p_d(t), p_d_dot(t), p_d_ddot(t)."""

    description = "Helix reference p_d = [R sin(w t), R cos(w t), z0 + c t] with analytic derivatives (NED)"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._out = self.register_ports(REFERENCE_OUTPUTS, OUTPUT)
        self.register_table(reference_table(), Spiral.check_value)

    def _clear(self) -> None:
        super()._clear()
        self.spiral: Spiral | None = None

    def _initialize(self, keep_state: bool = False) -> None:
        self.spiral = from_values(Spiral, self.parameter_values(SPIRAL_NAMES))

    def _refresh(self) -> None:
        if self.spiral is None:
            self._initialize()
        p, v, a = self.spiral.evaluate(self.time)
        values = self._values
        values[self._out] = (*p, *v, *a)

    def _step(self, t: float, h: float) -> None:
        pass


# ========================================================================= ocean current

CURRENT_NAMES = names(CurrentParameters)


class OceanCurrentAdapter(AdapterCore):
    """Ocean current of :mod:`auv_model.current`; no inputs, outputs at t are the water's NED
    velocity v_c(t) and its rate v_c_dot(t) (analytic), a function of time alone."""

    description = ("Ocean current (NED): constant, rotating, and a seeded Gauss-Markov part on speed and "
                   "direction drawn exactly on a fixed knot grid and interpolated C1")

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._out = self.register_ports(CURRENT, OUTPUT)
        self.register_table(current_table(), CurrentParameters.check_value)

    def _clear(self) -> None:
        super()._clear()
        self.current: OceanCurrent | None = None

    def _initialize(self, keep_state: bool = False) -> None:
        self.current = OceanCurrent(from_values(CurrentParameters, self.parameter_values(CURRENT_NAMES)))

    def _refresh(self) -> None:
        if self.current is None:  # initialization mode: a provisional current from the parameters as set
            self._initialize()
        v_c, v_c_dot = self.current.evaluate(self.time)
        self._values[self._out] = (*v_c, *v_c_dot)

    def _step(self, t: float, h: float) -> None:
        pass

    def _internal_state(self):
        return None if self.current is None else self.current.state()

    def _restore_internal_state(self, state) -> None:
        if self.current is not None:
            self.current.restore(state)

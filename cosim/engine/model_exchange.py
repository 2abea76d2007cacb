"""Model-exchange components: the master integrates them between communication points.

A component runs as model exchange when its FMU offers only that interface, or when the run asks
for it (``RunSettings(interfaces={"plant": "me"})``, ``--interface plant=me``). Its instance
(:class:`Fmi2ModelExchange`, :class:`Fmi3ModelExchange`) has the interface of a co-simulation
instance, so the master's exchange and loops treat both alike: the inputs set at t_k are held over
the step (as a co-simulation FMU holds them), and :meth:`~_ModelExchange.do_step` integrates the
continuous states from t_k to t_k + h with the run's :class:`Integration`:

* ``rk4``, the classical Runge-Kutta method in equal substeps no longer than ``substep``
  (n = max(1, ceil(h / substep))), each completed with ``CompletedIntegratorStep``; the compiled
  loop runs it in C through the FMU's own functions (:meth:`~_ModelExchange.loop_handles`), the
  Python loop here, with the same operations in the same order;
* ``rk45``, scipy's ``solve_ivp`` (Dormand-Prince 5(4), adaptive: relative tolerance
  ``tolerance``, absolute tolerance ``tolerance`` times the states' nominal values), started anew
  at every communication point because the inputs jump there; in the Python loop. (Chosen over
  FMPy's CVODE by measurement: on the spiral, BDF restarted at every point is both slower and far
  less accurate at a given tolerance, docs/cosimulation.md.)

Events: an FMU with event indicators (state events) is refused before the run (the master
locates no roots); a time event announced in the event iteration of initialization, a step event
asked for by ``CompletedIntegratorStep`` and a request to terminate end the run with an error
naming the time (the project's plants have none; docs/cosimulation.md).
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model
from fmpy.model_description import ModelDescription

from cosim.errors import CosimError, FMUError
from cosim.engine.fmi import (CO_SIMULATION, INTERFACE_NAMES, MODEL_EXCHANGE, Fmi2Instance, Fmi3Instance,
                              instance_class, offered_interfaces)

__all__ = ["INTERFACE_CHOICES", "Integration", "RK4", "RK45", "SOLVERS", "Fmi2ModelExchange", "Fmi3ModelExchange",
           "integration_problem", "interface_problems", "model_exchange_instance", "run_interfaces"]

#: The solvers of model-exchange components.
RK4, RK45 = "rk4", "rk45"
SOLVERS = (RK4, RK45)

#: Why an event ends the run.
NO_EVENTS = "the master integrates model-exchange FMUs without events"

#: How a step of a model-exchange component can end short of an FMI error status.
STEP_EVENT, TERMINATE, NONFINITE = "step event", "terminate", "non-finite state"

#: What a run may ask of a component (``--interface COMP=me``), and the interface it means.
INTERFACE_CHOICES = {"cs": CO_SIMULATION, "me": MODEL_EXCHANGE}


@dataclass(frozen=True)
class Integration:
    """How the master integrates model-exchange components: ``solver`` :data:`RK4` (fixed substeps
    no longer than ``substep`` s) or :data:`RK45` (adaptive, relative ``tolerance``)."""

    solver: str = RK4
    substep: float = 0.01  # s: RK4's longest substep
    tolerance: float = 1e-8  # RK45's relative tolerance (and absolute, on the nominal values)

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise CosimError(f"unknown model-exchange solver {self.solver!r}; valid: {', '.join(SOLVERS)}")
        for name in ("substep", "tolerance"):
            problem = integration_problem(name, getattr(self, name))
            if problem is not None:
                raise CosimError(f"model-exchange {name} {problem}")

    def record(self) -> dict[str, object]:
        """The settings as summary.json's provenance holds them."""
        if self.solver == RK4:
            return {"solver": RK4, "substep_s": self.substep}
        return {"solver": RK45, "relative_tolerance": self.tolerance}


def integration_problem(name: str, value: object) -> str | None:
    """What is wrong with ``value`` for the :class:`Integration` field ``name`` ("must be ...,
    got ..."), or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0.0):
        return f"must be a finite number > 0, got {value!r}"
    if name == "tolerance" and not value < 1.0:
        return f"must be < 1, got {value!r}"
    return None


def run_interfaces(interfaces: Mapping[str, ModelDescription], requested: Mapping[str, str]) -> dict[str, str]:
    """{component: :data:`CO_SIMULATION` or :data:`MODEL_EXCHANGE`}: what each component runs as;
    ``requested`` ({component: "cs" or "me"}) as checked by :func:`interface_problems`."""
    chosen = {}
    for name, md in interfaces.items():
        wanted = INTERFACE_CHOICES.get(requested.get(name, ""))
        offered = offered_interfaces(md)
        chosen[name] = wanted if wanted in offered else (CO_SIMULATION if CO_SIMULATION in offered else MODEL_EXCHANGE)
    return chosen


def interface_problems(interfaces: Mapping[str, ModelDescription], requested: Mapping[str, str],
                       chosen: Mapping[str, str] | None = None) -> list[str]:
    """What is wrong with ``requested`` ({component: "cs" or "me"}) for these FMUs, and the
    model-exchange components the master cannot integrate (event indicators); ``chosen`` is
    :func:`run_interfaces` of the same arguments, if the caller has it."""
    problems = []
    for name, choice in requested.items():
        if name not in interfaces:
            problems.append(f"interface {name}={choice}: the system has no component {name!r} "
                            f"(its components: {', '.join(interfaces)})")
        elif choice not in INTERFACE_CHOICES:
            problems.append(f"interface {name}={choice}: the interface must be one of {', '.join(INTERFACE_CHOICES)}")
        elif INTERFACE_CHOICES[choice] not in offered_interfaces(interfaces[name]):
            offered = " and ".join(INTERFACE_NAMES[i] for i in offered_interfaces(interfaces[name]))
            problems.append(f"component '{name}': its FMU offers no {INTERFACE_NAMES[INTERFACE_CHOICES[choice]]} "
                            f"(it offers {offered or 'no interface'})")
    for name, interface in (run_interfaces(interfaces, requested) if chosen is None else chosen).items():
        md = interfaces[name]
        if interface == MODEL_EXCHANGE and (md.numberOfEventIndicators or 0) > 0:
            problems.append(
                f"component '{name}': the model-exchange FMU has {md.numberOfEventIndicators} event indicator(s) "
                "(state events), and the master does not locate them"
                + ("; run it as co-simulation (interface cs)" if CO_SIMULATION in offered_interfaces(md) else ""))
    return problems


class _ModelExchange:
    """The model-exchange part of :class:`Fmi2ModelExchange` and :class:`Fmi3ModelExchange`: the
    continuous states, the event iteration of initialization and the integration of a step.

    The per-version classes bind ``_set_time``, ``_set_states``, ``_get_states``, ``_get_derivatives``
    and ``_completed`` (the FMU's own functions, with ctypes).
    """

    interface = MODEL_EXCHANGE

    def __init__(self, component: str, fmu_path: Path, model_description: ModelDescription | None = None,
                 *, integration: Integration = Integration()) -> None:
        super().__init__(component, fmu_path, model_description)
        self.integration = integration
        self.nx = len(self.md.derivatives)
        nx = max(self.nx, 1)
        self.x = np.zeros(nx)
        self._dx = np.zeros(nx)
        self._x_stage = np.zeros(nx)
        self._k = np.zeros((4, nx))
        self._ptr = {name: array.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
                     for name, array in (("x", self.x), ("dx", self._dx), ("stage", self._x_stage))}
        self._k_ptr = [self._k[i].ctypes.data_as(ctypes.POINTER(ctypes.c_double)) for i in range(4)]
        self._last_step = 0.0  # RK45's last step size (s), its first in the next step
        self._nominals = np.ones(nx)  # the states' scales of the absolute tolerance

    # -- initialization ------------------------------------------------------------------

    def exit_initialization_mode(self, *, event_iteration: bool = True) -> None:
        """Leave initialization mode, run the event iteration (no time events) and enter continuous-time
        mode; without ``event_iteration`` only leave initialization mode (the FMU in event mode)."""
        super().exit_initialization_mode()
        if not event_iteration:
            return
        fmi2 = self.prefix == "fmi2"
        update = f"{self.prefix}{'NewDiscreteStates' if fmi2 else 'UpdateDiscreteStates'}"
        for _ in range(1000):
            with self._calling(update):  # fmpy gives both versions' flags as one tuple
                again, terminate, _, _, defined, next_time = (
                    self.fmu.newDiscreteStates() if fmi2 else self.fmu.updateDiscreteStates())
            if terminate:
                raise self._refusal(update, "terminateSimulation = true")
            if not again:
                break
        else:
            raise self._refusal(update, "newDiscreteStatesNeeded = true after 1000 event iterations")
        if defined:
            raise self._refusal(update, f"nextEventTimeDefined = true (a time event at t = {next_time!r} s; "
                                        f"{NO_EVENTS})")
        with self._calling(f"{self.prefix}EnterContinuousTimeMode"):
            self.fmu.enterContinuousTimeMode()
        if self.nx:
            self._check(f"{self.prefix}GetContinuousStates", self._get_states(self._c, self._ptr["x"], self.nx))
            nominals = self._nominals.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
            self._check(f"{self.prefix}GetNominalsOfContinuousStates", self._get_nominals(self._c, nominals, self.nx))
            self._nominals[~(self._nominals > 0.0)] = 1.0  # a nominal must be > 0; FMI says so, not every FMU

    def _refusal(self, function: str, flag: str) -> FMUError:
        """The error of ``function`` that returned OK with ``flag`` (a request the master does not meet)."""
        return FMUError(self.component, function, f"{self.prefix}OK with {flag}", self.time, self.last_log,
                        fmu=self.fmu_path.name)

    # -- a step --------------------------------------------------------------------------

    def do_step(self, t: float, h: float) -> None:
        """Integrate the continuous states from t to t + h, the inputs held."""
        self.time = t
        if self.integration.solver == RK4:
            self._rk4(t, h)
        else:
            self._adaptive(t, h)

    def _derivatives(self, t: float, x_ptr, dx_ptr) -> None:
        c, nx = self._c, self.nx
        check = self._check
        check(self._set_time_name, self._set_time(c, t))
        check(self._set_states_name, self._set_states(c, x_ptr, nx))
        check(self._derivatives_name, self._get_derivatives(c, dx_ptr, nx))

    def _complete(self) -> None:
        """Tell the FMU that an integrator step ended, the time and states set there; no step event."""
        enter, terminate = self._flags
        enter.value = terminate.value = False
        self._check(self._completed_name, self._completed(self._c, True, *self._flag_refs))
        if enter.value:
            raise self.step_failure(STEP_EVENT)
        if terminate.value:
            raise self.step_failure(TERMINATE)

    def step_failure(self, what: str) -> FMUError:
        """The error of a step from :attr:`time` that ended in ``what``: :data:`STEP_EVENT`,
        :data:`TERMINATE` or :data:`NONFINITE` (both loops raise it)."""
        if what == STEP_EVENT:
            return self._refusal(self._completed_name, f"enterEventMode = true (a step event; {NO_EVENTS})")
        if what == TERMINATE:
            return self._refusal(self._completed_name, "terminateSimulation = true")
        bad = [i for i in range(self.nx) if not math.isfinite(self.x[i])]
        which = f"{self._state_name(bad[0])} = {self.x[bad[0]]!r}" if bad else "a state"
        return FMUError(self.component, self._derivatives_name,
                        f"derivatives that made {which} non-finite in the step (the integration diverged)",
                        self.time, self.last_log, fmu=self.fmu_path.name)

    def _rk4(self, t: float, h: float) -> None:
        """n equal classical RK4 substeps (auv_model.integrators.rk4_step's operations)."""
        if not self.nx:
            self._end(t + h)
            return
        n = max(1, math.ceil(h / self.integration.substep * (1.0 - 1e-9)))
        dt = h / n
        x, stage, k = self.x, self._x_stage, self._k
        k1, k2, k3, k4 = self._k_ptr
        x_ptr, stage_ptr = self._ptr["x"], self._ptr["stage"]
        derivatives = self._derivatives
        for i in range(n):
            s = t + i * dt
            hh = 0.5 * dt
            derivatives(s, x_ptr, k1)
            np.add(x, hh * k[0], out=stage)
            derivatives(s + hh, stage_ptr, k2)
            np.add(x, hh * k[1], out=stage)
            derivatives(s + hh, stage_ptr, k3)
            np.add(x, dt * k[2], out=stage)
            derivatives(s + dt, stage_ptr, k4)
            x += (dt / 6.0) * (k[0] + 2.0 * (k[1] + k[2]) + k[3])
            self._end(t + (i + 1) * dt if i + 1 < n else t + h)

    def _end(self, t: float) -> None:
        """The FMU at the end of an integrator step: time and states set, the step completed."""
        c = self._c
        self._check(self._set_time_name, self._set_time(c, t))
        if self.nx:
            if not np.isfinite(self.x).all():
                raise self.step_failure(NONFINITE)
            self._check(self._set_states_name, self._set_states(c, self._ptr["x"], self.nx))
        self._complete()

    def _state_name(self, index: int) -> str:
        derivative = self.md.derivatives[index].variable
        state = getattr(derivative, "derivative", None)
        return state.name if state is not None else f"number {index}"

    def _adaptive(self, t: float, h: float) -> None:
        """scipy's ``solve_ivp`` (RK45) from t to t + h, started anew at t (the inputs jumped there)
        with the last step size it took."""
        if not self.nx:
            self._end(t + h)
            return
        from scipy.integrate import solve_ivp

        stage, dx = self._x_stage, self._dx
        stage_ptr, dx_ptr = self._ptr["stage"], self._ptr["dx"]

        def f(s: float, x: np.ndarray) -> np.ndarray:
            stage[:] = x
            self._derivatives(s, stage_ptr, dx_ptr)
            return dx.copy()

        tolerance = self.integration.tolerance
        first = min(self._last_step, (t + h) - t) if self._last_step else None  # (t + h) - t may be below h
        solution = solve_ivp(f, (t, t + h), self.x.copy(), method="RK45", rtol=tolerance,
                             atol=tolerance * self._nominals, first_step=first)
        if not solution.success:
            raise FMUError(self.component, self._derivatives_name,
                           f"derivatives RK45 could not integrate over {h!r} s ({solution.message})", t,
                           self.last_log, fmu=self.fmu_path.name)
        if len(solution.t) > 1:
            self._last_step = float(solution.t[-1] - solution.t[-2])
        self.x[:] = solution.y[:, -1]
        self._end(t + h)

    # -- the FMU's functions -------------------------------------------------------------

    def _bind_model_exchange(self, dll: ctypes.PyDLL):
        """Bind the functions of model exchange by the names of the version (``_functions`` and
        the ``*_name`` attributes); returns the Float64 getter and setter."""
        get_name, set_name, states_name, nominals_name = self._functions

        def bound(name: str, *argtypes):
            function = getattr(dll, name)
            function.argtypes, function.restype = list(argtypes), ctypes.c_int
            return function

        values = (ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t, ctypes.POINTER(ctypes.c_double),
                  *self._value_arguments)
        array = (ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t)
        flag = self._flag_type
        self._do_step = None  # a model-exchange instance steps by integration
        self._set_time = bound(self._set_time_name, ctypes.c_void_p, ctypes.c_double)
        self._set_states = bound(self._set_states_name, *array)
        self._get_derivatives = bound(self._derivatives_name, *array)
        self._get_states, self._get_nominals = bound(states_name, *array), bound(nominals_name, *array)
        self._completed = bound(self._completed_name, ctypes.c_void_p, flag, ctypes.POINTER(flag),
                                ctypes.POINTER(flag))
        self._flags = (flag(0), flag(0))
        self._flag_refs = tuple(ctypes.byref(f) for f in self._flags)
        return bound(get_name, *values), bound(set_name, *values)

    # -- the compiled loop ---------------------------------------------------------------

    def loop_handles(self):
        """The co-simulation handles with step None, and the model-exchange ones the compiled loop's
        RK4 calls (:mod:`cosim.engine.loop`); None with the adaptive solver (it runs in Python)."""
        if self.integration.solver != RK4:
            return None
        def address(f):
            return ctypes.cast(f, ctypes.c_void_p).value

        get, set_ = (self._get_real, self._set_real) if self.prefix == "fmi2" else (self._get_float64,
                                                                                   self._set_float64)
        model_exchange = (address(self._set_time), address(self._set_states), address(self._get_derivatives),
                          address(self._completed), self.nx, self.integration.substep, self._ptr["x"])
        return int(self.prefix[-1]), self._c, address(get), address(set_), None, model_exchange


class Fmi2ModelExchange(_ModelExchange, Fmi2Instance):
    """One FMI 2.0 model-exchange instance of a component, integrated by the master."""

    slave_class = FMU2Model
    _set_time_name, _set_states_name = "fmi2SetTime", "fmi2SetContinuousStates"
    _derivatives_name, _completed_name = "fmi2GetDerivatives", "fmi2CompletedIntegratorStep"
    _functions = ("fmi2GetReal", "fmi2SetReal", "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates")
    _flag_type = ctypes.c_int  # fmi2Boolean
    _value_arguments = ()  # the variable getters' and setters' arguments after the values: none

    def _bind_hot_calls(self, dll: ctypes.PyDLL) -> None:
        self._get_real, self._set_real = self._bind_model_exchange(dll)


class Fmi3ModelExchange(_ModelExchange, Fmi3Instance):
    """One FMI 3.0 model-exchange instance of a component, integrated by the master."""

    slave_class = FMU3Model
    _instantiate_function = "fmi3InstantiateModelExchange"
    _set_time_name, _set_states_name = "fmi3SetTime", "fmi3SetContinuousStates"
    _derivatives_name, _completed_name = "fmi3GetContinuousStateDerivatives", "fmi3CompletedIntegratorStep"
    _functions = ("fmi3GetFloat64", "fmi3SetFloat64", "fmi3GetContinuousStates", "fmi3GetNominalsOfContinuousStates")
    _flag_type = ctypes.c_bool
    _value_arguments = (ctypes.c_size_t,)  # nValues

    def _bind_hot_calls(self, dll: ctypes.PyDLL) -> None:
        self._get_float64, self._set_float64 = self._bind_model_exchange(dll)


#: Model-exchange instance class per major FMI version.
MODEL_EXCHANGE_CLASSES = {"2": Fmi2ModelExchange, "3": Fmi3ModelExchange}


def model_exchange_instance(component: str, fmu_path: Path, model_description: ModelDescription,
                            integration: Integration = Integration()) -> Fmi2ModelExchange | Fmi3ModelExchange:
    """The model-exchange instance of a component, by the FMU's FMI version."""
    cls = instance_class(component, fmu_path, model_description, MODEL_EXCHANGE_CLASSES)
    return cls(component, fmu_path, model_description, integration=integration)


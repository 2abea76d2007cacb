"""The plan of a third-party run: an SSP system as libcosim and ecos will see it, checked
before any tool is loaded (the system from the project's one SSP model, each FMU's interface
from fmpy), and the result in the project's layout (see :mod:`cosim.interop.runners`)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from auv_model import timegrid

from cosim.engine.interfaces import value_kind
from cosim.errors import CosimError, SSPError
from cosim.ssp.archive import read_model

TIME = "time"
#: Variable kinds that can be recorded (as float64): FMI 2.0 Real and Integer, FMI 3.0 floats and integers.
RECORDABLE_TYPES = ("Real", "Integer")
NANOSECONDS = 1_000_000_000
#: Relative tolerance when checking that a bound parameter was applied (a check of
#: "applied or not", not of precision: both tools parse the decimal text exactly).
PARAMETER_CHECK_RTOL = 1e-12


class InteropError(CosimError, RuntimeError):
    """A third-party master is missing, rejected the system, or failed during a run."""




@dataclass(frozen=True)
class Binding:
    component: str
    variable: str
    value: float
    parameter_set: str


@dataclass(frozen=True)
class Plan:
    """Everything a run needs, checked before any tool is loaded; JSON-serializable."""

    ssp: str
    step: float
    steps: int
    record: tuple[tuple[str, str, str], ...]  # (component, variable, FMI type) to return
    checks: tuple[tuple[str, str, str, float], ...]  # bound parameters to verify at t0
    parameter_sets: tuple[str, ...]  # distinct ParameterSet names in the SSD
    proxied: bool = False
    parameter_set: str | None = None  # the set to apply (ecos); None: the default

    @property
    def observed(self) -> tuple[tuple[str, str, str], ...]:
        """The recorded variables followed by the checked parameters not recorded."""
        seen = {(c, v) for c, v, _ in self.record}
        checked = tuple((c, v, t) for c, v, t, _ in self.checks if (c, v) not in seen)
        return self.record + tuple(dict.fromkeys(checked))

    def to_json(self) -> str:
        return json.dumps({
            "ssp": self.ssp, "step": self.step, "steps": self.steps,
            "record": self.record, "checks": self.checks,
            "parameter_sets": self.parameter_sets, "proxied": self.proxied,
            "parameter_set": self.parameter_set,
        })

    @classmethod
    def from_json(cls, text: str) -> Plan:
        d = json.loads(text)
        return cls(
            ssp=d["ssp"], step=d["step"], steps=d["steps"],
            record=tuple(tuple(r) for r in d["record"]),
            checks=tuple(tuple(c) for c in d["checks"]),
            parameter_sets=tuple(d["parameter_sets"]), proxied=d["proxied"],
            parameter_set=d["parameter_set"],
        )


def _grid(step: float, stop_time: float) -> int:
    """The number of steps from 0 to ``stop_time``; libcosim counts time in whole nanoseconds."""
    steps = timegrid.step_count(0.0, float(stop_time), float(step), InteropError)
    if abs(round(step * NANOSECONDS) - step * NANOSECONDS) > 1e-6 * step * NANOSECONDS:
        raise InteropError(f"step must be a whole number of nanoseconds, got {step!r}")
    return steps


def make_plan(ssp_path: str | os.PathLike[str], step: float, stop_time: float,
          record: Sequence[str], parameter_set: str | None = None) -> Plan:
    path = Path(ssp_path).resolve()
    if not path.exists():
        raise InteropError(f"{path}: no such SSP file")
    steps = _grid(step, stop_time)
    try:  # the project's one SSP model (schema-validated), and each FMU's model description
        model = read_model(path)
    except SSPError as exc:
        raise InteropError(f"{path}: {exc}") from None
    system = model.system.with_interfaces()
    if system.start_time != 0.0:
        raise InteropError(f"{path}: DefaultExperiment startTime must be 0, got {system.start_time:g}")
    unreadable = [c.name for c in system.components if c.name not in system.interfaces]
    if unreadable:
        raise InteropError(f"{path}: cannot read the model description of {', '.join(unreadable)}")
    if not system.components:
        raise InteropError(f"{path}: the system has no components")
    kinds = {name: {v: value_kind(variable) for v, variable in interface.variables.items()}
             for name, interface in system.interfaces.items()}

    if record:
        resolved = [_resolve(name, kinds) for name in record]
    else:
        resolved = [(c, v) for c, interface in system.interfaces.items() for v in interface.names("output")]
    record_spec = []
    for comp, var in resolved:
        kind = kinds[comp][var]
        if kind not in RECORDABLE_TYPES:
            raise InteropError(f"{comp}.{var} is of type {kind}; only {', '.join(RECORDABLE_TYPES)}"
                               " variables can be recorded")
        record_spec.append((comp, var, kind))
    if len(set(record_spec)) != len(record_spec):
        raise InteropError("record names a variable more than once")

    bindings = []
    for component, sets in model.parameter_sets.items():
        for pset in sets:
            if pset.name is None:
                raise InteropError(f"{path}: a ParameterSet of component '{component}' has no "
                                   "name (libcosim and ecos require one)")
            bindings += [Binding(component, variable, value, pset.name) for variable, value in pset.values.items()
                         if isinstance(value, (int, float)) and not isinstance(value, bool)]
    set_names = tuple(dict.fromkeys(pset.name for sets in model.parameter_sets.values() for pset in sets))
    if parameter_set is not None and parameter_set not in set_names:
        raise InteropError(f"{path}: no ParameterSet named '{parameter_set}'; the SSD has "
                           f"{', '.join(map(repr, set_names)) or 'none'}")
    if parameter_set is None:  # what libcosim applies: each component's first set
        first = {component: sets[0].name for component, sets in model.parameter_sets.items() if sets}
        applied = [b for b in bindings if b.parameter_set == first[b.component]]
    else:
        applied = [b for b in bindings if b.parameter_set == parameter_set]
    checks = []
    for b in applied:
        kind = kinds[b.component].get(b.variable)
        if kind in RECORDABLE_TYPES:
            checks.append((b.component, b.variable, kind, float(b.value)))
    return Plan(ssp=str(path), step=float(step), steps=steps, record=tuple(record_spec),
                 checks=tuple(checks), parameter_sets=set_names, proxied=bool(model.proxied),
                 parameter_set=parameter_set)


def _resolve(name: str, kinds: Mapping[str, Mapping[str, str]]) -> tuple[str, str]:
    """Split ``component.variable`` at the component name (which may itself hold dots)."""
    for comp in sorted(kinds, key=len, reverse=True):
        if name.startswith(comp + "."):
            var = name[len(comp) + 1:]
            if var in kinds[comp]:
                return comp, var
            valid = ", ".join(kinds[comp])
            raise InteropError(f"'{name}': component '{comp}' has no variable '{var}'; "
                               f"it has {valid}")
    raise InteropError(f"'{name}' is not component.variable with a component of the system "
                       f"({', '.join(kinds)})")


def result_of(plan: Plan, time: np.ndarray, columns: np.ndarray, tool: str) -> np.ndarray:
    """The structured result of the recorded columns, after checking the bound parameters."""
    observed = plan.observed
    index = {(c, v): i for i, (c, v, _) in enumerate(observed)}
    unapplied = []
    for comp, var, _, value in plan.checks:
        got = columns[0, index[(comp, var)]]
        if not math.isclose(got, value, rel_tol=PARAMETER_CHECK_RTOL, abs_tol=0.0):
            unapplied.append(f"{comp}.{var} = {value!r} (reads {got!r})")
    if unapplied:
        raise InteropError(f"{tool} did not apply the SSP parameter bindings "
                           f"{'; '.join(unapplied)}")
    names = [TIME] + [f"{c}.{v}" for c, v, _ in plan.record]
    out = np.empty(time.shape[0], dtype=np.dtype([(n, np.float64) for n in names]))
    out[TIME] = time
    for i, name in enumerate(names[1:]):
        out[name] = columns[:, i]
    return out

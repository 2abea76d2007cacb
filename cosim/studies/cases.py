"""The cases of a study: full-factorial grids, seeded random samples, and case identities.

A case is one run: the values of the varied names (``step`` or ``component.variable``, the
names of ``--param``) on top of the sweep's fixed settings. Its id is a hash of everything
that decides its result (the system's content digest, stop time, algorithm, default step,
fixed parameters and the case's own values), so a rerun of the same sweep finds the cases it
already has, and a changed system or setting never passes for a finished case.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from cosim.spiral.scenario import CONTINUOUS_ALGORITHM, DEFAULT_STEP
from cosim.engine.master import step_count
from cosim.engine.results import check_in_memory
from cosim.engine.system import System
from cosim.errors import CosimError
from cosim.limits import count_text, memory_limit, size_text
from cosim.engine.params import (
    ParameterArgumentError,
    ParameterValue,
    parse_value,
    split_assignments,
)

#: The varied name that is the communication step (s), not an FMU variable.
STEP = "step"

#: The algorithm of a case that the continuous-time run makes instead of the FMUs.
CONTINUOUS = CONTINUOUS_ALGORITHM


#: Memory the command of a sweep takes per case (bytes): the case and its id, its row in the
#: table of finished cases and that row as the report's dict (6.4 kB measured on 10^5 cases of
#: one varied parameter, with the 20 metric columns).
BYTES_PER_CASE = 8000


def check_steps(system: System, stop_time: float, steps: Iterable[float], option: str = "--step") -> None:
    """Every one of ``steps`` must divide the run of ``system`` into whole steps, and give a case
    whose rows fit in the memory limit (a case's results are held in memory:
    :func:`cosim.engine.results.check_in_memory`, with every Real output of the system's
    interfaces); one error naming ``option`` and each step that does not."""
    columns = sum(len(interface.real_outputs) for interface in system.interfaces.values())
    problems = []
    for h in sorted(set(steps)):
        try:
            n = step_count(system.start_time, stop_time, h)
            check_in_memory(n + 1, columns, f"each case (to {stop_time:g} s)",
                            advice="choose a larger step or a shorter --stop-time")
        except CosimError as exc:
            problems.append(f"{option}: step {h:g} s: {exc}")
    if problems:
        raise CosimError("\n".join(problems))


def check_case_count(count: int, request: str) -> None:
    """Refuse (:class:`SweepDefinitionError`, with the figures) a sweep of ``count`` cases whose
    bookkeeping (:data:`BYTES_PER_CASE` each) would exceed the memory limit; ``request`` names
    the options that asked for them."""
    limit = memory_limit()
    if count * BYTES_PER_CASE > limit.bytes:
        raise SweepDefinitionError(
            f"{request}: a sweep of {count_text(count)} cases would hold about {size_text(count * BYTES_PER_CASE)} "
            f"in memory ({size_text(BYTES_PER_CASE)} a case), above {limit}; at most "
            f"{limit.bytes // BYTES_PER_CASE} cases fit")


def check_seed(seed: object, option: str = "--seed") -> int:
    """``seed`` if it is a whole number >= 0 (what numpy's generators take), else a
    :class:`SweepDefinitionError` naming ``option``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepDefinitionError(f"{option} {seed!r}: expected a whole number >= 0")
    return seed


class SweepDefinitionError(ParameterArgumentError):
    """A ``--vary``, ``--uniform`` or ``--samples`` argument that cannot define cases."""


@dataclass(frozen=True)
class SweepSettings:
    """What every case of a sweep shares."""

    system_digest: str  # sha256 of the .ssp the cases run (the FMUs and their bindings)
    stop_time: float
    step: float = DEFAULT_STEP  # when ``step`` is not varied
    algorithm: str = "gauss-seidel"  # when a case does not say
    fixed: Mapping[str, ParameterValue] = field(default_factory=dict)  # --param bindings
    #: --interface ({component: "cs" or "me"}) and the integration of the model-exchange components
    #: (a :class:`cosim.engine.model_exchange.Integration`; None: the default)
    interfaces: Mapping[str, str] = field(default_factory=dict)
    integration: object | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "fixed", MappingProxyType(dict(self.fixed)))
        object.__setattr__(self, "interfaces", MappingProxyType(dict(self.interfaces)))

    def identity(self) -> dict[str, object]:
        """The settings that decide the results, as stored in a sweep folder's ``sweep.json`` (the
        interfaces and the integration only when a component is asked for as one)."""
        identity = {
            "system_digest": self.system_digest, "stop_time": float(self.stop_time), "step": float(self.step),
            "algorithm": self.algorithm, "fixed": {k: self.fixed[k] for k in sorted(self.fixed)},
        }
        if self.interfaces:
            identity["interfaces"] = {k: self.interfaces[k] for k in sorted(self.interfaces)}
            if self.integration is not None:
                identity["integration"] = self.integration.record()
        return identity


@dataclass(frozen=True)
class Case:
    """One run: ``values`` of the varied names; ``labels`` are extra table columns that
    describe the case without being simulated (e.g. ``coupling_scale``)."""

    values: Mapping[str, ParameterValue]
    algorithm: str | None = None  # None: the sweep's algorithm
    labels: Mapping[str, ParameterValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))
        object.__setattr__(self, "labels", MappingProxyType(dict(self.labels)))

    def step(self, settings: SweepSettings) -> float:
        return float(self.values.get(STEP, settings.step))

    def algorithm_of(self, settings: SweepSettings) -> str:
        return self.algorithm or settings.algorithm

    def parameters(self) -> dict[str, ParameterValue]:
        """The FMU bindings of the case (its values less ``step``)."""
        return {k: v for k, v in self.values.items() if k != STEP}

    def case_id(self, settings: SweepSettings) -> str:
        identity = {
            **settings.identity(), "algorithm": self.algorithm_of(settings),
            "values": {k: self.values[k] for k in sorted(self.values)},
        }
        text = json.dumps(identity, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def parse_value_list(argument: str, option: str = "--vary") -> tuple[str, list[str]]:
    """``"step=0.05,0.1"`` -> ``("step", ["0.05", "0.1"])``."""
    name, text = next(iter(split_assignments([argument], option).items()))
    values = [v.strip() for v in text.split(",")]
    if not all(values):
        raise SweepDefinitionError(f"{option} {argument!r}: expected NAME=V1,V2,... with no empty value")
    return name, values


def check_names(names: Sequence[str], kinds: Mapping[str, Mapping[str, str]], option: str) -> list[str]:
    """Every problem with the varied ``names`` (``step`` or ``component.variable`` of ``kinds``),
    each message listing the valid names."""
    problems = []
    for name in names:
        if name == STEP:
            continue
        component, dot, variable = name.partition(".")
        if not dot or component not in kinds:
            problems.append(f"{option} {name}: unknown name; valid names are '{STEP}' and component.variable "
                            f"with a component of {', '.join(sorted(kinds))}")
        elif variable not in kinds[component]:
            valid = ", ".join(f"{component}.{v}" for v in kinds[component])
            problems.append(f"{option} {name}: unknown parameter {variable!r} of {component!r}; valid names: "
                            f"{STEP}, {valid}")
    return problems


def kind_of(name: str, kinds: Mapping[str, Mapping[str, str]]) -> str:
    if name == STEP:
        return "Real"
    component, _, variable = name.partition(".")
    return kinds[component][variable]


def typed_values(name: str, texts: Sequence[str], kind: str) -> list[ParameterValue]:
    """The values of one ``--vary`` list converted to the variable's FMI type, duplicates dropped."""
    try:
        values = [parse_value(name, text, kind) for text in texts]
    except ParameterArgumentError as exc:
        raise SweepDefinitionError(str(exc).replace("--param", "--vary", 1)) from None
    if name == STEP and not all(v > 0 for v in values):
        raise SweepDefinitionError(f"--vary {name}: every communication step must be > 0 s, got {texts}")
    return list(dict.fromkeys(values))


def grid(axes: Mapping[str, Sequence[ParameterValue]]) -> list[dict[str, ParameterValue]]:
    """The full-factorial grid of ``axes`` (name -> values), the last name varying fastest."""
    names = list(axes)
    return [dict(zip(names, combo)) for combo in itertools.product(*(axes[n] for n in names))]


def uniform_samples(ranges: Mapping[str, tuple[float, float]], count: int, seed: int,
                    kinds: Mapping[str, str] | None = None) -> list[dict[str, ParameterValue]]:
    """``count`` seeded random draws, each name uniform in its [low, high] range.

    Reals are uniform on [low, high); Integers uniform on the whole numbers of [low, high].
    The draws depend only on the seed, the count and the ranges in their given order.
    """
    if count < 1:
        raise SweepDefinitionError(f"--samples must be >= 1, got {count}")
    rng = np.random.default_rng(seed)
    kinds = kinds or {}
    columns = {}
    for name, (low, high) in ranges.items():
        if kinds.get(name, "Real") in ("Integer", "Enumeration"):
            columns[name] = [int(v) for v in rng.integers(math.ceil(low), math.floor(high) + 1, size=count)]
        else:
            columns[name] = [float(v) for v in rng.uniform(low, high, size=count)]
    return [{name: columns[name][i] for name in ranges} for i in range(count)]


def parse_range(argument: str, kind: str) -> tuple[str, tuple[float, float]]:
    """``"plant.m=180,220"`` -> ``("plant.m", (180.0, 220.0))``."""
    name, texts = parse_value_list(argument, "--uniform")
    if len(texts) != 2:
        raise SweepDefinitionError(f"--uniform {argument!r}: expected NAME=LOW,HIGH")
    if name == STEP:
        raise SweepDefinitionError("--uniform step: a random step would not divide the stop time; "
                                   "vary the step with --vary step=H1,H2,...")
    if kind not in ("Real", "Integer", "Enumeration"):
        raise SweepDefinitionError(f"--uniform {name}: only Real and Integer variables can be sampled, "
                                   f"{name} is {kind}")
    try:
        low, high = (float(parse_value(name, t, "Real")) for t in texts)
    except ParameterArgumentError as exc:
        raise SweepDefinitionError(str(exc).replace("--param", "--uniform", 1)) from None
    if not low <= high:
        raise SweepDefinitionError(f"--uniform {argument!r}: expected LOW <= HIGH, got {low} > {high}")
    return name, (low, high)


def define_cases(vary: Sequence[str], uniform: Sequence[str], samples: int | None, seed: int,
                 kinds: Mapping[str, Mapping[str, str]]) -> list[Case]:
    """The cases of ``--vary`` (full-factorial grid) and ``--samples`` with ``--uniform``.

    With both, every grid point is combined with every random draw (the same draws at each
    grid point); with one of them, its cases alone. Every unknown name is reported at once.
    """
    parsed = [parse_value_list(v) for v in vary]
    names = [n for n, _ in parsed]
    range_names = [parse_value_list(u, "--uniform")[0] for u in uniform]
    problems = check_names(names, kinds, "--vary") + check_names(range_names, kinds, "--uniform")
    repeated = sorted({n for n in names + range_names if (names + range_names).count(n) > 1})
    problems += [f"{n}: given more than once (in --vary or --uniform)" for n in repeated]
    if samples is not None and not uniform:
        problems.append("--samples needs at least one --uniform NAME=LOW,HIGH")
    if uniform and samples is None:
        problems.append("--uniform needs --samples N")
    if samples is not None and samples < 1:
        problems.append(f"--samples must be >= 1, got {samples}")
    try:
        check_seed(seed)
    except SweepDefinitionError as exc:
        problems.append(str(exc))
    if not parsed and not uniform:
        problems.append("nothing to vary: give --vary NAME=V1,V2,... or --samples N with --uniform NAME=LOW,HIGH")
    axes, ranges = {}, {}
    for name, texts in parsed:
        if not check_names([name], kinds, "--vary"):  # unknown names are reported above
            try:
                axes[name] = typed_values(name, texts, kind_of(name, kinds))
            except SweepDefinitionError as exc:
                problems.append(str(exc))
    for argument, name in zip(uniform, range_names):
        if not check_names([name], kinds, "--uniform"):
            try:
                ranges.update([parse_range(argument, kind_of(name, kinds))])
            except SweepDefinitionError as exc:
                problems.append(str(exc))
    if problems:
        raise SweepDefinitionError("\n".join(problems))
    request = [f"--vary {name} ({len(values)} value{'s' if len(values) != 1 else ''})" for name, values in axes.items()]
    if uniform:
        request.append(f"--samples {samples}")
    check_case_count(math.prod(len(v) for v in axes.values()) * (samples if uniform else 1), " x ".join(request))
    points = grid(axes) if axes else [{}]
    if uniform:
        draws = uniform_samples(ranges, samples, seed, {n: kind_of(n, kinds) for n in ranges})
        points = [{**p, **d} for p in points for d in draws]
    return [Case(p) for p in points]


def unique_cases(cases: Sequence[Case], settings: SweepSettings) -> dict[str, Case]:
    """``{case id: case}`` in the given order, repeated cases once."""
    out: dict[str, Case] = {}
    for case in cases:
        out.setdefault(case.case_id(settings), case)
    return out

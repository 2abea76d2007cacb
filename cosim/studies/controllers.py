"""The controller settings a study compares, by name, and how a study's cases run with each.

The controller FMU's two extensions of the paper's law are switched by its Boolean parameters
``current_estimation`` (the ocean-current observer in the guidance) and ``integral_action``
(the integrals of the velocity errors); both off is the paper's law exactly (docs/control.md).
A study given the names ``default,paper`` runs every one of its cases once with each setting,
labelled with the setting's name in the column :data:`CONTROLLER` of its table, so that the
two can be put side by side case by case.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from cosim.errors import CosimError
from cosim.studies.cases import Case

ESTIMATION = "controller.current_estimation"
INTEGRAL = "controller.integral_action"

#: The label column of a study's cases and tables that names the controller setting.
CONTROLLER = "controller"


@dataclass(frozen=True)
class ControllerSetting:
    name: str
    current_estimation: bool
    integral_action: bool
    description: str

    @property
    def bindings(self) -> dict[str, bool]:
        return {ESTIMATION: self.current_estimation, INTEGRAL: self.integral_action}


#: The settings a study can run with, by the name ``--controllers`` takes.
SETTINGS = {s.name: s for s in (
    ControllerSetting("default", True, True, "current estimation and integral action (the controller's defaults)"),
    ControllerSetting("paper", False, False, "the paper's law (no current estimation, no integral action)"),
    ControllerSetting("estimation", True, False, "current estimation only"),
    ControllerSetting("integral", False, True, "integral action only"),
)}

#: The settings a study compares unless told otherwise.
DEFAULT_CONTROLLERS = ("default", "paper")


def parse_controllers(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"default,paper"`` -> ``("default", "paper")``; an unknown or repeated name is an error
    listing the valid ones."""
    names = [n.strip() for n in text.split(",")] if isinstance(text, str) else [str(n).strip() for n in text]
    names = [n for n in names if n]
    unknown = [n for n in names if n not in SETTINGS]
    if unknown or not names:
        valid = ", ".join(f"{s.name} ({s.description})" for s in SETTINGS.values())
        got = ", ".join(repr(n) for n in unknown) if unknown else "nothing"
        raise CosimError(f"--controllers: unknown setting {got}; choose one or more of {valid}, comma-separated")
    if len(set(names)) != len(names):
        raise CosimError(f"--controllers {','.join(names)}: a setting is named more than once")
    return tuple(names)


def with_controllers(cases: Sequence[Case], controllers: Sequence[str]) -> list[Case]:
    """Every case once with each setting: its values plus the setting's bindings, its labels
    plus :data:`CONTROLLER` (the setting's name). The setting's bindings win over a case's."""
    return [Case({**case.values, **SETTINGS[name].bindings}, case.algorithm, {**case.labels, CONTROLLER: name})
            for case in cases for name in controllers]


def describe(controllers: Sequence[str]) -> str:
    """``controllers: default = current estimation and integral action ...; paper = ...``."""
    return "controllers: " + "; ".join(f"{n} = {SETTINGS[n].description}" for n in controllers)


def setting_of(values: Mapping[str, object]) -> str | None:
    """The name of the setting whose two switches ``values`` (``component.variable`` -> value)
    hold; None if it holds neither or a mix no setting has."""
    for setting in SETTINGS.values():
        if (values.get(ESTIMATION), values.get(INTEGRAL)) == (setting.current_estimation, setting.integral_action):
            return setting.name
    return None


COMPENSATION = "controller.compensate_sampling"


def _switches(system, names: Sequence[str]) -> dict[str, bool]:
    """{name: value} of the controller's Boolean parameters ``names`` in ``system``: its
    bindings, else the controller FMU's start values (names it has neither of are left out)."""
    system = system.with_interfaces()
    interface = system.interfaces.get("controller")
    values: dict[str, bool] = {}
    if interface is not None:
        for name in names:
            variable = interface.variables.get(name.partition(".")[2])
            if variable is not None and variable.start is not None:
                values[name] = str(variable.start).lower() in ("true", "1")
    bound = system.parameters()
    values.update({name: bool(bound[name]) for name in names if name in bound})
    return values


def sampling_compensation(system) -> bool | None:
    """Whether the controller of ``system`` compensates its sampling
    (``controller.compensate_sampling``); None for a controller without the switch."""
    return _switches(system, [COMPENSATION]).get(COMPENSATION)


def system_setting(system) -> str:
    """What the controller of ``system`` runs with: the setting's name and description, from
    the system's bindings, else the controller FMU's start values; ``"unknown"`` for a system
    without the two switches."""
    name = setting_of(_switches(system, (ESTIMATION, INTEGRAL)))
    return f"controller: {name} = {SETTINGS[name].description}" if name else "controller: unknown setting"

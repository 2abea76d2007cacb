"""Units in the FMI/Modelica syntax (``"kg.m2/s"``, ``"N.m"``, ``"m/s2"``) as SI base units:
the one unit parser of the project (the FMU builder's ``BaseUnit`` elements, the SSP
writer's unit definitions, the pre-flight unit check)."""

from __future__ import annotations

import math
import re
from typing import NamedTuple

#: The SI base units of an FMI/SSP ``BaseUnit`` (with the radian), in their order there.
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def unit_name(unit: str) -> str:
    """'kg m2/s' -> 'kg.m2/s' (the FMI/Modelica unit syntax)."""
    return unit.strip().replace(" ", ".")


class SIUnit(NamedTuple):
    """A unit as ``factor`` times a product of SI base units (FMI/SSP ``BaseUnit``)."""

    factor: float
    exponents: tuple[tuple[str, int], ...]


_N = {"kg": 1, "m": 1, "s": -2}
_SI_ATOMS: dict[str, tuple[float, dict[str, int]]] = {
    "1": (1.0, {}), "m": (1.0, {"m": 1}), "kg": (1.0, {"kg": 1}), "g": (1e-3, {"kg": 1}),
    "s": (1.0, {"s": 1}), "A": (1.0, {"A": 1}), "K": (1.0, {"K": 1}),
    "mol": (1.0, {"mol": 1}), "cd": (1.0, {"cd": 1}), "rad": (1.0, {"rad": 1}),
    "deg": (math.pi / 180.0, {"rad": 1}), "min": (60.0, {"s": 1}), "h": (3600.0, {"s": 1}),
    "Hz": (1.0, {"s": -1}), "N": (1.0, _N), "J": (1.0, {"kg": 1, "m": 2, "s": -2}),
    "W": (1.0, {"kg": 1, "m": 2, "s": -3}), "Pa": (1.0, {"kg": 1, "m": -1, "s": -2}),
    "V": (1.0, {"kg": 1, "m": 2, "s": -3, "A": -1}),
}
_FACTOR = re.compile(r"^([A-Za-z]+|1)\^?(-?\d+)?$")


def si_unit(unit: str) -> SIUnit | None:
    """Parse ``"m/s2"``, ``"N.m"``, ``"kg*m^2"``, ``"rad/s"`` ...; ``None`` if not understood.

    ``/`` divides by everything up to the next ``/``; ``.`` or ``*`` multiply.
    """
    factor, exponents = 1.0, dict.fromkeys(BASE_UNITS, 0)
    for position, part in enumerate(unit.strip().split("/")):
        sign = 1 if position == 0 else -1
        for token in filter(None, re.split(r"[.*·\s]", part)):
            match = _FACTOR.match(token)
            if match is None or match.group(1) not in _SI_ATOMS:
                return None
            atom_factor, atom = _SI_ATOMS[match.group(1)]
            power = sign * int(match.group(2) or 1)
            factor *= atom_factor ** power
            for base, exponent in atom.items():
                exponents[base] += exponent * power
    return SIUnit(factor, tuple((b, e) for b, e in exponents.items() if e))

"""The FMI 2.0 binding of the adapters: a pythonfmu slave over :class:`~fmu_src.adapters.AdapterCore`.

:class:`Fmi2Slave` turns the version-neutral variable declarations into pythonfmu ``Real``,
``Boolean``, ``Integer`` and ``String`` variables and routes pythonfmu's batched get and set
calls of each type (``get_real``, ``set_integer``, ...) to the adapter's value list. An FMI 2.0 slave class is an adapter combined with this binding, e.g.
``AUVPlant(PlantAdapter, Fmi2Slave)`` in ``fmu_src/auv_plant.py``.

The class keeps pythonfmu's name ``Fmi2Slave``: pythonfmu finds the slave class of an FMU as
the class of its script deepest below a class of that name.

pythonfmu 0.7.0's ``fmi2Instantiate`` (``findClass``) re-executes the script with the
module's dictionary as globals and then releases one reference to that dictionary that it
never took (``Py_DECREF`` of the borrowed ``PyModule_GetDict``). A script whose own code
holds few references to its globals, such as a one-line slave class, then has its module
dictionary freed under the live module after an instantiation or two: the next
instantiation fails, or the process crashes. Each execution of the script creates its slave
class, so :meth:`Fmi2Slave.__init_subclass__` keeps one reference to the script's globals per
class creation, which balances the release.
"""

from __future__ import annotations

import sys
from typing import Any

from pythonfmu import Fmi2Slave as _PythonFmuSlave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from .adapters import BOOLEAN, INPUT, INTEGER, LOCAL, OUTPUT, PARAMETER, REAL, STRING, AdapterCore, variable_kind

#: pythonfmu's variable class of each variable type of the adapters.
_VARIABLE_CLASSES = {REAL: Real, BOOLEAN: Boolean, INTEGER: Integer, STRING: String}


#: References to slave scripts' module dictionaries, one per class creation (see module doc).
_SCRIPT_GLOBALS: list[dict[str, Any]] = []


class Fmi2Slave(AdapterCore, _PythonFmuSlave):
    """pythonfmu (FMI 2.0) binding: variables, batched access and logging."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        module = sys.modules.get(cls.__module__)
        if module is not None:
            _SCRIPT_GLOBALS.append(vars(module))

    def _declare(self, name: str, vr: int, start: Any, causality: str, description: str) -> None:
        values = self._values
        kind = _VARIABLE_CLASSES[variable_kind(start)]
        varying = Fmi2Variability.continuous if kind is Real else Fmi2Variability.discrete
        if causality == PARAMETER:
            kw = dict(variability=Fmi2Variability.fixed)
        elif causality == INPUT:
            kw = dict(variability=varying)
        else:  # outputs (and locals) are computed in initialization mode from parameters (and inputs)
            kw = dict(variability=varying, initial=Fmi2Initial.calculated)
        var = kind(
            name, causality=Fmi2Causality[causality], description=description,
            start=start if causality not in (OUTPUT, LOCAL) else None,
            getter=lambda: values[vr], setter=lambda v: values.__setitem__(vr, v), **kw,
        )
        self.register_variable(var, nested=False)
        assert var.value_reference == vr

    def get_real(self, vrs: list[int]) -> list[float]:
        return self._get_floats(vrs, "fmi2GetReal")

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._set_floats(vrs, values, "fmi2SetReal")

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get_typed(vrs, BOOLEAN, "fmi2GetBoolean")

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set_typed(vrs, values, BOOLEAN, "fmi2SetBoolean")

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._get_typed(vrs, INTEGER, "fmi2GetInteger")

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set_typed(vrs, values, INTEGER, "fmi2SetInteger")

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get_typed(vrs, STRING, "fmi2GetString")

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set_typed(vrs, values, STRING, "fmi2SetString")

    def log_error(self, message: str) -> None:
        # FMI 2.0 log text is a printf format for the importer's logger: escape '%'
        self.log(message.replace("%", "%%"), status=Fmi2Status.error, category="logStatusError")

"""The FMI 3.0 binding of the adapters: a pythonfmu3 slave over :class:`~fmu_src.adapters.AdapterCore`.

:class:`Fmi3Slave` turns the version-neutral variable declarations into pythonfmu3 ``Float64``,
``Boolean``, ``Int32`` (an adapter's Integer) and ``String`` variables, adds the independent
variable ``time`` that FMI 3.0 requires, and routes pythonfmu3's batched get and set calls of
each type (``get_float64``, ``set_int32``, ...) to the adapter's value list.
An FMI 3.0 slave class is an adapter combined with this binding, e.g.
``AUVPlant(PlantAdapter, Fmi3Slave)`` in ``fmu_src/auv_plant_fmi3.py``.

Differences to FMI 2.0 that the binding absorbs:

* pythonfmu3 finds the slave class by the text of the script (a class whose bases name
  ``Fmi3Slave``), hence the name of this class.
* pythonfmu3 sets ``description``, ``author`` and ``license`` to ``None`` on the instance,
  hiding the adapters' class attributes; they are restored here.
* FMI 3.0 log messages are plain text (no printf formatting), so '%' is not escaped.
* pythonfmu3 0.3.4 does not pass the start time of ``fmi3EnterInitializationMode`` to Python;
  the slave's clock is the ``currentCommunicationPoint`` of each step (exact from the first
  step on; before it, time-dependent outputs are those at t = 0).
"""

from __future__ import annotations

from typing import Any

from pythonfmu3 import Fmi3Slave as _PythonFmu3Slave
from pythonfmu3.enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability
from pythonfmu3.variables import Boolean, Float64, Int32, String

from .adapters import (BOOLEAN, INDEPENDENT, INPUT, INTEGER, LOCAL, OUTPUT, PARAMETER, REAL, STRING, AdapterCore,
                       variable_kind)

#: pythonfmu3's variable class of each variable type of the adapters (an FMI 2.0 Integer is an Int32).
_VARIABLE_CLASSES = {REAL: Float64, BOOLEAN: Boolean, INTEGER: Int32, STRING: String}

#: The FMI 3.0 name of each variable type of the adapters.
_TYPE_NAMES = {REAL: "Float64", INTEGER: "Int32"}

_MODEL_ATTRIBUTES = ("description", "author", "license", "version", "copyright")


class Fmi3Slave(AdapterCore, _PythonFmu3Slave):
    """pythonfmu3 (FMI 3.0) binding: variables, batched access and logging."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        for attr in _MODEL_ATTRIBUTES:
            value = getattr(type(self), attr, None)
            if value is not None:
                setattr(self, attr, value)
        self._register("time", 0.0, INDEPENDENT, "simulation time [s]")

    def _declare(self, name: str, vr: int, start: Any, causality: str, description: str) -> None:
        values = self._values
        kind = _VARIABLE_CLASSES[variable_kind(start)]
        varying = Fmi3Variability.continuous if kind is Float64 else Fmi3Variability.discrete
        kw: dict[str, Any] = dict(causality=Fmi3Causality[causality], description=description,
                                  getter=lambda: values[vr], setter=lambda v: values.__setitem__(vr, v))
        if causality == INDEPENDENT:
            kw.update(variability=Fmi3Variability.continuous, getter=lambda: self.time, setter=None)
        elif causality == PARAMETER:
            kw.update(variability=Fmi3Variability.fixed, start=start)
        elif causality == INPUT:
            kw.update(variability=varying, start=start)
        else:  # outputs (and locals) are computed in initialization mode from parameters (and inputs)
            assert causality in (OUTPUT, LOCAL)
            kw.update(variability=varying, initial=Fmi3Initial.calculated)
        var = kind(name, **kw)
        self.register_variable(var, nested=False)
        assert var.value_reference == vr

    def get_float64(self, vrs: list[int]) -> list[float]:
        return self._get_floats(vrs, "fmi3GetFloat64")

    def set_float64(self, vrs: list[int], values: list[float]) -> None:
        self._set_floats(vrs, values, "fmi3SetFloat64")

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get_typed(vrs, BOOLEAN, "fmi3GetBoolean")

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set_typed(vrs, values, BOOLEAN, "fmi3SetBoolean")

    def get_int32(self, vrs: list[int]) -> list[int]:
        return self._get_typed(vrs, INTEGER, "fmi3GetInt32")

    def set_int32(self, vrs: list[int], values: list[int]) -> None:
        self._set_typed(vrs, values, INTEGER, "fmi3SetInt32")

    # pythonfmu3 routes these types to Python; the adapters have no variables of them

    def get_int64(self, vrs: list[int]) -> list[int]:
        return self._get_typed(vrs, "Int64", "fmi3GetInt64")

    def set_int64(self, vrs: list[int], values: list[int]) -> None:
        self._set_typed(vrs, values, "Int64", "fmi3SetInt64")

    def get_uint64(self, vrs: list[int]) -> list[int]:
        return self._get_typed(vrs, "UInt64", "fmi3GetUInt64")

    def set_uint64(self, vrs: list[int], values: list[int]) -> None:
        self._set_typed(vrs, values, "UInt64", "fmi3SetUInt64")

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get_typed(vrs, STRING, "fmi3GetString")

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set_typed(vrs, values, STRING, "fmi3SetString")

    def _type_name(self, kind: str) -> str:
        return _TYPE_NAMES.get(kind, kind)

    def log_error(self, message: str) -> None:
        self.log(message, status=Fmi3Status.error, category="logStatusError")

"""Test FMU logic with a variable of every type the adapters support (Real, Boolean, Integer,
String), for either binding: ``typed_echo.py`` (FMI 2.0) and ``typed_echo_fmi3.py`` (FMI 3.0).

Parameters ``gain`` (Real), ``negate`` (Boolean), ``count`` (Integer, 0 to 1000) and ``label``
(String, not empty); input ``x``. Outputs: ``y = gain * x * count * len(label)`` (negated with
``negate``), ``steps`` (Integer: ``count`` plus the steps done) and ``echo`` (String: the
label followed by ``#`` and the steps done).
"""

from auv_model.errors import ParameterError
from fmu_src.adapters import INPUT, OUTPUT, PARAMETER, AdapterCore


def _count(value):
    if not 0 <= value <= 1000:
        raise ParameterError(f"parameter count must be from 0 to 1000, got {value}")
    return value


def _label(value):
    if not value:
        raise ParameterError("parameter label must not be empty")
    return value


class TypedEchoAdapter(AdapterCore):
    description = "test FMU with Real, Boolean, Integer and String variables"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._gain = self._register("gain", 1.0, PARAMETER, "gain [1]")
        self._negate = self._register("negate", False, PARAMETER, "negate y")
        self._count = self._register("count", 2, PARAMETER, "an Integer parameter")
        self._label = self._register("label", "ab", PARAMETER, "a String parameter")
        self._checks[self._count] = _count
        self._checks[self._label] = _label
        self._x = self._register("x", 0.0, INPUT, "input [1]")
        self._y = self._register("y", None, OUTPUT, "gain * x * count * len(label) [1]")
        self._steps = self._register("steps", 0, OUTPUT, "count plus the steps done")
        self._echo = self._register("echo", "", OUTPUT, "the label, '#' and the steps done")

    def _clear(self):
        super()._clear()
        self.done = 0

    def _initialize(self, keep_state=False):
        if not keep_state:
            self.done = 0

    def _refresh(self):
        v = self._values
        y = v[self._gain] * v[self._x] * v[self._count] * len(v[self._label])
        v[self._y] = -y if v[self._negate] else y
        v[self._steps] = v[self._count] + self.done
        v[self._echo] = f"{v[self._label]}#{self.done}"

    def _step(self, t, h):
        self.done += 1

    def _internal_state(self):
        return self.done

    def _restore_internal_state(self, state):
        self.done = state

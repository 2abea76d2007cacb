"""Test FMU with the AUVPlant interface (its inputs: tau and the current) that holds its initial state and refuses every step
from ``fail_at`` on, logging why: an FMU failing mid-run, for the master's error handling."""

from pythonfmu.enums import Fmi2Causality

from fmu_src.interface import ETA0, NU0, PLANT_INPUTS, PLANT_OUTPUTS, described
from fmu_src.slave import Fmi2Slave


class FaultyPlant(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_ports(PLANT_INPUTS, Fmi2Causality.input)  # tau and the current, ignored
        self._out = self.register_ports(PLANT_OUTPUTS, Fmi2Causality.output)
        self._x0 = [self._register(n, 0.0, Fmi2Causality.parameter, described(n)) for n in ETA0 + NU0]
        self._fail = self._register("fail_at", 1.0, Fmi2Causality.parameter, "time of the injected fault [s]")

    def _initialize(self, keep_state=False):
        x0 = [self._values[vr] for vr in self._x0]
        self._values[self._out] = x0 + x0[6:9]  # at rest in still water: nu_r = nu_1

    def _refresh(self):
        self._initialize()

    def _step(self, t, h):
        if t >= self._values[self._fail] - 1e-9:
            raise RuntimeError(f"injected fault at t = {t} s")

"""Drive a single FMU, FMI 2.0 or 3.0, through cosim.engine.fmi (which also guards against pythonfmu's
and pythonfmu3's exit crash)."""

from __future__ import annotations

import numpy as np

from cosim.engine.fmi import RealBuffer, instance_for


class Standalone:
    """One FMU instance with named batched access, for standalone tests."""

    def __init__(self, fmu, name="fmu", start_values=None, start_time=0.0):
        self.inst = instance_for(name, fmu)
        self.inst.instantiate()
        self.vr = {v.name: v.valueReference for v in self.inst.md.modelVariables}
        self.inst.set_start_values(start_values or {})
        self.inst.setup_experiment(start_time)
        self._buffers = {}

    def buffer(self, names):
        key = tuple(names)
        if key not in self._buffers:
            self._buffers[key] = RealBuffer([self.vr[n] for n in key])
        return self._buffers[key]

    def initialize(self, inputs=None):
        self.inst.enter_initialization_mode()
        if inputs:
            self.set(inputs)
        self.inst.exit_initialization_mode()

    def set(self, values: dict):
        buf = self.buffer(values)
        buf.values[:] = list(values.values())
        self.inst.set(buf)

    def get(self, names) -> np.ndarray:
        buf = self.buffer(names)
        self.inst.get(buf)
        return buf.values.copy()

    def step(self, t, h):
        self.inst.do_step(t, h)

    def free(self):
        self.inst.terminate_and_free()


def controller_inputs(eta, nu, p_d, p_d_dot, p_d_ddot, nu_r=None) -> dict:
    """The controller FMU's inputs by name; ``nu_r`` None: still water (nu_r = nu_1)."""
    from fmu_src import interface as io

    nu_r = list(nu[:3]) if nu_r is None else list(nu_r)
    values = [*eta, *nu, *nu_r, *p_d, *p_d_dot, *p_d_ddot]
    return dict(zip(io.ETA + io.NU + io.NU_R + io.P_D + io.P_D_DOT + io.P_D_DDOT, (float(x) for x in values)))

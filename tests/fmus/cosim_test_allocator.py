"""Test FMU: its output ``blocks`` is ``sys.getallocatedblocks()`` after a step, the number of
blocks held by Python's own allocator (pymalloc): 0 when Python allocates with malloc."""

import sys

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Real


class CosimTestAllocator(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.blocks = 0.0
        self.register_variable(Real("blocks", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def do_step(self, current_time, step_size):
        self.blocks = float(sys.getallocatedblocks())
        return True

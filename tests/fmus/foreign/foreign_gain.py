"""A pythonfmu FMU of another project that bundles its own top-level ``controller`` and
``auv_model`` modules (the names of this project's packages): y = controller.GAIN * u, and
the output ``marker`` = auv_model.MARKER shows which ``auv_model`` it runs."""

import auv_model
import controller
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class ForeignGain(Fmi2Slave):
    author = "another project"
    description = "y = GAIN * u, with its own controller and auv_model modules"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 1.0
        self.y = 0.0
        self.marker = float(auv_model.MARKER)
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("marker", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = controller.GAIN * self.u
        return True

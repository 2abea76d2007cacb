"""Test FMU: a slave whose log messages hold printf conversions ('%s', '%n', '%%').

Each step logs, as a warning, ``100%s %n <step>% done`` written the way pythonfmu's FMI 2.0
convention wants a '%' (``%%``) for the last one: a host's logger must show the text, never
take it as its format. y counts the steps.
"""

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Status


class CosimTestPercent(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def do_step(self, current_time, step_size):
        self.y += 1.0
        self.log(f"100%s %n {self.y:.0f}%% done", status=Fmi2Status.warning, category="logStatusWarning")
        return True

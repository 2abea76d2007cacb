"""BacksteppingController as an FMI 3.0 co-simulation slave (pythonfmu3).

The adapter logic is :class:`fmu_src.adapters.ControllerAdapter`, shared with the FMI 2.0
slave of ``fmu_src/backstepping_controller.py``; this script only binds it to pythonfmu3
(its own module name: one interpreter serves all the process's FMUs).
"""

from fmu_src.adapters import ControllerAdapter
from fmu_src.slave3 import Fmi3Slave


class BacksteppingController(ControllerAdapter, Fmi3Slave):
    """Backstepping trajectory-tracking controller (outputs X, M, N and diagnostics)."""

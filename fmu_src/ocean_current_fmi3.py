"""OceanCurrent as an FMI 3.0 co-simulation slave (pythonfmu3).

The adapter logic is :class:`fmu_src.adapters.OceanCurrentAdapter`, shared with the FMI 2.0
slave of ``fmu_src/ocean_current.py``; this script only binds it to pythonfmu3 (its own
module name: one interpreter serves all the process's FMUs).
"""

from fmu_src.adapters import OceanCurrentAdapter
from fmu_src.slave3 import Fmi3Slave


class OceanCurrent(OceanCurrentAdapter, Fmi3Slave):
    """Ocean current (NED velocity of the water and its rate)."""

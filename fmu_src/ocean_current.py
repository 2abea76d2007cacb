"""OceanCurrent as an FMI 2.0 co-simulation slave (pythonfmu).

The adapter logic is :class:`fmu_src.adapters.OceanCurrentAdapter`, shared with the FMI 3.0
slave of ``fmu_src/ocean_current_fmi3.py``; this script only binds it to pythonfmu.
"""

from fmu_src.adapters import OceanCurrentAdapter
from fmu_src.slave import Fmi2Slave


class OceanCurrent(OceanCurrentAdapter, Fmi2Slave):
    """Ocean current (NED velocity of the water and its rate)."""

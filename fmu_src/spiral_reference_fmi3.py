"""SpiralReference as an FMI 3.0 co-simulation slave (pythonfmu3).

The adapter logic is :class:`fmu_src.adapters.ReferenceAdapter`, shared with the FMI 2.0
slave of ``fmu_src/spiral_reference.py``; this script only binds it to pythonfmu3 (its own
module name: one interpreter serves all the process's FMUs).
"""

from fmu_src.adapters import ReferenceAdapter
from fmu_src.slave3 import Fmi3Slave


class SpiralReference(ReferenceAdapter, Fmi3Slave):
    """Spiral (helix) reference trajectory with analytic first and second derivatives."""

"""AUVPlant as an FMI 3.0 co-simulation slave (pythonfmu3).

The adapter logic is :class:`fmu_src.adapters.PlantAdapter`, shared with the FMI 2.0 slave
of ``fmu_src/auv_plant.py``; this script only binds it to pythonfmu3. Its module name differs
from the FMI 2.0 script's because one interpreter serves every pythonfmu and pythonfmu3 FMU
of a process (docs/fmi-notes.md).
"""

from fmu_src.adapters import PlantAdapter
from fmu_src.slave3 import Fmi3Slave


class AUVPlant(PlantAdapter, Fmi3Slave):
    """Underactuated AUV plant (inputs X, M, N; outputs eta and nu)."""

"""WaypointReference as an FMI 3.0 co-simulation slave (pythonfmu3).

The adapter logic is :class:`fmu_src.mission_adapter.WaypointReferenceAdapter`, shared with the
FMI 2.0 slave of ``fmu_src/waypoint_reference.py``; this script only binds it to pythonfmu3 (its
own module name: one interpreter serves all the process's FMUs).
"""

from fmu_src.mission_adapter import WaypointReferenceAdapter
from fmu_src.slave3 import Fmi3Slave


class WaypointReference(WaypointReferenceAdapter, Fmi3Slave):
    """Reference trajectory of a waypoint mission with continuous velocity and acceleration."""

"""WaypointReference as an FMI 2.0 co-simulation slave (pythonfmu).

The adapter logic is :class:`fmu_src.mission_adapter.WaypointReferenceAdapter`, shared with the
FMI 3.0 slave of ``fmu_src/waypoint_reference_fmi3.py``; this script only binds it to pythonfmu.
"""

from fmu_src.mission_adapter import WaypointReferenceAdapter
from fmu_src.slave import Fmi2Slave


class WaypointReference(WaypointReferenceAdapter, Fmi2Slave):
    """Reference trajectory of a waypoint mission with continuous velocity and acceleration."""

"""The AUV spiral scenario: the system and its defaults, the FMUs' build, the continuous-time run,
summary metrics, figures and the FMI cross-check files; and its waypoint missions (``mission``:
the same system with the reference a WaypointReference)."""

"""The foreign FMU's own ``auv_model`` package (not this project's)."""

MARKER = 4242.0

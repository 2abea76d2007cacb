"""The foreign FMU's own ``controller`` module (not this project's package)."""

GAIN = 7.0

"""SSP 1.0 system files: read an ``.ssd`` or ``.ssp`` into the engine's system model, and write one."""

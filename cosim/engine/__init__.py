"""The co-simulation engine: FMU instances, the master and its compiled loop, the system model,
pre-flight checks and results. It co-simulates any system; it knows no scenario."""

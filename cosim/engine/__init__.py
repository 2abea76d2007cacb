"""The co-simulation engine: the FMU interfaces, the system model, the pre-flight check and execution
order, FMU instances, the master and its compiled loop, and results. It co-simulates any system;
it knows no scenario."""

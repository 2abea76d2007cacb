"""The AUV spiral scenario: the system, the FMUs' build, the continuous-time reference run,
summary metrics, figures and the FMI cross-check files."""

"""The AUV spiral scenario: the system and its defaults, the FMUs' build, the continuous-time run,
summary metrics, figures and the FMI cross-check files."""

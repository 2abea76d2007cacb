"""The co-simulation side of the project: the engine (``engine``), SSP files (``ssp``), one run of a
system (``runs``), the spiral scenario and its waypoint missions (``spiral``), sweeps and studies (``studies``), third-party
masters (``interop``), the tools that build FMUs (``build``) and the command line (``cli``)."""

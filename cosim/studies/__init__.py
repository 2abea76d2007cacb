"""Parameter sweeps and studies: cases, the instance pool, the case store, the sweep (on the
command's own worker processes or on Dask), its report, and the studies built on it."""

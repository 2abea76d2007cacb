"""Parameter sweeps and studies: cases, the instance pool, the case store, the sweep on Dask,
its report, and the studies built on it."""

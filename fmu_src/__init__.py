"""What runs inside, or ships inside, the project's FMUs.

========================  ===============================================================
``interface``             the FMI variable names, units and parameter tables of each FMU
``adapters``              FMI variables <-> the pure models of ``auv_model`` and ``controller``
``slave``, ``slave3``     the adapters bound to pythonfmu (FMI 2.0) and pythonfmu3 (FMI 3.0)
``auv_plant``, ...        the slave scripts, one per FMU and FMI version (``*_fmi3``)
``native/``               the C sources: the native FMI layer of the Python FMUs and its
                          Python loader, and the native plant ``AUVPlantC``
========================  ===============================================================

The tools that build FMUs from these files are in :mod:`cosim.build`.
"""

"""The tools that make FMUs and compile C, used by the FMU builders and by the engine alike:

========================  ===============================================================
``compiler``              find the C compiler, compile into the digest-keyed ``native`` cache
``units``                 FMI/Modelica unit strings as SI base units (builders, SSP, checks)
``python_fmus``           build the Python FMUs (pythonfmu, pythonfmu3) and complete their
                          model descriptions
``native_layer``          compile the native FMI layer and install it into a Python FMU
``native_plant``          build the native C plant ``AUVPlantC``
========================  ===============================================================

What runs or ships inside an FMU lives in :mod:`fmu_src`; these modules read it and never
ship. Nothing here is imported by :mod:`fmu_src`, :mod:`auv_model` or :mod:`controller`.
"""

"""The continuous-time run under its earlier name: :func:`run_reference` is
:func:`cosim.spiral.continuous.run_continuous` (the "reference" of this project is the trajectory)."""

from cosim.spiral.continuous import PARAMETER_KINDS, PARAMETER_TABLES, build_loop, record_to_result
from cosim.spiral.continuous import run_continuous as run_reference

__all__ = ["PARAMETER_KINDS", "PARAMETER_TABLES", "build_loop", "record_to_result", "run_reference"]

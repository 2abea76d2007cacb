"""controller: reference trajectories, kinematic guidance and backstepping control of the AUV.

Pure Python, built on :mod:`auv_model`; knows nothing of FMI. Layers (docs/control.md):

* :mod:`controller.reference`: p_d(t) with analytic derivatives (the nominal spiral, a straight line).
* :mod:`controller.guidance`: step 0, position error -> (u_d, theta_d, psi_d).
* :mod:`controller.backstepping`: steps 1-2, attitude and dynamic backstepping with the
  tracking differentiators -> tau_a = (X, M, N).
* :mod:`controller.closed_loop`: the loop without FMI, continuous-time and sampled-data.

The control law and its filters compute with plain floats and need nothing beyond the
standard library (that is what the controller FMU runs); :mod:`controller.closed_loop` uses
numpy and scipy and is imported when one of its names is first used.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .backstepping import FILTER_STATES, BacksteppingController, ControlOutput
from .guidance import GuidanceCommand, guidance, wrap
from .parameters import NOMINAL, ControllerParameters, parameter_table
from .reference import Spiral, StraightLine, Trajectory, check_feasible, reference_table

__all__ = [
    "BacksteppingController", "ClosedLoop", "ControlOutput", "ControllerParameters", "DIAGNOSTICS",
    "FILTER_STATES", "GuidanceCommand", "LoopRecord", "NOMINAL", "Spiral", "StraightLine", "Trajectory",
    "check_feasible", "guidance", "parameter_table", "reference_table", "simulate_continuous",
    "simulate_sampled", "wrap",
]

#: Names of :mod:`controller.closed_loop` (numpy and scipy), imported on first use.
_CLOSED_LOOP = ("DIAGNOSTICS", "ClosedLoop", "LoopRecord", "simulate_continuous", "simulate_sampled")

if TYPE_CHECKING:
    from .closed_loop import DIAGNOSTICS, ClosedLoop, LoopRecord, simulate_continuous, simulate_sampled


def __getattr__(name: str) -> Any:
    if name in _CLOSED_LOOP:
        value = getattr(importlib.import_module(".closed_loop", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

"""controller: reference trajectories, kinematic guidance and backstepping control of the AUV.

Pure numpy/scipy, built on :mod:`auv_model`; knows nothing of FMI. Layers (docs/control.md):

* :mod:`controller.reference`: p_d(t) with analytic derivatives (the nominal spiral, a straight line).
* :mod:`controller.guidance`: step 0, position error -> (u_d, theta_d, psi_d).
* :mod:`controller.backstepping`: steps 1-2, attitude and dynamic backstepping with the
  tracking differentiators -> tau_a = (X, M, N).
* :mod:`controller.closed_loop`: the loop without FMI, continuous-time and sampled-data.
"""

from .backstepping import FILTER_STATES, BacksteppingController, ControlOutput
from .closed_loop import DIAGNOSTICS, ClosedLoop, LoopRecord, simulate_continuous, simulate_sampled
from .guidance import GuidanceCommand, guidance, wrap
from .parameters import NOMINAL, ControllerParameters, parameter_table
from .reference import Spiral, StraightLine, Trajectory, check_feasible, reference_table

__all__ = [
    "BacksteppingController", "ClosedLoop", "ControlOutput", "ControllerParameters", "DIAGNOSTICS",
    "FILTER_STATES", "GuidanceCommand", "LoopRecord", "NOMINAL", "Spiral", "StraightLine", "Trajectory",
    "check_feasible", "guidance", "parameter_table", "reference_table", "simulate_continuous",
    "simulate_sampled", "wrap",
]

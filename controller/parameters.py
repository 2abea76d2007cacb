"""Controller gains, filters and limits (docs/control.md): one frozen dataclass.

Field metadata carry the FMU variable name (``K.x``), the unit and a description; the
controller FMU, the SSP writer and the command line read their defaults from here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from auv_model import tables
from auv_model.tables import parameter_field as _g
from auv_model.errors import ParameterError


#: The largest input delay (in communication steps) the sampling compensation accounts for.
MAX_INPUT_DELAY = 10


@dataclass(frozen=True)
class ControllerParameters:
    """Guidance, backstepping, tracking-differentiator and limit settings (defaults: the nominal values)."""

    K_x: float = _g(0.2, "1/s", "position gain k_x of the guidance law", "K.x")
    K_y: float = _g(0.2, "1/s", "position gain k_y of the guidance law", "K.y")
    K_z: float = _g(0.2, "1/s", "position gain k_z of the guidance law", "K.z")
    k_theta: float = _g(1.0, "1/s", "pitch attitude gain")
    k_psi: float = _g(1.0, "1/s", "yaw attitude gain")
    k_u: float = _g(2.0, "1/s", "surge velocity gain")
    k_q: float = _g(2.0, "1/s", "pitch rate gain")
    k_r: float = _g(2.0, "1/s", "yaw rate gain")
    omega_f: float = _g(4.0, "rad/s", "natural frequency of the pitch and yaw tracking differentiators")
    zeta_f: float = _g(1.0, "1", "damping ratio of the pitch and yaw tracking differentiators")
    omega_u: float = _g(4.0, "rad/s", "bandwidth of the first-order surge-speed differentiator")
    u_min: float = _g(0.05, "m/s", "floor of the desired surge speed u_d")
    h_min: float = _g(0.05, "m/s", "floor of the horizontal speed h used by the guidance")
    theta_max: float = _g(math.radians(60.0), "rad", "clip of the desired pitch angle theta_d")
    saturate_error: bool = _g(False, "", "saturate the position error: sigma(e) = e_sat tanh(e / e_sat)")
    e_sat: float = _g(5.0, "m", "position-error saturation level (when saturate_error)")
    saturate_tau: bool = _g(False, "", "clip X, M, N to +-tau_max (actuator limits)")
    tau_max_X: float = _g(300.0, "N", "surge force limit (when saturate_tau)", "tau_max.X")
    tau_max_M: float = _g(100.0, "N.m", "pitch moment limit (when saturate_tau)", "tau_max.M")
    tau_max_N: float = _g(100.0, "N.m", "yaw moment limit (when saturate_tau)", "tau_max.N")
    command_filtered: bool = _g(
        False, "", "use the filter outputs as references (command-filtered mode) instead of the raw commands"
    )
    command_feedforward: bool = _g(
        True, "", "with current_estimation: feed the tracking differentiators the analytic rates of the guidance "
        "commands, which a current makes change around every turn (false, or without current estimation: the "
        "filters alone)"
    )
    cross_term: bool = _g(True, "", "include the -G^-T z1 Lyapunov cross term in the rate laws")
    five_dof: bool = _g(False, "", "5-DOF controller: read phi = p = 0")
    compensate_sampling: bool = _g(
        True, "", "choose the held output so that the sampled loop tracks like the continuous law "
        "(false: the continuous law evaluated at the sample instants)"
    )
    sample_time: float = _g(
        0.0, "s", "controller step assumed for the first output (0: the first output is uncompensated; "
        "later outputs use the last communication step size)"
    )
    input_delay_steps: float = _g(
        -1.0, "1", "age of the inputs in communication steps when the outputs are computed, a whole number "
        "(0 for Gauss-Seidel, 1 for Jacobi, libcosim and ecos); -1: detect (1 when the outputs are read "
        "before the inputs are set after a step, else 0)"
    )
    current_estimation: bool = _g(
        True, "", "estimate the ocean current from position, attitude and the water-relative velocity nu_r and "
        "steer through the water (false: the law on the velocity over ground nu, as in still water)"
    )
    omega_c: float = _g(0.5, "rad/s", "bandwidth of the current observer (a triple pole at -omega_c)")
    integral_action: bool = _g(
        True, "", "integral action on the surge, pitch-rate and yaw-rate errors (rejects model error)"
    )
    k_i_u: float = _g(1.0, "1/s2", "integral gain of the surge-velocity loop (0: none)", "k_i.u")
    k_i_q: float = _g(1.0, "1/s2", "integral gain of the pitch-rate loop (0: none)", "k_i.q")
    k_i_r: float = _g(1.0, "1/s2", "integral gain of the yaw-rate loop (0: none)", "k_i.r")
    divergence_speed: float = _g(
        10.0, "m/s", "the closed loop counts as diverged when a body speed (m/s) or rate (rad/s) exceeds this "
        "and twice the fastest of the start (the nominal vehicle cruises at 1 m/s); 0: no check"
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _checked(f, getattr(self, f.name)))
        if self.saturate_error and not self.e_sat > 0.0:
            raise ParameterError(f"controller parameter e_sat must be > 0 when saturate_error is true, got {self.e_sat}")

    @classmethod
    def check_value(cls, name: str, value: Any) -> Any:
        """``value`` for the parameter ``name`` (its FMU name, ``K.x``) checked against the range
        that parameter has on its own (the range of e_sat depends on saturate_error and is
        checked by the whole set); returns it as a float or a Boolean. Raises
        :class:`ParameterError` naming the parameter and its valid range."""
        return _checked(_FIELDS[name], value)

    @property
    def input_delay(self) -> int:
        return int(self.input_delay_steps)

    @property
    def feedforward(self) -> bool:
        """The command rates are fed forward: ``command_feedforward`` with ``current_estimation``
        (the rates take the current estimate's; with both switches of the paper's law off, the
        law is the paper's exactly)."""
        return self.command_feedforward and self.current_estimation

    @property
    def K(self) -> tuple[float, float, float]:
        return (self.K_x, self.K_y, self.K_z)

    @property
    def tau_max(self) -> tuple[float, float, float]:
        return (self.tau_max_X, self.tau_max_M, self.tau_max_N)

    @property
    def k_i(self) -> tuple[float, float, float]:
        """The integral gains (k_i.u, k_i.q, k_i.r), all 0 without integral action."""
        return (self.k_i_u, self.k_i_q, self.k_i_r) if self.integral_action else (0.0, 0.0, 0.0)

    def replace(self, **changes: Any) -> "ControllerParameters":
        return dataclasses.replace(self, **changes)


def _checked(f: dataclasses.Field, value: Any) -> Any:
    name = tables.fmu_name(f)
    if isinstance(f.default, bool):
        if not isinstance(value, bool):
            raise ParameterError(f"controller parameter {name} must be a Boolean, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"controller parameter {name} must be a finite number, got {value!r}")
    value = float(value)
    if name == "divergence_speed":
        if value < 0.0:
            raise ParameterError(f"controller parameter divergence_speed must be >= 0 (0: no check), got {value}")
    elif name == "sample_time":
        if value < 0.0:
            raise ParameterError(f"controller parameter sample_time must be >= 0 s (0: the last step size), got {value}")
    elif name == "input_delay_steps":
        if value not in range(-1, MAX_INPUT_DELAY + 1):
            raise ParameterError(
                f"controller parameter input_delay_steps must be a whole number from 0 to {MAX_INPUT_DELAY}, "
                f"or -1 (detect), got {value}"
            )
    elif name.startswith("k_i."):
        if value < 0.0:
            raise ParameterError(f"controller parameter {name} must be >= 0 (0: no integral action in that loop), got {value}")
    elif name != "e_sat" and value <= 0.0:
        raise ParameterError(f"controller parameter {name} must be > 0, got {value}")
    if name == "theta_max" and not value < math.pi / 2:
        raise ParameterError(
            f"controller parameter theta_max must be < pi/2 rad (90 deg, the Euler singularity), got {value}"
        )
    return value


_FIELDS = {tables.fmu_name(f): f for f in dataclasses.fields(ControllerParameters)}

NOMINAL = ControllerParameters()


def parameter_table() -> tuple[tuple[str, Any, str, str], ...]:
    """(FMU name, default, unit, description) of every controller parameter."""
    return tables.table(ControllerParameters)

"""The FMU interfaces (docs/cosimulation.md): one tuple of names per port group.

Every adapter, the native plant, the SSP writer and the master read their variable names
from here, so a name is typed exactly once. Names are FMI *structured* names.
"""

from __future__ import annotations

ETA = ("eta.x", "eta.y", "eta.z", "eta.phi", "eta.theta", "eta.psi")
NU = ("nu.u", "nu.v", "nu.w", "nu.p", "nu.q", "nu.r")
TAU = ("tau.X", "tau.M", "tau.N")
P_D = ("p_d.x", "p_d.y", "p_d.z")
P_D_DOT = ("p_d_dot.x", "p_d_dot.y", "p_d_dot.z")
P_D_DDOT = ("p_d_ddot.x", "p_d_ddot.y", "p_d_ddot.z")
REFERENCE_OUTPUTS = P_D + P_D_DOT + P_D_DDOT
V_C = ("v_c.x", "v_c.y", "v_c.z")
V_C_DOT = ("v_c_dot.x", "v_c_dot.y", "v_c_dot.z")
#: The ocean current as the current model gives it and the plant takes it (NED velocity, rate).
CURRENT = V_C + V_C_DOT
NU_R = ("nu_r.u", "nu_r.v", "nu_r.w")
PLANT_INPUTS = TAU + CURRENT
#: The plant's outputs, all read by the controller: its motion over ground and through the water.
PLANT_OUTPUTS = ETA + NU + NU_R
#: Every output of the plant (the same as PLANT_OUTPUTS, which the controller reads whole).
PLANT_ALL_OUTPUTS = PLANT_OUTPUTS
CONTROLLER_INPUTS = PLANT_OUTPUTS + REFERENCE_OUTPUTS
V_C_HAT = ("v_c_hat.x", "v_c_hat.y", "v_c_hat.z")
CONTROLLER_DIAGNOSTICS = ("u_d", "theta_d", "psi_d", "q_d", "r_d", "e.x", "e.y", "e.z") + V_C_HAT
CONTROLLER_OUTPUTS = TAU + CONTROLLER_DIAGNOSTICS
#: WaypointReference's output besides the reference: what p_d is on (a leg, a turn, past the end).
MISSION_DIAGNOSTICS = ("mission.segment",)
WAYPOINT_REFERENCE_OUTPUTS = REFERENCE_OUTPUTS + MISSION_DIAGNOSTICS

ETA0 = ("eta0.x", "eta0.y", "eta0.z", "eta0.phi", "eta0.theta", "eta0.psi")
NU0 = ("nu0.u", "nu0.v", "nu0.w", "nu0.p", "nu0.q", "nu0.r")

#: SI unit of each port, by the part of the name after the group (used in descriptions).
UNITS = {
    "eta.x": "m", "eta.y": "m", "eta.z": "m", "eta.phi": "rad", "eta.theta": "rad", "eta.psi": "rad",
    "nu.u": "m/s", "nu.v": "m/s", "nu.w": "m/s", "nu.p": "rad/s", "nu.q": "rad/s", "nu.r": "rad/s",
    "tau.X": "N", "tau.M": "N.m", "tau.N": "N.m",
    "v_c.x": "m/s", "v_c.y": "m/s", "v_c.z": "m/s", "v_c_dot.x": "m/s2", "v_c_dot.y": "m/s2", "v_c_dot.z": "m/s2",
    "nu_r.u": "m/s", "nu_r.v": "m/s", "nu_r.w": "m/s",
    "p_d.x": "m", "p_d.y": "m", "p_d.z": "m",
    "p_d_dot.x": "m/s", "p_d_dot.y": "m/s", "p_d_dot.z": "m/s",
    "p_d_ddot.x": "m/s2", "p_d_ddot.y": "m/s2", "p_d_ddot.z": "m/s2",
    "u_d": "m/s", "theta_d": "rad", "psi_d": "rad", "q_d": "rad/s", "r_d": "rad/s",
    "e.x": "m", "e.y": "m", "e.z": "m",
    "v_c_hat.x": "m/s", "v_c_hat.y": "m/s", "v_c_hat.z": "m/s",
    "mission.segment": "1",
}
UNITS.update({n0: UNITS[n] for n0, n in zip(ETA0 + NU0, ETA + NU)})

DESCRIPTIONS = {
    "eta.x": "north position of the CG (NED)", "eta.y": "east position of the CG (NED)",
    "eta.z": "down position of the CG (NED)", "eta.phi": "roll angle (zyx Euler)",
    "eta.theta": "pitch angle (zyx Euler)", "eta.psi": "yaw angle (zyx Euler, unwrapped)",
    "nu.u": "surge velocity (body)", "nu.v": "sway velocity (body)", "nu.w": "heave velocity (body)",
    "nu.p": "roll rate (body)", "nu.q": "pitch rate (body)", "nu.r": "yaw rate (body)",
    "tau.X": "propeller surge force", "tau.M": "pitch moment", "tau.N": "yaw moment",
    "v_c.x": "ocean current velocity, north (NED)", "v_c.y": "ocean current velocity, east (NED)",
    "v_c.z": "ocean current velocity, down (NED)",
    "v_c_dot.x": "rate of change of the north current velocity",
    "v_c_dot.y": "rate of change of the east current velocity",
    "v_c_dot.z": "rate of change of the down current velocity",
    "nu_r.u": "surge velocity through the water (body)", "nu_r.v": "sway velocity through the water (body)",
    "nu_r.w": "heave velocity through the water (body)",
    "p_d.x": "reference north position", "p_d.y": "reference east position", "p_d.z": "reference down position",
    "p_d_dot.x": "reference north velocity", "p_d_dot.y": "reference east velocity",
    "p_d_dot.z": "reference down velocity",
    "p_d_ddot.x": "reference north acceleration", "p_d_ddot.y": "reference east acceleration",
    "p_d_ddot.z": "reference down acceleration",
    "u_d": "desired surge speed (guidance)", "theta_d": "desired pitch angle (guidance)",
    "psi_d": "desired yaw angle (guidance)", "q_d": "desired pitch rate (attitude backstepping)",
    "r_d": "desired yaw rate (attitude backstepping)",
    "e.x": "position error x - x_d", "e.y": "position error y - y_d", "e.z": "position error z - z_d",
    "v_c_hat.x": "estimated ocean current, north (NED)", "v_c_hat.y": "estimated ocean current, east (NED)",
    "v_c_hat.z": "estimated ocean current, down (NED)",
    "mission.segment": "what p_d is on: 0 a leg, 1 a turn, 2 the run-on past the last waypoint",
}
DESCRIPTIONS.update({n0: "initial " + DESCRIPTIONS[n] for n0, n in zip(ETA0 + NU0, ETA + NU)})


def described(name: str) -> str:
    """'<description> [<unit>]' for a port or initial-state name."""
    return f"{DESCRIPTIONS[name]} [{UNITS[name]}]"


def initial_state_table() -> tuple[tuple[str, float, str, str], ...]:
    """(name, default, unit, description) of the plant's initial-state parameters."""
    return tuple((n, 0.0, UNITS[n], DESCRIPTIONS[n]) for n in ETA0 + NU0)


def _parameter_tables() -> dict[str, tuple[tuple[str, object, str, str], ...]]:
    from auv_model import parameter_table, settings_table
    from controller import parameter_table as controller_table
    from auv_model.current import current_table
    from controller.mission import mission_parameter_table
    from controller.reference import reference_table

    return {
        "AUVPlant": parameter_table() + initial_state_table() + settings_table(),
        "BacksteppingController": controller_table() + parameter_table(),
        "SpiralReference": reference_table(),
        "OceanCurrent": current_table(),
        "WaypointReference": mission_parameter_table() + parameter_table(),
    }


#: The parameters of each FMU (by model name) as (name, default, unit, description), in the
#: order the adapters register them.
PARAMETER_TABLES = _parameter_tables()

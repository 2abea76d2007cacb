"""The spiral scenario (``docs/control.md``, "The nominal scenario") as a system of four FMUs.

Components ``plant`` (AUVPlant), ``controller`` (BacksteppingController), ``reference``
(SpiralReference) and ``current`` (OceanCurrent), wired by name: every plant output and every
reference output drives the controller input of the same name, the controller's tau drives the
plant, and the current's v_c.* and v_c_dot.* drive the plant's. The scenario's initial state
p(0) = p_d(0) + [-3, -3, 2] m is bound as plant parameters; everything else keeps the FMUs'
defaults, which come from the parameter tables of the pure packages (the current's: still
water, so that ``--param current.speed=0.5`` is what puts the vehicle in a current).
"""

from __future__ import annotations

from pathlib import Path

from fmu_src import interface

from cosim.engine.system import Component, Connection, System

#: Model identifier of each component's FMU.
FMU_NAMES = {"plant": "AUVPlant", "controller": "BacksteppingController", "reference": "SpiralReference",
             "current": "OceanCurrent"}

#: The nominal scenario's bindings (``component.variable``: value).
NOMINAL_BINDINGS: dict[str, float] = {
    "plant.eta0.x": -3.0, "plant.eta0.y": 17.0, "plant.eta0.z": 2.0,
}

#: The scenario's run: its stop time and communication step (s). The one home of both: the
#: spiral system proposes them, and the command line, the studies and the cross-check default to them.
DEFAULT_STOP_TIME = 300.0
DEFAULT_STEP = 0.05

#: The algorithm of the scenario's continuous-time run, as summaries and a sweep's table name it.
CONTINUOUS_ALGORITHM = "reference"


def run_defaults(system: System, step: float | None = None, stop_time: float | None = None) -> tuple[float, float]:
    """The step and stop time of a run of ``system``: those given, else the system's, else the scenario's."""
    step = step if step is not None else system.step if system.step is not None else DEFAULT_STEP
    stop_time = stop_time if stop_time is not None else system.stop_time if system.stop_time is not None else DEFAULT_STOP_TIME
    return step, stop_time


def spiral_connections() -> tuple[Connection, ...]:
    return (
        tuple(Connection("plant", n, "controller", n) for n in interface.PLANT_OUTPUTS)
        + tuple(Connection("reference", n, "controller", n) for n in interface.REFERENCE_OUTPUTS)
        + tuple(Connection("controller", n, "plant", n) for n in interface.TAU)
        + tuple(Connection("current", n, "plant", n) for n in interface.CURRENT)
    )


def spiral_system(fmu_dir: Path, *, relative: bool = False) -> System:
    """The spiral system over the FMUs in ``fmu_dir`` (sources relative to it if ``relative``)."""
    fmu_dir = Path(fmu_dir).resolve()
    components = tuple(
        Component(name, Path(f"{fmu}.fmu") if relative else fmu_dir / f"{fmu}.fmu", {})
        for name, fmu in FMU_NAMES.items()
    )
    system = System("spiral", components, spiral_connections(), 0.0, DEFAULT_STOP_TIME, base_dir=fmu_dir, step=DEFAULT_STEP)
    return system.with_parameters(NOMINAL_BINDINGS)

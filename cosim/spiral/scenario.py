"""The spiral scenario (``docs/control.md``, "The nominal scenario") as a system of three FMUs.

Components ``plant`` (AUVPlant), ``controller`` (BacksteppingController) and ``reference``
(SpiralReference), wired by name: every plant output and every reference output drives the
controller input of the same name, and the controller's tau drives the plant. The scenario's
initial state p(0) = p_d(0) + [-3, -3, 2] m is bound as plant parameters; everything else
keeps the FMUs' defaults, which come from the parameter tables of the pure packages.
"""

from __future__ import annotations

from pathlib import Path

from fmu_src import interface

from cosim.engine.system import Component, Connection, System

#: Model identifier of each component's FMU.
FMU_NAMES = {"plant": "AUVPlant", "controller": "BacksteppingController", "reference": "SpiralReference"}

#: The nominal scenario's bindings (``component.variable``: value).
NOMINAL_BINDINGS: dict[str, float] = {
    "plant.eta0.x": -3.0, "plant.eta0.y": 17.0, "plant.eta0.z": 2.0,
}

#: The scenario's run: its stop time and communication step (s). The one home of both: the
#: spiral system proposes them, and the command line, the studies and the cross-check default to them.
STOP_TIME = 300.0
STEP = 0.05


def spiral_connections() -> tuple[Connection, ...]:
    return (
        tuple(Connection("plant", n, "controller", n) for n in interface.PLANT_OUTPUTS)
        + tuple(Connection("reference", n, "controller", n) for n in interface.REFERENCE_OUTPUTS)
        + tuple(Connection("controller", n, "plant", n) for n in interface.TAU)
    )


def spiral_system(fmu_dir: Path, *, relative: bool = False) -> System:
    """The spiral system over the FMUs in ``fmu_dir`` (sources relative to it if ``relative``)."""
    fmu_dir = Path(fmu_dir).resolve()
    components = tuple(
        Component(name, Path(f"{fmu}.fmu") if relative else fmu_dir / f"{fmu}.fmu", {})
        for name, fmu in FMU_NAMES.items()
    )
    system = System("spiral", components, spiral_connections(), 0.0, STOP_TIME, base_dir=fmu_dir, step=STEP)
    return system.with_parameters(NOMINAL_BINDINGS)

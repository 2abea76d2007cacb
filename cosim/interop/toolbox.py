"""fmu-manipulation-toolbox's container: an SSP system packed into one FMU and run by FMPy.

The toolbox (``fmucontainer``, Renault's FMU Manipulation Toolbox) builds a co-simulation FMU
that holds the system's FMUs, their connections and start values, and steps them in its own C
code: in parallel mode (the default) every embedded FMU steps from the values of the last
communication point, which is Jacobi; in sequential mode it steps them one after the other in
the listed order and passes each one's new outputs on at once (docs/third-party-masters.md).

The toolbox reads an SSP file but not its parameter bindings, so :func:`container_description`
writes the system as the toolbox's JSON description instead: one embedded FMU per component
(named after the component, ``plant.fmu``), a ``link`` per connection, a ``start`` value per
bound parameter, and every variable exposed under ``component.variable``.
"""

from __future__ import annotations

import contextlib
import json
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

from cosim.interop.plan import InteropError, Plan, result_of
from cosim.ssp.archive import read_system

#: File names inside the folder the container is built in.
DESCRIPTION = "container.json"
CONTAINER = "container.fmu"


def container_description(system, step: float, outputs_of: Mapping[str, Sequence[str]], *,
                          sequential: bool = False, order: Sequence[str] | None = None) -> dict:
    """The toolbox's JSON description of ``system`` (a :class:`cosim.engine.system.System`):
    embedded FMUs named after the components, in ``order`` (default: the system's), every
    connection as a link, every bound parameter as a start value (its exact decimal text).
    ``outputs_of`` names each component's outputs: those no connection reads are exposed as
    container outputs ``component.variable`` (the linked ones are exposed as locals of that name)."""
    names = list(system.component_names if order is None else order)
    unknown = sorted(set(names) ^ set(system.component_names))
    if unknown or len(names) != len(set(names)):
        raise InteropError(f"order {names!r} must name each component of the system once: "
                           f"{', '.join(system.component_names)}")
    sources = {c.name: str(Path(c.source).resolve()) for c in system.components}
    linked = {(c.start_component, c.start_variable) for c in system.connections}
    free = [(name, variable) for name in names for variable in outputs_of[name] if (name, variable) not in linked]
    return {
        "name": CONTAINER,
        "step_size": step,
        "sequential": sequential,
        "auto_link": False, "auto_input": False, "auto_parameter": True,
        "auto_output": False, "auto_local": True,
        "fmu": [f"{n}.fmu" for n in names],
        "path": {f"{n}.fmu": sources[n] for n in names},
        "link": [[f"{c.start_component}.fmu", c.start_variable, f"{c.end_component}.fmu", c.end_variable]
                 for c in system.connections],
        "output": [[f"{name}.fmu", variable, f"{name}.{variable}"] for name, variable in free],
        "start": [[f"{key.split('.', 1)[0]}.fmu", key.split('.', 1)[1], _text(value)]
                  for key, value in system.parameters().items()],
    }


def _text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def build_container(system, step: float, folder: Path, *, sequential: bool = False,
                    order: Sequence[str] | None = None) -> Path:
    """Build the container FMU of ``system`` in ``folder`` with the toolbox; returns its path."""
    try:
        from fmu_manipulation_toolbox.assembly import Assembly
    except ImportError as exc:
        raise InteropError("fmu-manipulation-toolbox is not installed (pip install "
                           "fmu-manipulation-toolbox==2.0)") from exc
    folder = Path(folder)
    interfaces = system.with_interfaces().interfaces
    missing = [c for c in system.component_names if c not in interfaces]
    if missing:
        raise InteropError(f"cannot read the model description of {', '.join(missing)}")
    outputs_of = {name: interface.names("output") for name, interface in interfaces.items()}
    description = container_description(system, step, outputs_of, sequential=sequential, order=order)
    (folder / DESCRIPTION).write_text(json.dumps(description, indent=1))
    try:
        with contextlib.redirect_stdout(None):
            Assembly(DESCRIPTION, fmu_directory=folder).make_fmu()
    except Exception as exc:  # the toolbox raises its own error classes (AssemblyError, ...)
        raise InteropError(f"the toolbox could not build the container of {system.name!r}: {exc}") from exc
    path = folder / CONTAINER
    if not path.is_file():
        raise InteropError(f"the toolbox wrote no container FMU for {system.name!r} into {folder}")
    return path


def run_here(plan: Plan, sequential: bool = False, order: Sequence[str] | None = None) -> np.ndarray:
    """The plan's system as a toolbox container, simulated by FMPy, in the project's layout."""
    system = read_system(plan.ssp)
    with tempfile.TemporaryDirectory(prefix="cosim-toolbox-") as tmp:
        fmu = build_container(system, plan.step, Path(tmp), sequential=sequential, order=order)
        columns = [f"{c}.{v}" for c, v, _ in plan.observed]
        try:
            raw = simulate_fmu(str(fmu), start_time=0.0, stop_time=plan.steps * plan.step, step_size=plan.step,
                               output_interval=plan.step, output=columns, fmi_call_logger=None)
        except Exception as exc:  # FMPy raises plain Exceptions for FMU errors
            raise InteropError(f"the toolbox container of {plan.ssp} failed: {exc}") from exc
    time = np.asarray(raw["time"], dtype=float)
    columns = np.column_stack([np.asarray(raw[f"{c}.{v}"], dtype=float) for c, v, _ in plan.observed])
    return result_of(plan, time, columns, "the toolbox container")

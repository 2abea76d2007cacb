"""The FMUs' Python entry points driven directly, as pythonfmu's and pythonfmu3's native
wrappers call them (no FMI library, no fmpy): instantiate the slave class of an FMU script,
set parameters, initialize, then get, set and step in the master's Gauss-Seidel order.

Used by the tests that run the FMU code with numpy and scipy unimportable and compare its
step results with ``tests/data/fmu_steps.json``. That file holds the step results of the
code as it was when the FMUs still computed with numpy and scipy; ``python
tests/fmu_entry_points.py`` writes it anew (only do that for a deliberate change of the
numbers, and say why in the commit).
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

DATA = Path(__file__).parent / "data" / "fmu_steps.json"

#: FMI version -> the slave scripts of the plant, controller and reference (modules of fmu_src).
SCRIPTS = {
    2: ("fmu_src.auv_plant", "fmu_src.backstepping_controller", "fmu_src.spiral_reference"),
    3: ("fmu_src.auv_plant_fmi3", "fmu_src.backstepping_controller_fmi3", "fmu_src.spiral_reference_fmi3"),
}

#: The value-getting and -setting methods of the bindings, by FMI version.
ACCESSORS = {2: ("get_real", "set_real"), 3: ("get_float64", "set_float64")}

#: The test couplings at scale 1 (auv_model.COUPLINGS), spelled out so this module imports nothing of the project.
COUPLINGS = {"Y_rdot": -20.0, "N_vdot": -20.0, "Z_qdot": 20.0, "M_wdot": 20.0,
             "Y_r": 30.0, "N_v": -40.0, "Z_q": -30.0, "M_w": 40.0}

#: The paper's law: the controller without current estimation and integral action.
PAPER = {"current_estimation": False, "integral_action": False}

#: The cases: name -> (plant parameters and constant inputs, controller parameters, reference
#: parameters). The first two were recorded before the controller's sampling compensation
#: existed and run with it off; "compensated" was recorded when the compensation came; all
#: three run the paper's law, and their numbers have not changed since. "estimating" runs the
#: default controller (current estimation and integral action) in still water, "current" in a
#: constant current the plant is given as inputs (recorded when those came; both recorded anew
#: when the command feed-forward came, the three cases of the paper's law unchanged).
CASES = {
    "canonical": ({"eta0.x": -3.0, "eta0.y": 17.0, "eta0.z": 2.0}, {"compensate_sampling": False, **PAPER}, {}),
    "coupled": (
        {**COUPLINGS, "eta0.x": -3.0, "eta0.y": 17.0, "eta0.z": 2.0, "eta0.psi": 0.3, "nu0.u": 0.5},
        {**COUPLINGS, "saturate_error": True, "command_filtered": True, "saturate_tau": True,
         "compensate_sampling": False, **PAPER},
        {"radius": 15.0, "omega": 0.07},
    ),
    "compensated": ({"eta0.x": -3.0, "eta0.y": 17.0, "eta0.z": 2.0, "eta0.psi": 0.3}, PAPER, {"omega": 0.07}),
    "estimating": ({"eta0.x": -3.0, "eta0.y": 17.0, "eta0.z": 2.0, "eta0.psi": 0.3}, {}, {"omega": 0.07}),
    "current": ({"eta0.x": -3.0, "eta0.y": 17.0, "eta0.z": 2.0, "v_c.x": 0.3, "v_c.y": -0.2, "v_c.z": 0.02,
                 "v_c_dot.y": 0.001}, {"saturate_tau": True}, {}),
}

STEP, STEPS = 0.05, 100


def instance(module_name: str, name: str, parameters: dict):
    """A slave of the script ``module_name`` with ``parameters`` set, in initialization mode."""
    module = importlib.import_module(module_name)
    cls = next(c for c in vars(module).values()
               if isinstance(c, type) and c.__module__ == module.__name__)
    slave = cls(instance_name=name, resources=None)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    for key, value in parameters.items():
        vr = slave._vr[key]
        if isinstance(value, bool):
            slave.set_boolean([vr], [value])
        else:
            setter = getattr(slave, "set_real", None) or slave.set_float64
            setter([vr], [value])
    return slave


def closed_loop(version: int, case: str) -> list[list[float]]:
    """Rows [t, plant outputs, controller outputs, reference outputs] at each communication point."""
    from fmu_src import interface as io

    get_name, set_name = ACCESSORS[version]
    plant_params, controller_params, reference_params = CASES[case]
    plant_module, controller_module, reference_module = SCRIPTS[version]
    plant = instance(plant_module, "plant", plant_params)
    ctrl = instance(controller_module, "controller", controller_params)
    ref = instance(reference_module, "reference", reference_params)
    slaves = (plant, ctrl, ref)
    for s in slaves:
        s.exit_initialization_mode()

    def vrs(slave, names):
        return [slave._vr[n] for n in names]

    plant_out, plant_in = vrs(plant, io.PLANT_OUTPUTS), vrs(plant, io.TAU)
    ctrl_in, ctrl_out = vrs(ctrl, io.CONTROLLER_INPUTS), vrs(ctrl, io.CONTROLLER_OUTPUTS)
    ref_out = vrs(ref, io.REFERENCE_OUTPUTS)
    rows = []
    t = 0.0
    for k in range(STEPS + 1):
        t = k * STEP
        y_plant = getattr(plant, get_name)(plant_out)
        y_ref = getattr(ref, get_name)(ref_out)
        getattr(ctrl, set_name)(ctrl_in, [*y_plant, *y_ref])
        y_ctrl = getattr(ctrl, get_name)(ctrl_out)
        getattr(plant, set_name)(plant_in, list(y_ctrl[:3]))
        rows.append([t, *y_plant, *y_ctrl, *y_ref])
        if k == STEPS:
            break
        for s in slaves:
            if not s.do_step(t, STEP):
                raise RuntimeError(f"{s.modelName}: step at t = {t} s refused")
    return rows


def replay(version: int, case: str, rows: list[list[float]]) -> dict[str, list[list[float]]]:
    """Each FMU alone, fed at every communication point with its inputs as ``rows`` (from
    :func:`closed_loop`) recorded them: model name -> its outputs at each point. Without the
    feedback of the loop, a difference in one FMU's arithmetic shows undamped and unamplified."""
    from fmu_src import interface as io

    get_name, set_name = ACCESSORS[version]
    n_plant, n_ctrl = len(io.PLANT_OUTPUTS), len(io.CONTROLLER_OUTPUTS)
    columns = {  # model -> (slice of its inputs in a row, slice of its outputs in a row)
        "AUVPlant": (slice(1 + n_plant, 1 + n_plant + 3), slice(1, 1 + n_plant)),
        "BacksteppingController": (
            [*range(1, 1 + n_plant), *range(1 + n_plant + n_ctrl, len(rows[0]))],
            slice(1 + n_plant, 1 + n_plant + n_ctrl),
        ),
        "SpiralReference": (None, slice(1 + n_plant + n_ctrl, len(rows[0]))),
    }
    ports = {"AUVPlant": (io.TAU, io.PLANT_OUTPUTS),
             "BacksteppingController": (io.CONTROLLER_INPUTS, io.CONTROLLER_OUTPUTS),
             "SpiralReference": ((), io.REFERENCE_OUTPUTS)}
    out = {}
    for module_name, params in zip(SCRIPTS[version], CASES[case]):
        slave = instance(module_name, "replayed", params)
        slave.exit_initialization_mode()
        inputs, outputs = ports[slave.modelName]
        in_vrs, out_vrs = [slave._vr[n] for n in inputs], [slave._vr[n] for n in outputs]
        in_cols, _ = columns[slave.modelName]
        results = []
        for k, row in enumerate(rows):
            if in_vrs:
                values = row[in_cols] if isinstance(in_cols, slice) else [row[j] for j in in_cols]
                getattr(slave, set_name)(in_vrs, list(values))
            results.append(getattr(slave, get_name)(out_vrs))
            if k < len(rows) - 1 and not slave.do_step(row[0], STEP):
                raise RuntimeError(f"{slave.modelName}: step at t = {row[0]} s refused")
        out[slave.modelName] = results
    return out


def recorded_outputs(rows: list[list[float]]) -> dict[str, list[list[float]]]:
    """Model name -> the outputs of that FMU in the :func:`closed_loop` rows ``rows``."""
    from fmu_src import interface as io

    n_plant, n_ctrl = len(io.PLANT_OUTPUTS), len(io.CONTROLLER_OUTPUTS)
    return {
        "AUVPlant": [r[1:1 + n_plant] for r in rows],
        "BacksteppingController": [r[1 + n_plant:1 + n_plant + n_ctrl] for r in rows],
        "SpiralReference": [r[1 + n_plant + n_ctrl:] for r in rows],
    }


def all_results(version: int = 2) -> dict[str, list[list[float]]]:
    """Case name -> :func:`closed_loop` rows (the FMI 2.0 and 3.0 slaves give the same numbers)."""
    return {case: closed_loop(version, case) for case in CASES}


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    DATA.parent.mkdir(exist_ok=True)
    DATA.write_text(json.dumps(all_results(), indent=0) + "\n")
    print("wrote", DATA)

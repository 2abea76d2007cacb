"""The spiral of one build folder (FMI 2.0 or 3.0) with FMPy alone, in whatever Python runs this
(no project code imported):

    python fmpy_spiral.py FOLDER STEPS

1. each FMU alone through ``fmpy.simulate_fmu`` (the reference; the plant under a constant
   tau) over 10 s, and
2. the three FMUs side by side in one process, co-simulated by a plain Gauss-Seidel loop with
   a step of 0.05 s for STEPS steps (the reference, then the controller, then the plant, whose
   outputs at t_k depend on no input that is connected here),

printed as one JSON object on the last line: the standalone results at 10 s, the closed loop's
plant position and tau at every 20th step, its final error and its error's maximum over the
last half.
"""

import json
import math
import sys
from pathlib import Path

from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

H = 0.05
ETA = ["eta.x", "eta.y", "eta.z", "eta.phi", "eta.theta", "eta.psi"]
NU = ["nu.u", "nu.v", "nu.w", "nu.p", "nu.q", "nu.r"]
NU_R = ["nu_r.u", "nu_r.v", "nu_r.w"]  # the velocity through the water, which the controller reads too
TAU = ["tau.X", "tau.M", "tau.N"]
P_D = [f"p_d{d}.{c}" for d in ("", "_dot", "_ddot") for c in "xyz"]


def standalone(folder):
    reference = simulate_fmu(str(folder / "SpiralReference.fmu"), stop_time=10.0, output_interval=H)
    plant = simulate_fmu(str(folder / "AUVPlant.fmu"), stop_time=10.0, output_interval=H,
                         start_values={"tau.X": 66.2, "tau.N": 1.5})
    return {"reference": [float(reference[n][-1]) for n in P_D], "plant": [float(plant[n][-1]) for n in ETA + NU]}


class Unit:
    def __init__(self, path, name):
        md = read_model_description(str(path))
        self.fmi3 = md.fmiVersion.startswith("3")
        cls = FMU3Slave if self.fmi3 else FMU2Slave
        self.fmu = cls(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                       instanceName=name)
        self.refs = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu.instantiate()

    def initialize(self):
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()

    def get(self, names):
        return (self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal)([self.refs[n] for n in names])

    def set(self, names, values):
        (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)([self.refs[n] for n in names], list(values))

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def closed_loop(folder, steps):
    reference, controller, plant = (Unit(folder / f"{m}.fmu", n) for m, n in (
        ("SpiralReference", "reference"), ("BacksteppingController", "controller"), ("AUVPlant", "plant")))
    for unit in (reference, controller, plant):
        unit.initialize()
    samples, errors = [], []

    def exchange():
        p_d, state = reference.get(P_D), plant.get(ETA + NU + NU_R)
        controller.set(ETA + NU + NU_R + P_D, state + p_d)
        tau = controller.get(TAU)
        plant.set(TAU, tau)
        return p_d, state, tau

    exchange()  # in initialization mode: the same exchange at t_0
    for unit in (reference, controller, plant):
        unit.fmu.exitInitializationMode()
    for k in range(steps + 1):
        p_d, state, tau = exchange()
        errors.append(math.dist(state[:3], p_d[:3]))
        if k % 20 == 0:
            samples.append(state[:3] + tau)
        if k == steps:
            break
        for unit in (reference, controller, plant):
            unit.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
    for unit in (reference, controller, plant):
        unit.free()
    return {"samples": samples, "final_error": errors[-1], "max_error_second_half": max(errors[len(errors) // 2:])}


if __name__ == "__main__":
    folder, steps = Path(sys.argv[1]), int(sys.argv[2])
    print(json.dumps({"python": sys.version.split()[0], **standalone(folder), **closed_loop(folder, steps)}))

"""Run several FMUs side by side in one process with FMPy alone (no project code imported).

    python run_fmus.py PLAN.json

PLAN is a list of {"fmu": path, "start": {name: value}, "outputs": [names]}. Every FMU is
extracted and instantiated in the order given, all are initialized, then stepped in turn
(20 steps of 0.05 s, each FMU after the other), and their outputs are printed as one JSON
list (one {name: value} per FMU, in plan order) on the last line of the output.
"""

import json
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

STEPS, H = 20, 0.05


def main(plan_file):
    with open(plan_file, encoding="utf-8") as f:
        plan = json.load(f)
    units = []
    for k, item in enumerate(plan):
        md = read_model_description(item["fmu"])
        cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
        fmu = cls(guid=md.guid, unzipDirectory=extract(item["fmu"]),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"fmu{k}")
        refs = {v.name: v.valueReference for v in md.modelVariables}
        fmu.instantiate()  # FMPy's default logger prints the FMU's messages
        units.append((fmu, refs, item, cls is FMU3Slave))
    for fmu, refs, item, fmi3 in units:
        if fmi3:
            fmu.enterInitializationMode(startTime=0.0)
        else:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
        for name, value in item.get("start", {}).items():
            (fmu.setFloat64 if fmi3 else fmu.setReal)([refs[name]], [float(value)])
        fmu.exitInitializationMode()
    for k in range(STEPS):
        for fmu, _, _, _ in units:
            fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
    out = []
    for fmu, refs, item, fmi3 in units:
        names = item["outputs"]
        values = (fmu.getFloat64 if fmi3 else fmu.getReal)([refs[n] for n in names])
        out.append(dict(zip(names, values)))
        fmu.terminate()
        fmu.freeInstance()
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])

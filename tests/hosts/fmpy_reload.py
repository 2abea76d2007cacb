"""Simulate one FMU RUNS times with ``fmpy.simulate_fmu`` (which unpacks it into a fresh
folder, loads its library and removes the folder every time) and print as JSON what the
process holds after the first run and after the last: module objects, the layer's loads and
the size of the modules table of the loaded FMU.

    python fmpy_reload.py FMU RUNS
"""

import gc
import json
import sys
import types

import fmpy

fmu, runs = sys.argv[1], int(sys.argv[2])


def snapshot():
    gc.collect()
    loader = sys.__dict__.get("_auv_cosim_fmu_loader_1", {"fmus": {}})
    return {"module_objects": sum(isinstance(o, types.ModuleType) for o in gc.get_objects()),
            "loads": len(loader["fmus"]),
            "fmu_modules": [len(own) for _, own in loader["fmus"].values()]}


seen = []
for i in range(runs):
    result = fmpy.simulate_fmu(fmu, stop_time=0.25, output_interval=0.05)
    if i in (0, runs - 1):
        seen.append(snapshot())
print(json.dumps({"first": seen[0], "last": seen[-1], "rows": len(result)}))

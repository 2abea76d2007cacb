"""Instantiate one FMI 2.0 FMU from two threads at the same moment with FMPy (FMU2Slave) and
step each instance once; print {thread: "ok" or the error} as JSON.

    python fmpy_threads.py UNZIPPED_FMU_DIR
"""

import json
import sys
import threading

from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

folder = sys.argv[1]
description = read_model_description(folder)
barrier = threading.Barrier(2)
results = {}


def work(i):
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=folder,
                    modelIdentifier=description.coSimulation.modelIdentifier, instanceName=f"thread{i}")
    barrier.wait()
    try:
        fmu.instantiate(loggingOn=False)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 0.05)
        fmu.terminate()
        fmu.freeInstance()
        results[i] = "ok"
    except Exception as exc:  # reported, the test names it
        results[i] = repr(exc)


threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
for t in threads:
    t.start()
for t in threads:
    t.join()
print(json.dumps(results))

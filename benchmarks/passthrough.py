"""Trivial pass-through C FMUs (y = u) and chains of them as SSP systems, for the master's
own cost per communication step."""

from __future__ import annotations

import zipfile
from pathlib import Path

from cosim.build.compiler import compile_shared, fmi_headers, fmi_platform

from cosim.engine.system import Component, Connection, System
from cosim.ssp.archive import write_ssp

HERE = Path(__file__).parent
MODEL = "PassThrough"

MODEL_DESCRIPTION = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{MODEL}" guid="{{5e1e7a1c-5e1e-4c1a-9c1a-5e1e7a1c0001}}"
  generationTool="auv-cosim benchmarks" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL}" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2" dependencies="1"/></Outputs>
    <InitialUnknowns><Unknown index="2" dependencies="1"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def build_passthrough(out_dir: Path) -> Path:
    """Compile ``passthrough.c`` into ``out_dir/PassThrough.fmu``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    platform, suffix = fmi_platform()
    lib = compile_shared(MODEL, [HERE / "passthrough.c"], include_dirs=[fmi_headers()])
    fmu = out_dir / f"{MODEL}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", MODEL_DESCRIPTION)
        z.write(lib, f"binaries/{platform}/{MODEL}{suffix}")
    return fmu


def chain_system(fmu: Path, n: int, out: Path) -> Path:
    """An SSP of n pass-through FMUs in a chain b0 -> b1 -> ... (b0's input keeps its start)."""
    components = tuple(Component(f"b{i}", fmu, {}) for i in range(n))
    connections = tuple(Connection(f"b{i}", "y", f"b{i + 1}", "u") for i in range(n - 1))
    return write_ssp(System(f"chain{n}", components, connections, 0.0, None, base_dir=fmu.parent), out)

"""Cost per FMI call of a Python FMU: pythonfmu's binary against the project's native FMI
layer (fmu_src/native/python_bridge.c), measured side by side in one run.

The FMUs are a pass-through Python FMU (``y = u``, pythonfmu's own variable getters and
setters: the Python work per call is small, so the figures are the binary's overhead plus
pythonfmu's Python API) and the project's ``AUVPlant`` (the adapters' batched access; its
step integrates the model, so DoStep is mostly the model's own cost).
C code (``fmi_call_cost.c``) times N calls of fmi2SetReal (one input), fmi2GetReal (three
outputs), fmi2DoStep and the three in turn, in two hosts: a C program (Python started by the
FMU's binary) and this Python process, calling the C code with the GIL held as the project's
compiled master loop does. Each variant runs ``--repeat`` times, alternating, and the medians
are printed with the ratio pythonfmu / layer.

    python benchmarks/fmi_call_cost.py [--calls 200000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import ctypes
import os
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

from lxml import etree
from pythonfmu.builder import FmuBuilder

from cosim.build.python_fmus import build_fmu
from cosim.build.compiler import compile_executable, compile_shared, fmi_headers
from cosim.build.native_layer import install_layer

HERE = Path(__file__).parent

PASS_THROUGH = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class PassThrough3(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y0 = self.y1 = self.y2 = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        for name in ("y0", "y1", "y2"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y0 = self.y1 = self.y2 = self.u
        return True
'''


def _unpack(fmu: Path, dest: Path) -> tuple[Path, Path, str, dict[str, int]]:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(dest)
    root = etree.parse(str(dest / "modelDescription.xml")).getroot()
    identifier = root.find("CoSimulation").get("modelIdentifier")
    refs = {v.get("name"): int(v.get("valueReference")) for v in root.iter("ScalarVariable")}
    return dest / "binaries" / "linux64" / f"{identifier}.so", dest / "resources", root.get("guid"), refs


def _pythonfmu_env() -> dict[str, str]:
    """What pythonfmu's binary needs in a C program: the interpreter preloaded."""
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return env | {"LD_PRELOAD": str(libpython), "PYTHONEXECUTABLE": sys.executable}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    headers = fmi_headers()
    depends = sorted(headers.glob("fmi2*.h"))
    program = compile_executable("fmi_call_cost", [HERE / "fmi_call_cost.c"], include_dirs=[headers],
                                 libraries=["-ldl"], depends=depends)
    in_python = ctypes.PyDLL(str(compile_shared("fmi_call_cost", [HERE / "fmi_call_cost.c"], flags=["-DAS_LIBRARY"],
                                                include_dirs=[headers], libraries=["-ldl"], depends=depends)))
    in_python.measure.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p), ctypes.POINTER(ctypes.c_double)]
    with tempfile.TemporaryDirectory(prefix="fmi_call_cost_") as tmp:
        tmp = Path(tmp)
        script = tmp / "pass_through3.py"
        script.write_text(PASS_THROUGH)
        plain = {"PassThrough3": Path(FmuBuilder.build_FMU(script, dest=tmp / "pythonfmu")),
                 "AUVPlant": build_fmu("AUVPlant", tmp / "pythonfmu", native_layer=False)}
        cases = []
        for name, fmu in plain.items():
            layered = tmp / "layer" / fmu.name
            layered.parent.mkdir(exist_ok=True)
            shutil.copy(fmu, layered)
            if not install_layer(layered):
                raise SystemExit("no C compiler: the native layer cannot be built")
            inputs, outputs = (("u",), ("y0", "y1", "y2")) if name == "PassThrough3" else \
                (("tau.X",), ("eta.x", "eta.y", "eta.z"))
            for variant, path, env in (("pythonfmu", fmu, _pythonfmu_env()), ("layer", layered, None)):
                lib, res, guid, refs = _unpack(path, tmp / "x" / variant / name)
                argv = [str(lib), str(res), guid, str(args.calls), str(refs[inputs[0]]),
                        *(str(refs[o]) for o in outputs)]
                cases.append((name, variant, argv, env))
        times: dict[tuple[str, str, str], list[list[float]]] = {}
        for _ in range(args.repeat):
            for name, variant, argv, env in cases:
                proc = subprocess.run([str(program), *argv], capture_output=True, text=True, env=env, check=False)
                if proc.returncode != 0:
                    raise SystemExit(f"{name} ({variant}) failed with status {proc.returncode}: {proc.stderr[-2000:]}")
                times.setdefault(("C program", name, variant), []).append([float(x) for x in proc.stdout.split()])
                words = [b"measure", *(a.encode() for a in argv)]
                result = (ctypes.c_double * 4)()
                status = in_python.measure(len(words), (ctypes.c_char_p * len(words))(*words), result)
                if status != 0:
                    raise SystemExit(f"{name} ({variant}) failed in Python with status {status}")
                times.setdefault(("Python", name, variant), []).append(list(result))
    print(f"ns per FMI 2.0 call, median of {args.repeat} runs of {args.calls} calls each")
    print(f"{'host':<10} {'FMU':<16} {'binary':<10} {'SetReal':>9} {'GetReal(3)':>11} {'DoStep':>9} {'set+step+get':>13}")
    for host in ("C program", "Python"):
        for name in plain:
            medians = {}
            for variant in ("pythonfmu", "layer"):
                medians[variant] = [statistics.median(run[i] for run in times[host, name, variant]) for i in range(4)]
                print(f"{host:<10} {name:<16} {variant:<10} "
                      + " ".join(f"{m:>{w}.0f}" for m, w in zip(medians[variant], (9, 11, 9, 13))))
            ratio = [p / q for p, q in zip(medians["pythonfmu"], medians["layer"])]
            print(f"{host:<10} {name:<16} {'ratio':<10} " + " ".join(f"{r:>{w}.2f}" for r, w in zip(ratio, (9, 11, 9, 13))))


if __name__ == "__main__":
    main()

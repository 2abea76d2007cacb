"""The model-exchange plant against the co-simulation plant: ``python benchmarks/model_exchange.py
[--window S] [--json FILE]``.

Builds the native plants (FMI 2.0) and the pythonfmu FMUs, records the tau of a spiral
co-simulation (300 s, h = 0.05 s), and over the first ``--window`` seconds of it (default 20)
drives the co-simulation plant ``AUVPlantC`` step by step through ``cosim.engine.fmi`` (its RK4
substep 0.05 s, and 0.0005 s for a fine solution) and integrates ``AUVPlantC_ME`` with FMPy's
CVode (several relative tolerances) and forward Euler (its step is FMPy's output interval),
tau held over each step. Prints, per run, the largest position difference from the fine
solution (m) and the wall time per step of 0.05 s; the loop alone is timed for the
co-simulation plant, the whole ``simulate_fmu`` call for FMPy.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from fmpy import simulate_fmu  # noqa: E402

from cosim.build.native_plant import build_native_plants  # noqa: E402
from cosim.engine.master import Master, RunSettings  # noqa: E402
from cosim.spiral.build import build_project  # noqa: E402
from cosim.spiral.scenario import spiral_system  # noqa: E402
from fmi_helpers import Standalone  # noqa: E402
from fmu_src.interface import ETA, NU, TAU  # noqa: E402

H = 0.05
STATE = ETA + NU


def co_simulate(fmu: Path, tau: np.ndarray, max_substep: float) -> tuple[np.ndarray, float]:
    plant = Standalone(fmu, start_values={"max_substep": max_substep})
    plant.initialize()
    states = [plant.get(STATE)]
    start = time.perf_counter()
    for k, row in enumerate(tau):
        plant.set(dict(zip(TAU, row)))
        plant.step(k * H, H)
        states.append(plant.get(STATE))
    elapsed = time.perf_counter() - start
    plant.free()
    return np.array(states), elapsed / len(tau)


def integrate(fmu: Path, tau: np.ndarray, solver: str, **options) -> tuple[np.ndarray, float]:
    steps = len(tau)
    rows = [row for k in range(steps) for row in ((k * H, *tau[k]), ((k + 1) * H, *tau[k]))]
    signals = np.array(rows, dtype=[("time", float)] + [(name, float) for name in TAU])
    start = time.perf_counter()
    result = simulate_fmu(str(fmu), fmi_type="ModelExchange", solver=solver, stop_time=steps * H, input=signals,
                          output=list(STATE), **options)
    elapsed = time.perf_counter() - start
    at = [np.flatnonzero(np.abs(result["time"] - k * H) < 1e-9)[-1] for k in range(steps + 1)]
    return np.column_stack([result[name] for name in STATE])[at], elapsed / steps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=20.0, help="seconds of the recorded tau (default 20)")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix="auv_me_bench_"))
    plants = build_native_plants(root / "native", fmi_version=2)
    build_project(root / "fmus", native=False)
    run = Master(spiral_system(root / "fmus"), RunSettings(step=H, stop_time=300.0)).run()
    tau = np.column_stack([run.result[f"controller.tau.{c}"] for c in "XMN"])[:round(args.window / H)]
    fine, _ = co_simulate(plants["AUVPlantC"], tau, 0.0005)
    figures = {}

    def report(label, states, per_step):
        error = float(np.abs(states[:, :3] - fine[:, :3]).max())
        figures[label] = {"position_error_m": error, "seconds_per_step": per_step}
        print(f"{label:38s} {error:10.3g} m {per_step * 1e6:10.1f} us/step")

    report("co-simulation, RK4 substep 0.05 s", *co_simulate(plants["AUVPlantC"], tau, 0.05))
    for rtol in (1e-5, 1e-8, 1e-10, 1e-12):
        report(f"model exchange, CVode rtol {rtol:g}",
               *integrate(plants["AUVPlantC_ME"], tau, "CVode", relative_tolerance=rtol, output_interval=H))
    for dt in (1e-3, 1e-4):
        report(f"model exchange, Euler {dt:g} s",
               *integrate(plants["AUVPlantC_ME"], tau, "Euler", output_interval=dt, step_size=dt))
    if args.json:
        args.json.write_text(json.dumps({"window_s": args.window, "runs": figures}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

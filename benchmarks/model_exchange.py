"""The plants as model exchange against their co-simulation: ``python benchmarks/model_exchange.py
[--window S] [--json FILE]``.

Builds the FMUs (FMI 2.0: the pythonfmu FMUs and the native plant, both plants offering both
interfaces). Two parts:

* The master (``--interface plant=me``): the spiral (300 s, h = 0.05 s) with each plant as
  co-simulation, and as model exchange integrated by the master with RK4 (substeps of 0.05 s and
  0.01 s) and scipy's RK45 (relative tolerance 1e-6 and 1e-8). Prints per run the final tracking
  error, the largest position difference from the same plant's co-simulation (m) and the loop's
  wall time per communication step (the whole system: reference, controller and plant).
* FMPy's own solvers on the native plant: over the first ``--window`` seconds (default 20) of
  the spiral's recorded tau, held over each step, the plant as co-simulation step by step
  through ``cosim.engine.fmi`` (RK4 substep 0.05 s, and 0.0005 s for a fine solution) and as
  model exchange under FMPy's CVode (several relative tolerances) and forward Euler (its step is
  FMPy's output interval). Prints per run the largest position difference from the fine solution
  and the wall time per step of 0.05 s (the whole ``simulate_fmu`` call for FMPy).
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

from cosim.build.native_plant import build_native_plant  # noqa: E402
from cosim.engine.master import Master, RunSettings  # noqa: E402
from cosim.engine.model_exchange import RK45, Integration  # noqa: E402
from cosim.spiral.summary import error_norm  # noqa: E402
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
    native = build_native_plant(root / "native", fmi_version=2)
    build_project(root / "fmus", native=False)
    spiral = spiral_system(root / "fmus")
    figures = {"master": {}, "fmpy": {}}
    print("the spiral through the master (300 s, h = 0.05 s)")
    for plant, system in (("AUVPlant", spiral), ("AUVPlantC", spiral.replace_component("plant", native))):
        cs = Master(system, RunSettings(step=H, stop_time=300.0)).run()
        cs_positions = np.column_stack([cs.result[f"plant.eta.{c}"] for c in "xyz"])
        runs = [("co-simulation", {}), *((f"model exchange, RK4 substep {dt:g} s",
                                         {"interfaces": {"plant": "me"}, "integration": Integration(substep=dt)})
                                        for dt in (0.05, 0.01)),
                *((f"model exchange, RK45 rtol {tol:g}",
                   {"interfaces": {"plant": "me"}, "integration": Integration(solver=RK45, tolerance=tol)})
                  for tol in (1e-6, 1e-8))]
        for label, settings in runs:
            run = cs if not settings else Master(system, RunSettings(step=H, stop_time=300.0, **settings)).run()
            positions = np.column_stack([run.result[f"plant.eta.{c}"] for c in "xyz"])
            difference = float(np.abs(positions - cs_positions).max())
            final, per_step = float(error_norm(run.result)[-1]), run.wall_time_s / run.steps
            figures["master"][f"{plant}, {label}"] = {"final_error_m": final, "difference_from_cs_m": difference,
                                                      "seconds_per_step": per_step, "loop": run.loop}
            print(f"  {plant:9s} {label:34s} final {final:.5g} m, from CS {difference:9.3g} m, "
                  f"{per_step * 1e6:8.1f} us/step ({run.loop})")
    tau = np.column_stack([cs.result[f"controller.tau.{c}"] for c in "XMN"])[:round(args.window / H)]
    fine, _ = co_simulate(native, tau, 0.0005)
    print(f"the native plant under the spiral's tau, first {args.window:g} s, against a fine solution")

    def report(label, states, per_step):
        error = float(np.abs(states[:, :3] - fine[:, :3]).max())
        figures["fmpy"][label] = {"position_error_m": error, "seconds_per_step": per_step}
        print(f"  {label:38s} {error:10.3g} m {per_step * 1e6:10.1f} us/step")

    report("co-simulation, RK4 substep 0.05 s", *co_simulate(native, tau, 0.05))
    for rtol in (1e-5, 1e-8, 1e-10, 1e-12):
        report(f"model exchange, CVode rtol {rtol:g}",
               *integrate(native, tau, "CVode", relative_tolerance=rtol, output_interval=H))
    for dt in (1e-3, 1e-4):
        report(f"model exchange, Euler {dt:g} s", *integrate(native, tau, "Euler", output_interval=dt, step_size=dt))
    if args.json:
        args.json.write_text(json.dumps({"window_s": args.window, **figures}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

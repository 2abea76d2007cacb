"""The table of the ocean-current and model-error cases: ``python benchmarks/current_and_model_error.py``.

Every case of :data:`CASES` runs with both controller settings (the default controller, which
estimates the current and integrates the velocity errors, and the paper's law), through the
project's FMUs with the Gauss-Seidel and the Jacobi master, and as the continuous-time loop
(``auv-cosim reference``, the yardstick); one case also in libcosim and ecos from the same SSP
file. The figure of every run is the max position error after 100 s of a 300-s run at
h = 0.05 s. The 50 drawn vehicles are the Monte Carlo study's (``auv-cosim study montecarlo``,
printed at the end with the commands that reproduce them).

Options: ``--workers N`` (default 2) processes, ``--only NAME[,NAME]`` some cases, ``--no-reference``
without the continuous-time loop, ``--no-tools`` without libcosim and ecos, ``--json FILE``
where the figures go (default: beside this script). The errors do not depend on the machine's
load; the run takes about 15 minutes on two idle cores.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from multiprocessing import Pool
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

STEP, STOP, AFTER = 0.05, 300.0, 100.0
SETTINGS = {
    "default": {"controller.current_estimation": True, "controller.integral_action": True},
    "paper": {"controller.current_estimation": False, "controller.integral_action": False},
}
DIRECTIONS = {"N": 0.0, "E": math.pi / 2, "S": math.pi, "W": 3 * math.pi / 2}


def _current(speed: float, direction: float, **more) -> dict:
    return {"current.speed": speed, "current.direction": direction, **{f"current.{k}": v for k, v in more.items()}}


def _couplings(scale: float) -> dict:
    from auv_model import COUPLINGS

    return {f"plant.{name}": value * scale for name, value in COUPLINGS.items()}


def _damping_draws(count: int, seed: int) -> list[dict]:
    """Every damping coefficient of the plant times a seeded uniform factor in [0.7, 1.3]."""
    import numpy as np

    from auv_model import CANONICAL

    names = ("X_u", "Y_v", "Z_w", "M_q", "N_r", "X_uu", "Y_vv", "Z_ww", "M_qq", "N_rr")
    factors = np.random.default_rng(seed).uniform(0.7, 1.3, size=(count, len(names)))
    return [{f"plant.{n}": getattr(CANONICAL, n) * float(f) for n, f in zip(names, row)} for row in factors]


#: The other spirals of the tests (reference parameters and the plant's start pose).
SPIRALS = {
    "R = 10 m, 0.1 rad/s": {"reference.radius": 10.0, "reference.omega": 0.1, "reference.climb_rate": 0.05},
    "R = 40 m, 0.02 rad/s, climbing": {"reference.radius": 40.0, "reference.omega": 0.02, "reference.climb_rate": -0.2,
                                       "plant.eta0.x": 5.0, "plant.eta0.y": 35.0, "plant.eta0.z": -3.0,
                                       "plant.eta0.psi": 1.0},
    "R = 5 m, 0.15 rad/s, steep": {"reference.radius": 5.0, "reference.omega": 0.15, "reference.climb_rate": 0.3,
                                   "plant.eta0.x": 0.0, "plant.eta0.y": 0.0, "plant.eta0.z": 0.0,
                                   "plant.eta0.psi": -2.0},
}


def cases() -> dict[str, dict]:
    """Case name -> its bindings on top of the spiral system's (``component.variable``)."""
    out: dict[str, dict] = {"still water": {}}
    for d, a in DIRECTIONS.items():
        out[f"0.5 m/s toward {d}"] = _current(0.5, a)
    out["0.3 m/s toward NE, 0.05 m/s down"] = _current(0.3, math.pi / 4, vertical=0.05)
    for name, spiral in SPIRALS.items():
        for d, a in DIRECTIONS.items():
            out[f"{name}, 0.5 m/s toward {d}"] = {**spiral, **_current(0.5, a)}
    out["0.3 m/s turning once in 600 s"] = _current(0.3, 0.0, rotation_period=600.0)
    for seed in range(20):
        out[f"Gauss-Markov 0.3 +- 0.1 m/s, T = 300 s, seed {seed}"] = _current(
            0.3, 0.0, speed_sigma=0.1, time_constant=300.0, seed=seed)
    for scale in (1.0, 3.0):
        out[f"couplings x{scale:g}, still water"] = _couplings(scale)
        out[f"couplings x{scale:g}, 0.5 m/s toward N"] = {**_couplings(scale), **_current(0.5, 0.0)}
    out["plant.X_u = -63.45"] = {"plant.X_u": -63.45}
    for k, draw in enumerate(_damping_draws(5, seed=1)):
        out[f"damping +-30 % draw {k}, 0.5 m/s toward N"] = {**draw, **_current(0.5, 0.0)}
    out["saturate_tau, 10 m behind"] = {"controller.saturate_tau": True, "plant.eta0.x": -10.0, "plant.eta0.y": 20.0,
                                        "plant.eta0.z": 0.0}
    return out


#: The case that libcosim and ecos run too.
TOOL_CASE = "0.5 m/s toward E"


def _max_after(time_s, error) -> float:
    return float(error[time_s >= AFTER - 1e-9].max())


def run_one(job: tuple) -> tuple:
    """(case, setting, algorithm, max |e| after 100 s or None, error text or None)."""
    case, setting, algorithm, ssp, bindings = job
    from cosim.spiral.summary import error_norm

    values = {**bindings, **SETTINGS[setting]}
    try:
        if algorithm == "reference":
            from cosim.runs import continuous

            result, error, _ = continuous(values, stop_time=STOP, step=STEP)
            if error is not None:
                return case, setting, algorithm, None, error
        elif algorithm in ("libcosim", "ecos"):
            from cosim.interop.runners import run_ecos, run_libcosim
            from cosim.ssp.archive import read_system, write_ssp

            with tempfile.TemporaryDirectory() as tmp:
                path = write_ssp(read_system(ssp).with_parameters(values), Path(tmp) / "case.ssp")
                record = ("plant.eta.x", "plant.eta.y", "plant.eta.z", "reference.p_d.x", "reference.p_d.y",
                          "reference.p_d.z")
                result = (run_libcosim if algorithm == "libcosim" else run_ecos)(path, STEP, STOP, record)
        else:
            from cosim.engine.master import Master, RunSettings
            from cosim.ssp.archive import read_system

            run = Master(read_system(ssp).with_parameters(values),
                         RunSettings(step=STEP, stop_time=STOP, algorithm=algorithm)).run()
            result = run.result
        return case, setting, algorithm, _max_after(result["time"], error_norm(result)), None
    except Exception as exc:  # a failed run is a cell of the table, not the end of it
        return case, setting, algorithm, None, f"{type(exc).__name__}: {exc}"


def _length(value) -> str:
    if value is None:
        return "failed"
    for unit, scale in (("m", 1.0), ("mm", 1e-3)):
        if value >= scale:
            return f"{value / scale:.3g} {unit}"
    return f"{value / 1e-6:.3g} um"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--only", default=None, help="comma-separated case names (default: every case)")
    p.add_argument("--no-reference", action="store_true")
    p.add_argument("--no-tools", action="store_true")
    p.add_argument("--json", type=Path, default=HERE / "current_and_model_error.json")
    args = p.parse_args(argv)

    from cosim.spiral.build import build_project

    table = cases()
    if args.only:
        wanted = [n.strip() for n in args.only.split(",")]
        unknown = [n for n in wanted if n not in table]
        if unknown:
            raise SystemExit(f"unknown case(s) {unknown}; cases: {list(table)}")
        table = {n: table[n] for n in wanted}
    algorithms = ["gauss-seidel", "jacobi"] + ([] if args.no_reference else ["reference"])
    with tempfile.TemporaryDirectory(prefix="auv-cosim-table-") as tmp:
        ssp = build_project(Path(tmp) / "fmus", native=False).ssp
        jobs = [(case, s, a, ssp, b) for case, b in table.items() for s in SETTINGS for a in algorithms]
        if not args.no_tools and TOOL_CASE in table:
            jobs += [(TOOL_CASE, s, tool, ssp, table[TOOL_CASE]) for s in SETTINGS for tool in ("libcosim", "ecos")]
        started = time.perf_counter()
        with Pool(args.workers) as pool:
            results = pool.map(run_one, jobs, chunksize=1)
    figures: dict = {}
    for case, setting, algorithm, value, error in results:
        figures.setdefault(case, {})[f"{setting} {algorithm}"] = {"max_error_after_100s_m": value, "error": error}
    columns = [f"{s} {a}" for s in SETTINGS for a in algorithms]
    print(f"max |e| for t >= {AFTER:g} s, h = {STEP:g} s, {STOP:g} s ({len(jobs)} runs in "
          f"{time.perf_counter() - started:.0f} s on {args.workers} workers)\n")
    print("| case | " + " | ".join(columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for case, row in figures.items():
        print(f"| {case} | " + " | ".join(_length(row.get(c, {}).get("max_error_after_100s_m")) for c in columns) + " |")
    for case, row in figures.items():
        for column, cell in row.items():
            if column.split()[1] in ("libcosim", "ecos"):
                print(f"{case}, {column}: {_length(cell['max_error_after_100s_m'])}")
            if cell["error"]:
                print(f"{case}, {column}: failed: {cell['error'].splitlines()[0]}")
    args.json.write_text(json.dumps(figures, indent=1))
    print(f"\nfigures written to {args.json}")
    print("\nThe 50 drawn vehicles (damping +-30 %, added masses +-20 %), both controller settings side by side:")
    for hull in ("symmetric", "independent"):
        print(f"  auv-cosim study montecarlo --samples 50 --position-spread 0 --heading-spread 0 --parameter-spread 0 "
              f"--damping-spread 0.3 --added-mass-spread 0.2 --hull {hull} --out montecarlo-{hull}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

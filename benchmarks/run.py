"""Benchmarks of the co-simulation: ``python benchmarks/run.py [--quick] [--json FILE]``.

Every figure is the median of several runs, each in a fresh process, of the stepping loop
alone (loading and initialization excluded); comparisons are ratios of figures measured in
the same invocation. Sections:

1. The spiral (300 s, h = 0.05 s) through the project's master with the spiral's pythonfmu FMUs,
   with the controller's sampling compensation on (the default) and off, against the direct
   loop over the same pure objects (no FMI: the limit for this Python code; without and with
   compensation), against libcosim and ecos running the same ``spiral.ssp``, and with the
   native C plant in place of the Python one.
2. The master's own cost per communication step on chains of 2, 4 and 16 trivial C
   pass-through FMUs (built here), against libcosim and ecos on the same SSP files.
3. How cost grows: loop time against stop time (expected linear) and against the number of
   FMU instances, and peak memory of a 10^6-step run with results streamed to disk against
   one kept in memory.
4. Sweeps: the whole ``auv-cosim sweep`` command for 48 spiral cases on two worker processes
   against the loop bound of two single runs side by side, and 400 cases of 1 s (section 2 of
   ``benchmarks/sweeps.py``; 3 rounds, 1 with --quick).
5. The controller's settings: the spiral through the project's master with the current
   estimator on and off and the integral action on and off (the four combinations; both off is
   the paper's law), in still water and in 0.5 m/s of current, each as a ratio to the paper's
   law in the same water.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

TOOLS = ("libcosim", "ecos")


def measure(kind: str, ssp: Path, step: float, stop: float, repeats: int, *extra: str) -> dict | None:
    """Run the worker in a fresh process; None (with the reason printed) if the tool is unavailable."""
    cmd = [sys.executable, str(HERE / "workers.py"), kind, str(ssp), repr(step), repr(stop), str(repeats), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tempfile.gettempdir(), timeout=3600)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        reason = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        print(f"  {kind}: not measured ({reason})", file=sys.stderr)
        return None
    data = json.loads(lines[-1])
    data["median_s"] = statistics.median(data["loop_s"])
    data["per_step_us"] = data["median_s"] / max(data["steps"], 1) * 1e6
    return data


def ratio(a: dict | None, b: dict | None) -> float | None:
    return None if a is None or b is None else a["median_s"] / b["median_s"]


def fmt(x: float | None, spec: str = ".3f") -> str:
    return "n/a" if x is None else format(x, spec)


def spiral_section(fmus: Path, repeats: int, stop: float) -> dict:
    ssp, native_ssp = fmus / "spiral.ssp", fmus / "spiral_native.ssp"
    rows = {
        "master (pythonfmu FMUs)": measure("master", ssp, 0.05, stop, repeats),
        "master, compensation off": measure("master", ssp, 0.05, stop, repeats, "--uncompensated"),
        "direct loop, no FMI (limit)": measure("direct", ssp, 0.05, stop, repeats),
        "direct loop, compensated": measure("direct-compensated", ssp, 0.05, stop, repeats),
        "libcosim": measure("libcosim", ssp, 0.05, stop, repeats),
        "ecos": measure("ecos", ssp, 0.05, stop, repeats),
        "master, native C plant": measure("master", native_ssp, 0.05, stop, repeats) if native_ssp.exists() else None,
    }
    base = rows["direct loop, no FMI (limit)"]
    print(f"\n1. Spiral, {stop:g} s at h = 0.05 s: loop wall time, median of {repeats}")
    print(f"   {'run':<30} {'loop s':>8} {'us/step':>8} {'x direct':>9}")
    for name, data in rows.items():
        print(f"   {name:<30} {fmt(data and data['median_s']):>8} {fmt(data and data['per_step_us'], '.1f'):>8} "
              f"{fmt(ratio(data, base), '.2f'):>9}")
    on_off = ratio(rows["master (pythonfmu FMUs)"], rows["master, compensation off"])
    direct_on_off = ratio(rows["direct loop, compensated"], base)
    print(f"   sampling compensation (controller.compensate_sampling, docs/sampling.md): master on / off "
          f"{fmt(on_off, '.2f')}, direct loop on / off {fmt(direct_on_off, '.2f')}")
    return {name: data for name, data in rows.items()}


#: The controller settings of section 5: (label, current_estimation, integral_action).
CONTROLLER_SETTINGS = (
    ("paper's law (both off)", False, False),
    ("estimator on", True, False),
    ("integral action on", False, True),
    ("both on (the default)", True, True),
)
#: The current of section 5's second column: 0.5 m/s toward the east.
IN_CURRENT = ("current.speed=0.5", "current.direction=1.5707963267948966")


def controller_section(fmus: Path, repeats: int, stop: float) -> dict:
    ssp = fmus / "spiral.ssp"
    rows: dict = {}
    for label, estimation, integral in CONTROLLER_SETTINGS:
        switches = ("--param", f"controller.current_estimation={str(estimation).lower()}",
                    "--param", f"controller.integral_action={str(integral).lower()}")
        rows[label] = {
            "still water": measure("master", ssp, 0.05, stop, repeats, *switches),
            "0.5 m/s current": measure("master", ssp, 0.05, stop, repeats, *switches,
                                       *(a for binding in IN_CURRENT for a in ("--param", binding))),
        }
    paper = rows[CONTROLLER_SETTINGS[0][0]]
    print(f"\n5. Controller settings, spiral {stop:g} s at h = 0.05 s through the master: loop wall time, "
          f"median of {repeats}; ratio to the paper's law in the same water")
    print(f"   {'controller':<26} {'still us/step':>13} {'ratio':>6} {'current us/step':>15} {'ratio':>6}")
    for label, data in rows.items():
        still, moving = data["still water"], data["0.5 m/s current"]
        print(f"   {label:<26} {fmt(still and still['per_step_us'], '.1f'):>13} "
              f"{fmt(ratio(still, paper['still water']), '.3f'):>6} {fmt(moving and moving['per_step_us'], '.1f'):>15} "
              f"{fmt(ratio(moving, paper['0.5 m/s current']), '.3f'):>6}")
    return rows


def overhead_section(work: Path, repeats: int, steps: int) -> dict:
    from passthrough import build_passthrough, chain_system

    fmu = build_passthrough(work / "passthrough")
    out: dict = {}
    print(f"\n2. Master cost per communication step, chains of trivial C pass-through FMUs ({steps} steps)")
    print(f"   {'FMUs':>5} {'master us':>10} {'libcosim us':>12} {'ecos us':>9} {'/libcosim':>10} {'/ecos':>7}")
    for n in (2, 4, 16):
        ssp = chain_system(fmu, n, work / f"chain{n}.ssp")
        row = {kind: measure(kind, ssp, 0.01, steps * 0.01, repeats) for kind in ("master", *TOOLS)}
        out[n] = row
        m, lc, ec = row["master"], row["libcosim"], row["ecos"]
        print(f"   {n:>5} {fmt(m and m['per_step_us'], '.2f'):>10} {fmt(lc and lc['per_step_us'], '.2f'):>12} "
              f"{fmt(ec and ec['per_step_us'], '.2f'):>9} {fmt(ratio(m, lc), '.2f'):>10} {fmt(ratio(m, ec), '.2f'):>7}")
    return out


def scaling_section(fmus: Path, work: Path, repeats: int, quick: bool) -> dict:
    from passthrough import build_passthrough, chain_system

    out: dict = {"stop_time": {}, "instances": {}, "memory": {}}
    ssp = fmus / "spiral.ssp"
    stops = (50.0, 100.0, 200.0) if quick else (75.0, 150.0, 300.0, 600.0)
    print("\n3. How cost grows")
    print("   spiral loop time against stop time (h = 0.05 s):")
    for stop in stops:
        data = measure("master", ssp, 0.05, stop, repeats)
        out["stop_time"][stop] = data
        print(f"     {stop:>6g} s: {fmt(data and data['median_s'])} s, {fmt(data and data['per_step_us'], '.1f')} us/step")
    fmu = build_passthrough(work / "passthrough")
    print("   pass-through chain, cost per step against the number of instances (10^4 steps):")
    for n in (1, 2, 4, 8, 16, 32):
        data = measure("master", chain_system(fmu, n, work / f"chain{n}.ssp"), 0.01, 100.0, repeats)
        out["instances"][n] = data
        per = data and data["per_step_us"]
        print(f"     {n:>3} FMUs: {fmt(per, '.2f')} us/step, {fmt(per and per / n, '.2f')} us per FMU and step")
    steps = 100_000 if quick else 1_000_000
    ssp16 = chain_system(fmu, 16, work / "chain16.ssp")
    stream = work / "stream.csv"
    mem_stream = measure("master", ssp16, 0.001, steps * 0.001, 1, "--stream", str(stream))
    mem_keep = measure("master", ssp16, 0.001, steps * 0.001, 1)
    out["memory"] = {"steps": steps, "streamed": mem_stream, "in_memory": mem_keep}
    print(f"   peak memory of a {steps}-step run of 16 pass-through FMUs, 17 columns (whole process):")
    print(f"     streamed to disk: {fmt(mem_stream and mem_stream['max_rss_kb'] / 1024, '.0f')} MB;"
          f" kept in memory: {fmt(mem_keep and mem_keep['max_rss_kb'] / 1024, '.0f')} MB")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats and shorter runs")
    p.add_argument("--json", type=Path, default=HERE / "results.json", help="where to write the figures")
    p.add_argument("--sections", default="1,2,3,4,5", help="comma-separated sections to run")
    args = p.parse_args(argv)
    repeats = 3 if args.quick else 7
    sections = {int(s) for s in args.sections.split(",")}

    from cosim.spiral.build import build_project
    from cosim.spiral.scenario import spiral_system
    from cosim.ssp.archive import write_ssp

    results: dict = {"repeats": repeats}
    with tempfile.TemporaryDirectory(prefix="auv-cosim-bench-") as tmp:
        work = Path(tmp)
        fmus = work / "fmus"
        report = build_project(fmus, native=True)
        if report.native is not None:
            write_ssp(spiral_system(fmus).replace_component("plant", report.native), fmus / "spiral_native.ssp")
        if 1 in sections:
            results["spiral"] = spiral_section(fmus, repeats, 300.0)
        if 2 in sections:
            results["overhead"] = overhead_section(work, repeats, 2_000 if args.quick else 10_000)
        if 3 in sections:
            results["scaling"] = scaling_section(fmus, work, repeats, args.quick)
        if 4 in sections:
            from sweeps import throughput_section

            results["sweeps"] = throughput_section(fmus / "spiral.ssp", work, 1 if args.quick else 3, number=4)
        if 5 in sections:
            results["controller"] = controller_section(fmus, repeats, 300.0)
    args.json.write_text(json.dumps(results, indent=1, default=str))
    print(f"\nfigures written to {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

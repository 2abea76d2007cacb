"""Cost per communication step of the WaypointReference FMU against SpiralReference, side by side.

Both FMUs (FMI 2.0, as ``auv-cosim build`` makes them) are instantiated with FMPy and stepped
at ``--step`` over the mission's duration (default: the survey of docs/missions.md, 580 s); a
step is what the master does with a reference each communication point: read every output
(fmi2GetReal), then fmi2DoStep. The two FMUs are stepped alternately, step by step, so that a
change of machine load hits both alike; each is timed with ``perf_counter_ns``. Per repeat the
median per step is taken over the whole mission, over the steps on the straight legs and over
the steps in the turns (from WaypointReference's ``mission.segment`` output); the figures
printed are the medians over the repeats, with the ratio WaypointReference / SpiralReference.

    python benchmarks/waypoint_reference.py [--waypoints mission.csv] [--step 0.05] [--repeat 5]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from controller.mission import format_waypoints, read_waypoints, trajectory_from_parameters
from cosim.build.python_fmus import build_fmu

#: mission.segment's codes, as the FMU outputs them.
KINDS = {0.0: "legs", 1.0: "turns"}


class Stepper:
    """One FMU, initialized, whose :meth:`step` reads every output and does one step."""

    def __init__(self, fmu: Path, start: dict[str, str] | None = None) -> None:
        md = read_model_description(str(fmu))
        self.unzipped = extract(str(fmu))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=md.modelName)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        refs = {v.name: v.valueReference for v in md.modelVariables}
        for name, value in (start or {}).items():
            self.fmu.setString([refs[name]], [value])
        self.fmu.exitInitializationMode()
        self.outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
        self.names = [v.name for v in md.modelVariables if v.causality == "output"]

    def step(self, t: float, h: float) -> tuple[int, list[float]]:
        """(ns taken, the outputs read) for one communication step at t."""
        started = time.perf_counter_ns()
        values = self.fmu.getReal(self.outputs)
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        return time.perf_counter_ns() - started, values

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipped, ignore_errors=True)


def measure(spiral: Path, mission: Path, table: str, steps: int, h: float) -> dict[str, dict[str, float]]:
    """One repeat: the median ns per step of each FMU, overall and per kind of segment."""
    a, b = Stepper(spiral), Stepper(mission, {"waypoints": table})
    segment_index = b.names.index("mission.segment")
    times: dict[str, dict[str, list[int]]] = {name: {"all": [], "legs": [], "turns": []} for name in ("spiral", "mission")}
    try:
        for k in range(steps):
            t = k * h
            ns_a, _ = a.step(t, h)
            ns_b, values = b.step(t, h)
            kind = KINDS.get(values[segment_index])
            for name, ns in (("spiral", ns_a), ("mission", ns_b)):
                times[name]["all"].append(ns)
                if kind:
                    times[name][kind].append(ns)
    finally:
        a.close()
        b.close()
    return {name: {part: statistics.median(v) for part, v in parts.items() if v} for name, parts in times.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--waypoints", type=Path, default=None,
                   help="the mission (default: the WaypointReference FMU's default table, the survey)")
    p.add_argument("--step", type=float, default=0.05, help="communication step in s (default 0.05)")
    p.add_argument("--repeat", type=int, default=5, help="repeats (default 5)")
    args = p.parse_args(argv)
    values = {} if args.waypoints is None else {"waypoints": format_waypoints(read_waypoints(args.waypoints))}
    trajectory = trajectory_from_parameters(values)
    table = values.get("waypoints") or format_waypoints(trajectory.waypoints)
    steps = int(trajectory.end_time / args.step)
    with tempfile.TemporaryDirectory(prefix="auv_cosim_bench_") as folder:
        spiral = build_fmu("SpiralReference", Path(folder))
        mission = build_fmu("WaypointReference", Path(folder))
        runs = [measure(spiral, mission, table, steps, args.step) for _ in range(args.repeat)]
    print(f"{steps} steps of {args.step:g} s ({trajectory.end_time:.1f} s of the mission), {args.repeat} repeats, "
          f"FMUs stepped alternately; median microseconds per step (getReal of every output + doStep)")
    print(f"{'part':<8} {'SpiralReference':>16} {'WaypointReference':>18} {'ratio':>7}")
    for part in ("all", "legs", "turns"):
        a = statistics.median(r["spiral"][part] for r in runs) / 1e3
        b = statistics.median(r["mission"][part] for r in runs) / 1e3
        print(f"{part:<8} {a:>16.2f} {b:>18.2f} {b / a:>7.3f}")
    print("(timings on a loaded machine are provisional: run it on an idle one for figures to quote)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

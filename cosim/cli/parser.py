"""The ``auv-cosim`` command line's grammar: every command, its options and their defaults.

The defaults of step and stop time are the scenario's (:mod:`cosim.spiral.scenario`); the
commands themselves are in :mod:`cosim.cli.commands` and :mod:`cosim.cli.sweep`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from controller.mission import MissionSettings

from cosim.engine.model_exchange import SOLVERS, Integration, integration_problem
from cosim.engine.params import split_assignments
from cosim.errors import CosimError
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME
from cosim.studies.controllers import DEFAULT_CONTROLLERS, SETTINGS
from cosim.studies.current import DEFAULT_DIRECTIONS_DEG, DEFAULT_SPEEDS, GaussMarkov
from cosim.version import package_version


class _Version(argparse.Action):
    """``--version``: the installed version, looked up only when asked for."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {package_version()}")
        parser.exit()


def parser() -> argparse.ArgumentParser:
    """The ``auv-cosim`` parser: every command and its options."""
    p = argparse.ArgumentParser(
        prog="auv-cosim",
        description="Co-simulation of 3-D trajectory tracking for an underactuated AUV "
                    "(FMI 2.0 and 3.0 co-simulation, SSP 1.0).",
    )
    p.add_argument("--version", action=_Version, nargs=0, help="show the version and exit")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("build", help="build the FMUs and spiral.ssp")
    b.add_argument("--out", type=Path, default=Path("fmus"), help="output folder (default: ./fmus)")
    b.add_argument("--no-native", action="store_true", help="skip the native C plant AUVPlantC.fmu")
    b.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="build with another parameter default, e.g. plant.m=250 (repeatable)")
    b.add_argument("--fmi", choices=("2", "3"), default="2",
                   help="3: also build the FMUs as FMI 3.0 (pythonfmu3) with their spiral.ssp into "
                        "OUT/fmi3 (the FMI 2.0 FMUs are always built)")
    b.add_argument("--cross-check", action="store_true",
                   help="add the FMI cross-check folders OUT/cross-check/<ModelName>/ of the four "
                        "pythonfmu FMUs AUVPlant, BacksteppingController, SpiralReference and OceanCurrent (not "
                        "AUVPlantC.fmu), and OUT/fmi3/cross-check/ with --fmi 3")

    r = sub.add_parser("run", help="co-simulate a system (default: the spiral scenario)")
    r.add_argument("--system", type=Path, help="an .ssp archive or .ssd file (default: the built spiral.ssp)")
    _add_waypoints(r, "fly a waypoint mission: the reference becomes the WaypointReference FMU with this "
                      "table, the vehicle starts at rest 3 m to port of the first waypoint")
    r.add_argument("--step", type=float, default=None,
                   help=f"communication step h in s (default: the system's, or {DEFAULT_STEP:g})")
    r.add_argument("--stop-time", type=float, default=None,
                   help=f"stop time in s (default: the mission's duration with --waypoints, else the "
                        f"system's, or {DEFAULT_STOP_TIME:g})")
    r.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    _common(r)
    r.add_argument("--replace", action="append", default=[], metavar="COMP=FILE.fmu",
                   help="use another FMU with the same interface for a component")
    add_interface_options(r)

    f = sub.add_parser("reference", help="the spiral scenario (or a mission) as a continuous-time closed loop (no FMUs)")
    _add_waypoints(f, "fly this waypoint mission, as run --waypoints does")
    add_step(f, "output interval in s")
    add_stop_time(f, mission=True)
    _common(f)

    v = sub.add_parser("validate", help="check FMUs, SSP files and cross-check folders and print every problem")
    v.add_argument("files", nargs="+", type=Path, metavar="FILE",
                   help="an .fmu, an .ssp/.ssd, or a cross-check folder <ModelName>/ (simulated with FMPy)")
    _add_sweep_and_study(sub)
    _add_mission(sub)
    return p


def _add_waypoints(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--waypoints", type=Path, metavar="FILE.csv",
                   help=f"{what} (CSV, columns x,y,z[,speed]: NED m, m/s; docs/missions.md)")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a parameter, e.g. plant.m=200 or controller.K.x=0.3 (repeatable)")
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: ./results)")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG figures")
    p.add_argument("--no-progress", action="store_true",
                   help="do not show the time reached on a terminal (shown for a run that takes over 2 s)")


def _cluster_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per core)")
    p.add_argument("--executor", choices=("local", "dask"), default=None,
                   help="where local workers run: processes of this command (local, the default) or a local "
                        "Dask cluster (dask)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on the existing Dask cluster at ADDRESS (tcp://host:port) instead of local workers")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plot", action="store_true", help="do not write the figures")


def add_interface_options(p: argparse.ArgumentParser) -> None:
    """``--interface COMP=cs|me`` and the model-exchange integration's options (run, sweep)."""
    p.add_argument("--interface", action="append", default=[], metavar="COMP=cs|me",
                   help="run a component as co-simulation (cs) or as model exchange integrated by the master "
                        "(me); default: co-simulation where its FMU offers it (repeatable)")
    p.add_argument("--me-solver", choices=SOLVERS, default=Integration.solver,
                   help=f"integrator of the model-exchange components: rk4 (fixed substeps) or rk45 (adaptive) "
                        f"(default {Integration.solver})")
    p.add_argument("--me-substep", type=float, default=Integration.substep, metavar="S",
                   help=f"rk4: the longest substep in s (default {Integration.substep:g})")
    p.add_argument("--me-tolerance", type=float, default=Integration.tolerance, metavar="TOL",
                   help=f"rk45: the relative tolerance (default {Integration.tolerance:g})")


def interface_settings(args) -> dict[str, object]:
    """The :class:`~cosim.engine.master.RunSettings` fields ``interfaces`` and ``integration`` of
    ``--interface`` and ``--me-*``."""
    interfaces = split_assignments(args.interface, "--interface")
    for option, name in (("--me-substep", "substep"), ("--me-tolerance", "tolerance")):
        value = getattr(args, f"me_{name}")
        problem = integration_problem(name, value)
        if problem is not None:
            raise CosimError(f"{option} {value!r}: {problem}")
    return {"interfaces": interfaces, "integration": Integration(args.me_solver, args.me_substep, args.me_tolerance)}


def add_step(p: argparse.ArgumentParser, what: str = "communication step in s") -> None:
    """``--step``, defaulting to the scenario's step."""
    p.add_argument("--step", type=float, default=DEFAULT_STEP, help=f"{what} (default {DEFAULT_STEP:g})")


def add_stop_time(p: argparse.ArgumentParser, mission: bool = False) -> None:
    """``--stop-time``, defaulting to the scenario's stop time; with ``mission`` to None (the
    command takes the mission's duration with ``--waypoints``, else the scenario's stop time)."""
    if mission:
        p.add_argument("--stop-time", type=float, default=None,
                       help=f"stop time in s (default: the mission's duration with --waypoints, else "
                            f"{DEFAULT_STOP_TIME:g})")
    else:
        p.add_argument("--stop-time", type=float, default=DEFAULT_STOP_TIME,
                       help=f"stop time in s (default {DEFAULT_STOP_TIME:g})")


def _add_sweep_and_study(sub) -> None:
    s = sub.add_parser(
        "sweep", help="run many co-simulations in parallel: a parameter grid and/or random samples",
        description="Each case is one co-simulation as 'auv-cosim run' does it. --vary lists form a "
                    "full-factorial grid; --samples N draws N seeded random cases from the --uniform ranges "
                    "(with both, every grid point gets the same N draws). Finished cases are kept in "
                    "OUT/cases.parquet; rerunning the same command runs only the missing ones.",
    )
    s.add_argument("--vary", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="values of 'step' or of a parameter component.variable (repeatable)")
    s.add_argument("--samples", type=int, default=None, metavar="N", help="number of random cases")
    s.add_argument("--seed", type=int, default=0, help="seed of the random cases (default 0)")
    s.add_argument("--uniform", action="append", default=[], metavar="NAME=LOW,HIGH",
                   help="sample a parameter uniformly in [LOW, HIGH] (repeatable; needs --samples)")
    s.add_argument("--system", type=Path, help="an .ssp archive or .ssd file (default: the built spiral.ssp)")
    _add_waypoints(s, "every case flies this waypoint mission, as run --waypoints does")
    s.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="a parameter fixed for every case (repeatable)")
    s.add_argument("--step", type=float, default=None,
                   help=f"communication step in s when not varied (default: the system's, or {DEFAULT_STEP:g})")
    s.add_argument("--stop-time", type=float, default=None,
                   help=f"stop time in s (default: the mission's duration with --waypoints, else the system's, "
                        f"or {DEFAULT_STOP_TIME:g})")
    s.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    s.add_argument("--keep-results", action="store_true", help="keep each case's results.csv in OUT/results/<case id>/")
    s.add_argument("--retry-failed", action="store_true", help="run the failed cases of an earlier run again")
    _cluster_options(s)
    add_interface_options(s)
    s.add_argument("--out", type=Path, required=True, help="the sweep folder")

    st = sub.add_parser("study", help="built-in studies (sweeps with their own tables and figures)")
    studies = st.add_subparsers(dest="study", required=True, metavar="STUDY")
    i = studies.add_parser(
        "insensitivity",
        help="off-diagonal plant couplings against a diagonal controller model",
        description="Scales the off-diagonal mass and damping couplings of the plant from 0 to 3 while the controller's "
                    "model stays diagonal, in the continuous-time reference and in the co-simulation, and "
                    "writes OUT/insensitivity.csv and OUT/insensitivity.png.",
    )
    i.add_argument("--scales", default="0,0.5,1,1.5,2,2.5,3", metavar="S1,S2,...",
                   help="coupling scales (default 0,0.5,1,1.5,2,2.5,3; 0 is always added)")
    add_step(i)
    add_stop_time(i)
    add_controllers(i)
    _study_options(i, algorithm=False)
    _add_montecarlo(studies)
    _add_step_study(studies)
    _add_current_study(studies)


def add_controllers(p: argparse.ArgumentParser) -> None:
    """``--controllers``: the controller settings a study runs each case with."""
    p.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS), metavar="NAME,...",
                   help="controller settings to run every case with, side by side (default "
                        f"{','.join(DEFAULT_CONTROLLERS)}): "
                        + "; ".join(f"{s.name}: {s.description}" for s in SETTINGS.values()))


def _add_current_study(studies) -> None:
    gm = GaussMarkov()
    c = studies.add_parser(
        "current",
        help="tracking error against the ocean current's speed and direction, for each controller setting",
        description="Runs the system in a current of each speed flowing toward each direction (and, with --seeds, "
                    "in a Gauss-Markov current of that mean speed for each seed), once with each controller "
                    "setting; writes OUT/current.csv, OUT/current.png (the max error after 100 s against the "
                    "speed) and the usual sweep files.",
    )
    c.add_argument("--speeds", default=",".join(f"{v:g}" for v in DEFAULT_SPEEDS), metavar="V1,V2,...",
                   help=f"current speeds in m/s (default {','.join(f'{v:g}' for v in DEFAULT_SPEEDS)})")
    c.add_argument("--directions", default=",".join(f"{v:g}" for v in DEFAULT_DIRECTIONS_DEG), metavar="D1,D2,...",
                   help="directions the current flows toward, in degrees from north toward east (default "
                        f"{','.join(f'{v:g}' for v in DEFAULT_DIRECTIONS_DEG)})")
    c.add_argument("--seeds", type=int, default=gm.seeds, metavar="N",
                   help="also run each speed and direction as a Gauss-Markov current with seeds 1 to N (default 0)")
    c.add_argument("--speed-sigma", type=float, default=gm.speed_sigma, metavar="M/S",
                   help=f"standard deviation of the Gauss-Markov speed (default {gm.speed_sigma:g} m/s)")
    c.add_argument("--direction-sigma", type=float, default=gm.direction_sigma_deg, metavar="DEGREES",
                   help=f"standard deviation of the Gauss-Markov direction (default {gm.direction_sigma_deg:g} deg)")
    c.add_argument("--time-constant", type=float, default=gm.time_constant, metavar="SECONDS",
                   help=f"correlation time of the Gauss-Markov parts (default {gm.time_constant:g} s)")
    c.add_argument("--reference", action="store_true",
                   help="also run every case as the continuous-time loop (the yardstick; slower)")
    add_controllers(c)
    add_step(c)
    add_stop_time(c)
    _study_options(c)


def _study_options(p: argparse.ArgumentParser, algorithm: bool = True) -> None:
    """What every study takes after its own options: the algorithm, the system, the cluster, the folder."""
    if algorithm:
        p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    p.add_argument("--system", type=Path, help="an .ssp archive (default: the built spiral.ssp)")
    _cluster_options(p)
    p.add_argument("--out", type=Path, required=True, help="the study folder")


def _add_step_study(studies) -> None:
    sa = studies.add_parser(
        "sampling",
        help="tracking error against the controller's step, sampling compensation off and on",
        description="Co-simulates the system at each step with the controller's sampling compensation off and on "
                    "(controller.compensate_sampling), and runs the continuous-time loop once; writes "
                    "OUT/sampling.parquet and the log-log figure OUT/sampling.png (docs/sampling.md).",
    )
    sa.add_argument("--steps", default="0.01,0.02,0.05,0.1,0.2,0.3,0.5", metavar="H1,H2,...",
                    help="communication steps in s (default 0.01,0.02,0.05,0.1,0.2,0.3,0.5)")
    add_stop_time(sa)
    _study_options(sa)


def _add_montecarlo(studies) -> None:
    m = studies.add_parser(
        "montecarlo",
        help="seeded Monte Carlo over the start pose and the plant's parameters",
        description="Draws N cases (seeded): the plant's start position within +-POSITION m and heading within "
                    "+-HEADING deg of the system's, and each mass, inertia, added-mass and damping parameter of the "
                    "plant times a factor in [1 - SPREAD, 1 + SPREAD], while the controller keeps the nominal "
                    "model. Writes OUT/montecarlo.csv (percentiles of the errors and settle times), "
                    "OUT/montecarlo.png (their distribution functions) and the usual sweep files; the same "
                    "command with a larger N keeps the cases already run.",
    )
    m.add_argument("--samples", type=int, required=True, metavar="N", help="number of cases")
    m.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    m.add_argument("--position-spread", type=float, default=2.0, metavar="METRES",
                   help="start x, y, z uniform within +- this of the nominal start, in m (default 2)")
    m.add_argument("--heading-spread", type=float, default=10.0, metavar="DEGREES",
                   help="start heading uniform within +- this of the nominal, in degrees (default 10)")
    m.add_argument("--parameter-spread", type=float, default=0.1, metavar="FRACTION",
                   help="relative half-width of each plant parameter's uniform factor (default 0.1: +-10 %%)")
    m.add_argument("--damping-spread", type=float, default=None, metavar="FRACTION",
                   help="relative half-width for the damping coefficients alone (default: --parameter-spread)")
    m.add_argument("--added-mass-spread", type=float, default=None, metavar="FRACTION",
                   help="relative half-width for the added masses alone (default: --parameter-spread)")
    m.add_argument("--hull", choices=("symmetric", "independent"), default="symmetric",
                   help="symmetric (default): the hull is a body of revolution, so the sway and heave added masses "
                        "(Y_vdot, Z_wdot), the pitch and yaw added inertias (M_qdot, N_rdot) and the pitch and yaw "
                        "inertias (I_y, I_z) are drawn as pairs with one factor each; independent: every parameter "
                        "has its own factor (a hull without that symmetry: m22 != m33 puts a Munk moment on the "
                        "undamped roll)")
    add_controllers(m)
    _add_waypoints(m, "the cases fly this waypoint mission (the start drawn around its start)")
    add_step(m)
    add_stop_time(m, mission=True)
    _study_options(m)




def _add_mission(sub) -> None:
    ms = sub.add_parser("mission", help="write the waypoint table of a survey, a transect or a depth profile",
                        description="Writes a waypoint table (CSV x,y,z[,speed]) for 'auv-cosim run --waypoints', "
                                    "after checking that the vehicle can fly it with the settings given "
                                    "(docs/missions.md). Positions NED in m, angles in degrees, headings from "
                                    "north toward east.")
    kinds = ms.add_subparsers(dest="kind", required=True, metavar="KIND")
    survey = kinds.add_parser(
        "survey", help="a lawnmower survey: parallel lines flown in alternate directions",
        description="Parallel lines of LENGTH m, SPACING m apart, at DEPTH, the first starting at ORIGIN along "
                    "HEADING, the next to its SIDE; the U-turns are placed beyond the lines' ends so that every "
                    "line is flown straight over its whole length.")
    survey.add_argument("--lines", type=int, required=True, metavar="N", help="number of lines")
    survey.add_argument("--length", type=float, required=True, metavar="L", help="line length in m")
    survey.add_argument("--spacing", type=float, required=True, metavar="S",
                        help="distance between the lines in m (at least 2 turn radii)")
    survey.add_argument("--depth", type=float, required=True, metavar="Z", help="depth of the lines in m (down)")
    survey.add_argument("--origin", default="0,0", metavar="X,Y", help="start of the first line, north and east "
                                                                       "in m (default 0,0)")
    survey.add_argument("--heading", type=float, default=0.0, metavar="DEG",
                        help="heading of the first line in degrees (default 0: north)")
    survey.add_argument("--side", choices=("right", "left"), default="right",
                        help="the side of the first line the next lines lie on (default right)")
    survey.add_argument("--speed", type=float, default=None, metavar="U",
                        help="speed on the lines in m/s, written into the table (default: the reference's speed)")
    survey.add_argument("--turn-speed", type=float, default=None, metavar="U",
                        help="speed in the U-turns in m/s (default: the line speed)")
    survey.add_argument("--run-in", type=float, default=0.0, metavar="M",
                        help="start this far before the first line, so that the start from rest is done "
                             "before it (m, default 0)")
    _mission_settings(survey)
    tr = kinds.add_parser(
        "transect", help="a descent at a flight-path angle, a straight line at depth, an ascent",
        description="From START at SURFACE_DEPTH a descent to DEPTH at ANGLE, LENGTH m at that depth along "
                    "HEADING, and an ascent at the same angle to END_DEPTH (default: SURFACE_DEPTH).")
    tr.add_argument("--length", type=float, required=True, metavar="L", help="length at depth in m")
    tr.add_argument("--depth", type=float, required=True, metavar="Z", help="depth of the transect in m")
    tr.add_argument("--surface-depth", type=float, required=True, metavar="Z0", help="depth it starts at in m")
    tr.add_argument("--end-depth", type=float, default=None, metavar="Z2",
                    help="depth it ends at in m (default: the surface depth)")
    tr.add_argument("--angle", type=float, required=True, metavar="DEG",
                    help="flight-path angle of the descent and the ascent in degrees")
    tr.add_argument("--start", default="0,0", metavar="X,Y", help="where it starts, north and east in m (default 0,0)")
    tr.add_argument("--heading", type=float, default=0.0, metavar="DEG", help="heading in degrees (default 0: north)")
    tr.add_argument("--speed", type=float, default=None, metavar="U",
                    help="speed in m/s, written into the table (default: the reference's speed)")
    _mission_settings(tr)
    pr = kinds.add_parser(
        "profile", help="a track with its depth changes flown at a flight-path angle",
        description="Reads a track (a waypoint table) and flies each change of depth at ANGLE from the waypoint "
                    "where it starts, then level: a waypoint is inserted where the new depth is reached.")
    pr.add_argument("--waypoints", type=Path, required=True, metavar="FILE.csv", help="the track")
    pr.add_argument("--angle", type=float, required=True, metavar="DEG", help="flight-path angle in degrees")
    _mission_settings(pr)


def _mission_settings(p: argparse.ArgumentParser) -> None:
    """The mission settings a table is made and checked for, and the output file."""
    default = MissionSettings()
    p.add_argument("--turn-radius", type=float, default=None, metavar="R",
                   help=f"turn radius in m the table is made for (default: the reference's, {default.turn_radius:g})")
    p.add_argument("--transition-length", type=float, default=None, metavar="M",
                   help=f"how far before the arc a turn starts, in m (default: the reference's, "
                        f"{default.transition_length:g})")
    p.add_argument("--acceleration", type=float, default=None, metavar="A",
                   help=f"peak acceleration of the speed changes in m/s2 (default: the reference's, "
                        f"{default.acceleration:g})")
    p.add_argument("--out", type=Path, default=Path("mission.csv"), metavar="FILE.csv",
                   help="the table to write (default: ./mission.csv)")

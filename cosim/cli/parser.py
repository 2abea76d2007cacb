"""The ``auv-cosim`` command line's grammar: every command, its options and their defaults.

The defaults of step and stop time are the scenario's (:mod:`cosim.spiral.scenario`); the
commands themselves are in :mod:`cosim.cli.commands` and :mod:`cosim.cli.sweep`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.engine.model_exchange import SOLVERS, Integration, integration_problem
from cosim.engine.params import split_assignments
from cosim.errors import CosimError
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME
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
                   help="add the FMI cross-check folders OUT/cross-check/<ModelName>/ of the three "
                        "pythonfmu FMUs AUVPlant, BacksteppingController and SpiralReference (not "
                        "AUVPlantC.fmu), and OUT/fmi3/cross-check/ with --fmi 3")

    r = sub.add_parser("run", help="co-simulate a system (default: the spiral scenario)")
    r.add_argument("--system", type=Path, help="an .ssp archive or .ssd file (default: the built spiral.ssp)")
    r.add_argument("--step", type=float, default=None,
                   help=f"communication step h in s (default: the system's, or {DEFAULT_STEP:g})")
    r.add_argument("--stop-time", type=float, default=None,
                   help=f"stop time in s (default: the system's, or {DEFAULT_STOP_TIME:g})")
    r.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    _common(r)
    r.add_argument("--replace", action="append", default=[], metavar="COMP=FILE.fmu",
                   help="use another FMU with the same interface for a component")
    add_interface_options(r)

    f = sub.add_parser("reference", help="the spiral scenario as a continuous-time closed loop (no FMUs)")
    add_step(f, "output interval in s")
    add_stop_time(f)
    _common(f)

    v = sub.add_parser("validate", help="check FMUs, SSP files and cross-check folders and print every problem")
    v.add_argument("files", nargs="+", type=Path, metavar="FILE",
                   help="an .fmu, an .ssp/.ssd, or a cross-check folder <ModelName>/ (simulated with FMPy)")
    _add_sweep_and_study(sub)
    return p


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a parameter, e.g. plant.m=200 or controller.K.x=0.3 (repeatable)")
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: ./results)")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG figures")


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
    for option, name in (("--me-substep", "substep"), ("--me-tolerance", "tolerance")):
        value = getattr(args, f"me_{name}")
        problem = integration_problem(name, value)
        if problem is not None:
            raise CosimError(f"{option} {value!r}: {problem}")
    return {"interfaces": split_assignments(args.interface, "--interface"),
            "integration": Integration(args.me_solver, args.me_substep, args.me_tolerance)}


def add_step(p: argparse.ArgumentParser, what: str = "communication step in s") -> None:
    """``--step``, defaulting to the scenario's step."""
    p.add_argument("--step", type=float, default=DEFAULT_STEP, help=f"{what} (default {DEFAULT_STEP:g})")


def add_stop_time(p: argparse.ArgumentParser) -> None:
    """``--stop-time``, defaulting to the scenario's stop time."""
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
    s.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="a parameter fixed for every case (repeatable)")
    s.add_argument("--step", type=float, default=None,
                   help=f"communication step in s when not varied (default: the system's, or {DEFAULT_STEP:g})")
    s.add_argument("--stop-time", type=float, default=None,
                   help=f"stop time in s (default: the system's, or {DEFAULT_STOP_TIME:g})")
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
    _study_options(i, algorithm=False)
    _add_montecarlo(studies)
    _add_step_study(studies)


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
    add_step(m)
    add_stop_time(m)
    _study_options(m)



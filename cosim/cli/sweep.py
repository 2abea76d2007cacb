"""``auv-cosim sweep`` and ``auv-cosim study``: the command-line side of :mod:`cosim.studies.sweep`.

:func:`add_parsers` adds the subcommands to the ``auv-cosim`` parser; :data:`COMMANDS` maps
them to their functions (``main`` of :mod:`cosim.cli.commands` dispatches to them).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.engine.master import step_count
from cosim.engine.params import settable_parameter_kinds, split_assignments, typed_parameters
from cosim.errors import CosimError
from cosim.files import atomic_write, check_output_dir
from cosim.spiral.build import SPIRAL_SSP, build_cache_dir, cached_build
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME, run_defaults
from cosim.ssp.archive import read_system
from cosim.studies.cases import SweepSettings, define_cases, kind_of
from cosim.studies.report import parameter_units, preload_figures, summary_table, sweep_figures

# deferred below, for start-up time: cosim.studies.sweep and .insensitivity (pyarrow), and
# cosim.spiral.figures (matplotlib)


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


def _check_cluster_options(args) -> None:
    """Refuse --workers, --scheduler and --executor values that no sweep can use, before anything
    is made (:func:`cosim.studies.sweep.resolve_executor`, which the sweep applies again)."""
    from cosim.studies.sweep import resolve_executor

    resolve_executor(args.workers, args.scheduler, args.executor)


def add_step(p: argparse.ArgumentParser, what: str = "communication step in s") -> None:
    """``--step``, defaulting to the scenario's step."""
    p.add_argument("--step", type=float, default=DEFAULT_STEP, help=f"{what} (default {DEFAULT_STEP:g})")


def add_stop_time(p: argparse.ArgumentParser) -> None:
    """``--stop-time``, defaulting to the scenario's stop time."""
    p.add_argument("--stop-time", type=float, default=DEFAULT_STOP_TIME,
                   help=f"stop time in s (default {DEFAULT_STOP_TIME:g})")


def add_parsers(sub) -> None:
    """Add ``sweep`` and ``study`` to the subparsers ``sub`` of the ``auv-cosim`` parser."""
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
    i.add_argument("--system", type=Path, help="an .ssp archive (default: the built spiral.ssp)")
    _cluster_options(i)
    i.add_argument("--out", type=Path, required=True, help="the study folder")
    _add_montecarlo(studies)
    _add_step_study(studies)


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
    sa.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    sa.add_argument("--system", type=Path, help="an .ssp archive (default: the built spiral.ssp)")
    _cluster_options(sa)
    sa.add_argument("--out", type=Path, required=True, help="the study folder")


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
    m.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    m.add_argument("--system", type=Path, help="an .ssp archive (default: the built spiral.ssp)")
    _cluster_options(m)
    m.add_argument("--out", type=Path, required=True, help="the study folder")


def _system_path(path: Path | None) -> Path:
    if path is not None:
        return path
    if not (build_cache_dir() / SPIRAL_SSP).is_file():
        print(f"building the FMUs of this version into {build_cache_dir()} ...", file=sys.stderr)
    return cached_build() / SPIRAL_SSP


def _check_steps(cases, settings, start_time: float) -> None:
    problems = []
    for h in sorted({c.step(settings) for c in cases}):
        try:
            step_count(start_time, settings.stop_time, h)
        except CosimError as exc:
            problems.append(f"step {h:g} s: {exc}")
    if problems:
        raise CosimError("\n".join(problems))


def _report_line(report) -> str:
    rate = ""
    if report.ran:
        rate = (f" ({report.ran} run in {report.wall_time_s:.1f} s on {report.workers} worker"
                f"{'s' if report.workers != 1 else ''}: {60 * report.ran / report.wall_time_s:.1f} cases/min)")
    return (f"sweep in {report.folder}: {len(report.rows)} of {report.total} cases finished, "
            f"{report.skipped} of them before this run{rate}; {report.failed} failed")


def cmd_sweep(args) -> int:
    from cosim.studies.sweep import SystemPackage, run_sweep

    path = _system_path(args.system)
    system = read_system(path).with_interfaces()
    kinds = settable_parameter_kinds(system)
    fixed = typed_parameters(split_assignments(args.param), kinds)
    cases = define_cases(args.vary, args.uniform, args.samples, args.seed, kinds)
    step, stop = run_defaults(system, args.step, args.stop_time)
    package = SystemPackage.from_path(path)
    settings = SweepSettings(package.digest, stop, step, args.algorithm, fixed)
    _check_steps(cases, settings, system.start_time)
    _check_cluster_options(args)
    check_output_dir(args.out)  # after the input checks: bad input leaves no folder behind
    names = list(dict.fromkeys(n for c in cases for n in c.values))
    report = run_sweep(package, cases, settings, args.out, kinds={n: kind_of(n, kinds) for n in names},
                       workers=args.workers, scheduler=args.scheduler, executor=args.executor,
                       keep_results=args.keep_results,
                       retry_failed=args.retry_failed, progress=not args.no_progress,
                       background=None if args.no_plot else preload_figures)
    table = summary_table(report.rows, names)
    atomic_write(args.out / "summary.txt", table + "\n")
    if not args.no_plot:
        sweep_figures(report.rows, names, args.out, parameter_units(system, names))
    print(_report_line(report))
    print(table)
    if report.interrupted:
        print(f"interrupted: rerun the same command to run the {report.total - len(report.rows)} missing cases",
              file=sys.stderr)
        return 130
    return 0


def _study_done(study) -> int:
    """Print a study's sweep line and table; the exit status (130: interrupted)."""
    print(_report_line(study.report))
    print(study.text)
    if study.report.interrupted:
        print("interrupted: rerun the same command to complete the study", file=sys.stderr)
        return 130
    return 0


def cmd_montecarlo(args) -> int:
    from cosim.studies.montecarlo import Uncertainty, run_montecarlo

    uncertainty = Uncertainty(args.position_spread, args.heading_spread, args.parameter_spread)
    study = run_montecarlo(_system_path(args.system), args.out, samples=args.samples, seed=args.seed,
                           uncertainty=uncertainty, step=args.step, stop_time=args.stop_time,
                           algorithm=args.algorithm, workers=args.workers, scheduler=args.scheduler,
                           executor=args.executor, progress=not args.no_progress, plot=not args.no_plot)
    return _study_done(study)


def cmd_step_study(args) -> int:
    from cosim.studies.steps import run_step_study

    try:
        steps = [float(v) for v in args.steps.split(",") if v.strip()]
    except ValueError:
        raise CosimError(f"--steps {args.steps!r}: expected comma-separated numbers") from None
    study = run_step_study(_system_path(args.system), args.out, steps=steps, stop_time=args.stop_time,
                           algorithm=args.algorithm, workers=args.workers, scheduler=args.scheduler,
                           executor=args.executor, progress=not args.no_progress, plot=not args.no_plot)
    return _study_done(study)


def cmd_study(args) -> int:
    _check_cluster_options(args)
    check_output_dir(args.out)
    if args.study == "montecarlo":
        return cmd_montecarlo(args)
    if args.study == "sampling":
        return cmd_step_study(args)
    from cosim.studies.insensitivity import run_insensitivity

    scales = sorted({0.0, *(float(v) for v in args.scales.split(",") if v.strip())})
    study = run_insensitivity(_system_path(args.system), args.out, scales=scales, step=args.step,
                              stop_time=args.stop_time, workers=args.workers, scheduler=args.scheduler,
                              executor=args.executor, progress=not args.no_progress, plot=not args.no_plot)
    return _study_done(study)


COMMANDS = {"sweep": cmd_sweep, "study": cmd_study}

"""``auv-cosim sweep`` and ``auv-cosim study``: the command-line side of :mod:`cosim.studies.sweep`.

:data:`COMMANDS` maps the commands to their functions (``main`` of :mod:`cosim.cli.commands`
dispatches to them); their options are in :mod:`cosim.cli.parser`.
"""

from __future__ import annotations

import math
import sys
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

from cosim.cli.mission import fly, mission_system_file, read_table
from cosim.cli.parser import interface_settings
from cosim.engine.model_exchange import interface_problems
from cosim.engine.params import settable_parameter_kinds, split_assignments, typed_parameters
from cosim.errors import CosimError
from cosim.files import FolderLock, atomic_write, check_output_dir
from cosim.spiral.build import SPIRAL_SSP, build_cache_dir, cached_build
from cosim.spiral.mission import MISSION_MODEL, prepare_mission
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME, run_defaults
from cosim.ssp.archive import read_system
from cosim.studies.cases import STEP, SweepSettings, check_steps, define_cases, kind_of
from cosim.studies.controllers import ESTIMATION, INTEGRAL, parse_controllers, system_setting
from cosim.studies.current import GaussMarkov, run_current_study
from cosim.studies.report import (MISSION_TABLE_METRICS, TABLE_METRICS, parameter_units, preload_figures,
                                  summary_table, sweep_figures)
from cosim.studies.shared import mission_metric_columns

# deferred below, for start-up time: cosim.studies.sweep and .insensitivity (pyarrow), and
# cosim.spiral.figures (matplotlib)


def _check_cluster_options(args) -> None:
    """Refuse --workers, --scheduler and --executor values that no sweep can use, before anything
    is made (:func:`cosim.studies.sweep.resolve_executor`, which the sweep applies again)."""
    from cosim.studies.sweep import resolve_executor

    resolve_executor(args.workers, args.scheduler, args.executor)


def system_file(path: Path | None) -> tuple[Path, str | None]:
    """The system file a command runs, and where it came from when the command line named none
    (the spiral system of the build cache, built on first use)."""
    if path is not None:
        return path, None
    if not (build_cache_dir() / SPIRAL_SSP).is_file():
        print(f"building the FMUs of this version into {build_cache_dir()} ...", file=sys.stderr)
    return cached_build() / SPIRAL_SSP, "the spiral system built by this version"


def mission_fmu() -> Path:
    """The WaypointReference FMU of this version's build (built on first use)."""
    return system_file(None)[0].parent / f"{MISSION_MODEL}.fmu"


def _report_line(report) -> str:
    rate = ""
    if report.ran:
        rate = (f" ({report.ran} run in {report.wall_time_s:.1f} s on {report.workers} worker"
                f"{'s' if report.workers != 1 else ''}: {60 * report.ran / report.wall_time_s:.1f} cases/min)")
    return (f"sweep in {report.folder}: {len(report.rows)} of {report.total} cases finished, "
            f"{report.skipped} of them before this run{rate}; {report.failed} failed")


def cmd_sweep(args) -> int:
    from cosim.studies.sweep import SystemPackage, run_sweep

    table = read_table(args.waypoints)
    path, _ = system_file(args.system)
    system = fly(read_system(path), table, mission_fmu).with_interfaces()
    kinds = settable_parameter_kinds(system)
    fixed = typed_parameters(split_assignments(args.param), kinds)
    cases = define_cases(args.vary, args.uniform, args.samples, args.seed, kinds)
    mission = prepare_mission(system.with_parameters(fixed), table, fixed)  # refused here when infeasible
    if mission is None:
        step, stop = run_defaults(system, args.step, args.stop_time)
        package = SystemPackage.from_path(path)
    else:  # the mission system, bound (the table, the start, the limits), is what every case runs
        step, stop = mission.run_defaults(args.step, args.stop_time, DEFAULT_STEP)
        with mission_system_file(replace(mission.system, stop_time=stop)) as packed:
            package = SystemPackage.from_path(packed)
    settings = SweepSettings(package.digest, stop, step, args.algorithm, fixed, **interface_settings(args))
    problems = interface_problems({name: i.model_description for name, i in system.interfaces.items()},
                                  settings.interfaces)
    if problems:
        raise CosimError("; ".join(problems))
    varied_step = any(STEP in c.values for c in cases)
    check_steps(system, settings.stop_time, (c.step(settings) for c in cases), "--vary step" if varied_step else "--step")
    _check_cluster_options(args)
    check_output_dir(args.out, create=False)  # after the input checks: bad input leaves no folder behind
    names = list(dict.fromkeys(n for c in cases for n in c.values))
    with FolderLock(args.out, "sweep"):  # the sweep's own lock, held on to for its table and figures
        report = run_sweep(package, cases, settings, args.out, kinds={n: kind_of(n, kinds) for n in names},
                           workers=args.workers, scheduler=args.scheduler, executor=args.executor,
                           keep_results=args.keep_results,
                           retry_failed=args.retry_failed, progress=not args.no_progress,
                           background=None if args.no_plot else preload_figures,
                           metrics=() if mission is None else mission_metric_columns())
        table = summary_table(report.rows, names,
                              metrics=TABLE_METRICS if mission is None else TABLE_METRICS + MISSION_TABLE_METRICS)
        atomic_write(args.out / "summary.txt", table + "\n")
        if not args.no_plot:
            varied = {ESTIMATION, INTEGRAL} & set(names)  # then the legend or the axes name the setting
            sweep_figures(report.rows, names, args.out, parameter_units(system, names),
                          subtitle=None if varied else system_setting(system.with_parameters(fixed)))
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

    uncertainty = Uncertainty(args.position_spread, args.heading_spread, args.parameter_spread,
                              damping_spread=args.damping_spread, added_mass_spread=args.added_mass_spread,
                              symmetric_hull=args.hull == "symmetric")
    path = system_file(args.system)[0]
    table = read_table(args.waypoints)
    mission = prepare_mission(fly(read_system(path), table, mission_fmu), table)
    with ExitStack() as stack:
        stop = args.stop_time
        if mission is not None:  # the cases draw their start around the mission's
            stop = mission.run_defaults(args.step, stop, args.step)[1]
            path = stack.enter_context(mission_system_file(replace(mission.system, stop_time=stop)))
        study = run_montecarlo(path, args.out, samples=args.samples, seed=args.seed,
                               uncertainty=uncertainty, step=args.step,
                               stop_time=stop if stop is not None else DEFAULT_STOP_TIME,
                               algorithm=args.algorithm, controllers=parse_controllers(args.controllers),
                               workers=args.workers, scheduler=args.scheduler,
                               executor=args.executor, progress=not args.no_progress, plot=not args.no_plot)
    return _study_done(study)


def cmd_current_study(args) -> int:
    gauss_markov = GaussMarkov(args.seeds, args.speed_sigma, args.direction_sigma, args.time_constant)
    study = run_current_study(system_file(args.system)[0], args.out, speeds=_numbers(args.speeds, "--speeds"),
                              directions_deg=_numbers(args.directions, "--directions"), gauss_markov=gauss_markov,
                              controllers=parse_controllers(args.controllers), reference=args.reference,
                              step=args.step, stop_time=args.stop_time, algorithm=args.algorithm,
                              workers=args.workers, scheduler=args.scheduler, executor=args.executor,
                              progress=not args.no_progress, plot=not args.no_plot)
    return _study_done(study)


def cmd_step_study(args) -> int:
    from cosim.studies.steps import run_step_study

    study = run_step_study(system_file(args.system)[0], args.out, steps=args.steps_list, stop_time=args.stop_time,
                           algorithm=args.algorithm, workers=args.workers, scheduler=args.scheduler,
                           executor=args.executor, progress=not args.no_progress, plot=not args.no_plot)
    return _study_done(study)


def _numbers(text: str, option: str) -> list[float]:
    """A comma-separated list of finite numbers, or a :class:`CosimError` naming ``option``."""
    values = []
    for item in (v.strip() for v in text.split(",")):
        if not item:
            continue
        try:
            value = float(item)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise CosimError(f"{option} {text!r}: expected comma-separated numbers (finite), got {item!r}")
        values.append(value)
    return values


def cmd_study(args) -> int:
    _check_cluster_options(args)
    if hasattr(args, "controllers"):
        parse_controllers(args.controllers)  # a bad name leaves no folder behind
    if args.study == "insensitivity":  # the study's own options, before anything is made
        scales = sorted({0.0, *_numbers(args.scales, "--scales")})
    elif args.study == "sampling":
        args.steps_list = _numbers(args.steps, "--steps")
    check_output_dir(args.out, create=False)
    with FolderLock(args.out, f"study {args.study}"):  # bad input found by the study leaves no folder
        if args.study == "montecarlo":
            return cmd_montecarlo(args)
        if args.study == "sampling":
            return cmd_step_study(args)
        if args.study == "current":
            return cmd_current_study(args)
        return _insensitivity(args, scales)


def _insensitivity(args, scales) -> int:
    from cosim.studies.insensitivity import run_insensitivity

    study = run_insensitivity(system_file(args.system)[0], args.out, scales=scales, step=args.step,
                              stop_time=args.stop_time, controllers=parse_controllers(args.controllers),
                              workers=args.workers, scheduler=args.scheduler,
                              executor=args.executor, progress=not args.no_progress, plot=not args.no_plot)
    return _study_done(study)


COMMANDS = {"sweep": cmd_sweep, "study": cmd_study}

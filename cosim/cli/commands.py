"""The ``auv-cosim`` command: build, run, reference, validate; sweep and study from :mod:`cosim.cli.sweep`."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from fmpy.validation import validate_fmu

from cosim.cli import sweep as sweep_cli
from cosim.engine.master import Master, RunSettings, SimulationError
from cosim.engine.params import settable_parameter_kinds, split_assignments, typed_parameters
from cosim.engine.preflight import check_system, with_interfaces
from cosim.engine.results import write_csv
from cosim.errors import CosimError
from cosim.spiral.build import SPIRAL_SSP, build_cache_dir, build_project, cached_build
from cosim.spiral.crosscheck import check_cross_check
from cosim.spiral.summary import TRACKING_COLUMNS, missing_columns, summarize, write_summary
from cosim.ssp.archive import read_system
from cosim.version import package_version

# deferred below, for start-up time: cosim.spiral.figures (matplotlib) and
# cosim.spiral.reference (scipy)

SUMMARY_LINES = (
    ("final error", "final_error_m", "m"),
    ("max error after 100 s", "max_error_after_100s_m", "m"),
    ("settled below 10 cm at", "settle_time_10cm_s", "s"),
    ("settled below 1 cm at", "settle_time_1cm_s", "s"),
    ("simulation loop wall time", "wall_time_s", "s"),
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="auv-cosim",
        description="Co-simulation of 3-D trajectory tracking for an underactuated AUV "
                    "(FMI 2.0 and 3.0 co-simulation, SSP 1.0).",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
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
    r.add_argument("--step", type=float, default=0.05, help="communication step h in s (default 0.05)")
    r.add_argument("--stop-time", type=float, default=None, help="stop time in s (default: the system's, or 300)")
    r.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    _common(r)
    r.add_argument("--replace", action="append", default=[], metavar="COMP=FILE.fmu",
                   help="use another FMU with the same interface for a component")

    f = sub.add_parser("reference", help="the spiral scenario as a continuous-time closed loop (no FMUs)")
    f.add_argument("--step", type=float, default=0.05, help="output interval in s (default 0.05)")
    f.add_argument("--stop-time", type=float, default=300.0, help="stop time in s (default 300)")
    _common(f)

    v = sub.add_parser("validate", help="check FMUs, SSP files and cross-check folders and print every problem")
    v.add_argument("files", nargs="+", type=Path, metavar="FILE",
                   help="an .fmu, an .ssp/.ssd, or a cross-check folder <ModelName>/ (simulated with FMPy)")
    sweep_cli.add_parsers(sub)
    return p


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                   help="set a parameter, e.g. plant.m=200 or controller.K.x=0.3 (repeatable)")
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: ./results)")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG figures")


def _write_outputs(out: Path, result, summary, plot: bool, title: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = [write_csv(result, out / "results.csv")]
    if summary is not None:
        written.append(write_summary(summary, out / "summary.json"))
    if plot and len(result) > 1:
        from cosim.spiral.figures import plot_all  # matplotlib

        written += plot_all(result, out, title=title)
    return written


def _print_summary(summary) -> None:
    for label, key, unit in SUMMARY_LINES:
        value = summary.get(key)
        text = "never" if value is None else f"{value:.6g} {unit}"
        print(f"  {label:<28} {text}")
    peak = summary["peak_abs_tau"]
    print(f"  {'peak |X|, |M|, |N|':<28} {peak['X']:.4g} N, {peak['M']:.4g} N m, {peak['N']:.4g} N m")


def cmd_build(args) -> int:
    from cosim.spiral.reference import PARAMETER_KINDS  # scipy

    start_values = typed_parameters(split_assignments(args.param), PARAMETER_KINDS)
    versions = (2,) if args.fmi == "2" else (2, 3)
    report = build_project(args.out, native=not args.no_native, start_values=start_values,
                           fmi_versions=versions, cross_check=args.cross_check)
    for path in report.paths:
        print(f"wrote {path}")
    if report.native_note:
        print(f"AUVPlantC.fmu not built: {report.native_note}")
    return 0


def cmd_run(args) -> int:
    if args.system is None:
        if not (build_cache_dir() / SPIRAL_SSP).is_file():
            print(f"building the FMUs of this version into {build_cache_dir()} ...", file=sys.stderr)
        system = read_system(cached_build() / SPIRAL_SSP)
    else:
        system = read_system(args.system)
    for item in args.replace:
        comp, path = next(iter(split_assignments([item], "--replace").items()))
        if not Path(path).is_file():
            raise CosimError(f"--replace {item}: FMU file {path} not found")
        system = system.replace_component(comp, path)
    # every component's interface is read once here; --param, pre-flight and the master use it
    system = with_interfaces(system)
    if args.param:
        system = system.with_parameters(typed_parameters(split_assignments(args.param),
                                                         settable_parameter_kinds(system)))
    stop = args.stop_time if args.stop_time is not None else (system.stop_time or 300.0)
    settings = RunSettings(step=args.step, stop_time=stop, algorithm=args.algorithm)
    master = Master(system, settings)
    failure = None
    try:
        run = master.run()
    except SimulationError as exc:
        run, failure = exc.partial, exc
    tracking = not missing_columns(run.result, TRACKING_COLUMNS)  # a spiral-like system
    summary = summarize(run.result, stop_time=stop, step=args.step, algorithm=args.algorithm,
                        wall_time_s=run.wall_time_s, steps=run.steps,
                        loop=run.loop) if len(run.result) and tracking else None
    title = f"co-simulation, h = {args.step:g} s, {args.algorithm}"
    _write_outputs(args.out, run.result, summary, not args.no_plot and failure is None and tracking, title)
    if failure is not None:
        raise CosimError(f"{failure} (results up to the failure in {args.out / 'results.csv'})")
    print(f"co-simulated {system.name}: {run.steps} steps of {args.step:g} s ({args.algorithm}); results in {args.out}")
    if summary is None:
        print(f"  no summary.json or figures: the system has no {', '.join(missing_columns(run.result, TRACKING_COLUMNS))}")
    else:
        _print_summary(summary)
    return 0


def cmd_reference(args) -> int:
    from cosim.spiral.reference import PARAMETER_KINDS, run_reference  # scipy

    bindings = typed_parameters(split_assignments(args.param), PARAMETER_KINDS)
    result, record, wall = run_reference(bindings, stop_time=args.stop_time, output_step=args.step)
    summary = summarize(result, stop_time=args.stop_time, step=args.step, algorithm="reference",
                        wall_time_s=wall, steps=len(result) - 1)
    _write_outputs(args.out, result, summary, not args.no_plot and record.completed, "continuous-time reference")
    if not record.completed:
        raise CosimError(f"reference run failed: {record.error} (results so far in {args.out / 'results.csv'})")
    print(f"continuous-time reference (solve_ivp RK45): results in {args.out}")
    _print_summary(summary)
    return 0


def cmd_validate(args) -> int:
    failed = 0
    for path in args.files:
        if not path.exists():
            problems = [f"no such file: {path}"]
        elif path.is_dir():
            problems = check_cross_check(path).problems
        elif path.suffix.lower() == ".fmu":
            problems = validate_fmu(str(path))
        else:
            try:
                problems = check_system(read_system(path), validate_fmus=True)
            except CosimError as exc:
                problems = [str(exc)]
        if problems:
            failed += 1
            print(f"{path}: {len(problems)} problem(s)")
            for p in problems:
                print(f"  - {p}")
        else:
            print(f"{path}: valid")
    return 1 if failed else 0


COMMANDS = {"build": cmd_build, "run": cmd_run, "reference": cmd_reference, "validate": cmd_validate,
            **sweep_cli.COMMANDS}


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"auv-cosim: warning: {message}", file=sys.stderr if file is None else file)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return COMMANDS[args.command](args)
    except (CosimError, ValueError, OSError) as exc:
        lines = str(exc).strip().splitlines() or [type(exc).__name__]
        print(f"auv-cosim {args.command}: error: {lines[0]}", file=sys.stderr)
        for line in lines[1:]:
            print(f"  {line}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

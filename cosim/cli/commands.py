"""The ``auv-cosim`` command: build, run, reference, validate; sweep and study from :mod:`cosim.cli.sweep`."""

from __future__ import annotations

import gc
import signal
import sys
import threading
import time
import warnings
from collections.abc import Mapping, Sequence
from contextlib import nullcontext
from pathlib import Path

from auv_model import timegrid

from cosim.archives import ArchiveError, check_fmu
from cosim.cli import mission as missions
from cosim.cli import sweep as sweep_cli
from cosim.cli.parser import interface_settings, parser
from cosim.engine.interrupts import STOP, exit_status, signal_name, stop_on_signals
from cosim.engine.master import RunSettings, unsupported
from cosim.engine.params import settable_parameter_kinds, split_assignments, typed_parameters
from cosim.engine.preflight import check_system, fmu_file_problems, initialization_problems
from cosim.engine.provenance import now, provenance
from cosim.engine.results import write_csv
from cosim.errors import CosimError
from cosim.files import FolderLock, check_output_dir, remove_temporaries
from cosim.spiral.build import build_project
from cosim.spiral.mission import default_stop_time, prepare_mission
from cosim.spiral.scenario import DEFAULT_STEP, DEFAULT_STOP_TIME, NOMINAL_BINDINGS, run_defaults
from cosim.spiral.crosscheck import check_cross_check
from cosim.spiral.drawing import FigureDrawer, made_since
from cosim.runs import (COMPLETED, FAILED, INTERRUPTED, RESULTS_FILE, PreparedRun, check_continuous_size, continuous,
                        simulate)
from cosim.spiral.summary import TRANSIENT_END_S, missing_tracking_columns, summary_record, write_summary
from cosim.ssp.archive import read_system

# deferred below, for start-up time: cosim.spiral.figures (matplotlib) and
# cosim.spiral.continuous (scipy)

SUMMARY_LINES = (
    ("final error", "final_error_m", "m"),
    ("max error after 100 s", "max_error_after_100s_m", "m"),
    ("settled below 10 cm at", "settle_time_10cm_s", "s"),
    ("settled below 1 cm at", "settle_time_1cm_s", "s"),
    ("simulation loop wall time", "wall_time_s", "s"),
)


def _check_seconds(args) -> None:
    """``--step`` and ``--stop-time`` are finite numbers of seconds > 0 (:func:`auv_model.timegrid.seconds`)."""
    for option, name, what in (("--step", "step", "the step"), ("--stop-time", "stop_time", "the stop time")):
        value = getattr(args, name, None)
        if value is not None:
            try:
                timegrid.seconds(value, what)
            except ValueError as exc:
                raise CosimError(f"{option} {value!r}: {exc}") from None


def _print_summary(summary) -> None:
    shorter = summary.get("time_reached_s") is not None and summary["time_reached_s"] < TRANSIENT_END_S
    parts, end = missions.summary_lines(summary, 28)  # a mission's: legs and turns, its last waypoint
    for label, key, unit in SUMMARY_LINES:
        value = summary.get(key)
        if value is not None:
            text = f"{value:.6g} {unit}"
        elif "after_100s" in key and shorter:
            text = f"n/a: the run is shorter than {TRANSIENT_END_S:g} s"
        else:
            text = "never"
        print(f"  {label:<28} {text}")
        for line in parts if key == "max_error_after_100s_m" else end if key == "settle_time_1cm_s" else ():
            print(line)
    peak = summary["peak_abs_tau"]
    print(f"  {'peak |X|, |M|, |N|':<28} {peak['X']:.4g} N, {peak['M']:.4g} N m, {peak['N']:.4g} N m")


def _changed(values: Mapping[str, object], defaults: Mapping[str, object]) -> dict[str, object]:
    """The entries of ``values`` that differ from ``defaults`` (numbers compared as numbers)."""
    changed = {}
    for name, value in values.items():
        default = defaults.get(name)
        try:
            same = default is not None and float(value) == float(default)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            same = value == default
        if not same:
            changed[name] = value
    return changed


def _title(base: str, changed: Mapping[str, object], replaced: Mapping[str, str] | None = None) -> str:
    """A figure title: ``base``, then the parameters that differ from the defaults and the
    replaced components."""
    parts = [f"{name} = {value:g}" if isinstance(value, float) else f"{name} = {value}"
             for name, value in changed.items()]
    parts += [f"{component} = {Path(path).name}" for component, path in (replaced or {}).items()]
    return base + ("; " + ", ".join(parts) if parts else "")


#: A temporary file this old in an output folder was left by a killed command (s).
STALE_TEMPORARY_S = 600.0


#: A run expected to take longer than this (s of wall time) shows its progress on a terminal.
LONG_RUN_S = 2.0


class _Progress:
    """The time reached, rewritten in place on stderr when it is a terminal (else nothing), for a
    run that will take longer than :data:`LONG_RUN_S`: judged from its rate after half a second."""

    def __init__(self, start: float, stop: float, stream=None, enabled: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.start, self.stop = start, stop
        self.enabled = enabled and bool(getattr(self.stream, "isatty", lambda: False)())
        self.shown = False
        self._began = self._last = time.monotonic()

    def __call__(self, t: float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.5:
            return
        self._last = now
        share = (t - self.start) / (self.stop - self.start) if self.stop > self.start else 1.0
        if not self.shown and (share <= 0.0 or (now - self._began) / share < LONG_RUN_S):
            return  # it ends within LONG_RUN_S: no need to say how far it is
        self.stream.write(f"\r  t = {t:.1f} s of {self.stop:g} s ({100.0 * share:.0f} %)\033[K")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self.shown = False


def cmd_build(args) -> int:
    from cosim.spiral.continuous import PARAMETER_KINDS  # scipy

    start_values = typed_parameters(split_assignments(args.param), PARAMETER_KINDS)
    versions = (2,) if args.fmi == "2" else (2, 3)
    with FolderLock(check_output_dir(args.out, create=False), "build"):
        report = build_project(args.out, native=not args.no_native, start_values=start_values,
                               fmi_versions=versions, cross_check=args.cross_check)
    for path in report.paths:
        print(f"wrote {path}")
    if report.native_note:
        print(f"AUVPlantC.fmu not built: {report.native_note}")
    return 0


def _replace(system, replacements: Sequence[str]):
    """``system`` with every ``--replace COMP=FILE.fmu`` applied, and {component: file}."""
    replaced: dict[str, str] = {}
    for item in replacements:
        comp, path = next(iter(split_assignments([item], "--replace").items()))
        if not Path(path).exists():
            raise CosimError(f"--replace {item}: FMU file {path} not found")
        try:
            check_fmu(path)
        except ArchiveError as exc:
            raise CosimError(f"--replace {comp}: {exc}") from None
        system = system.replace_component(comp, path)
        replaced[comp] = path
    return system, replaced


def cmd_run(args) -> int:
    _check_seconds(args)
    out = check_output_dir(args.out, create=False)
    with FolderLock(out, "run"):  # one command writes a folder at a time
        remove_temporaries(out, older_than_s=STALE_TEMPORARY_S)  # what killed runs left, now that none writes
        return _run(args, out)


def _run(args, out: Path) -> int:
    started = now()
    system_path, note = sweep_cli.system_file(args.system)
    system, replaced = _replace(read_system(system_path), args.replace)
    table = missions.read_table(args.waypoints)
    system = missions.fly(system, table, sweep_cli.mission_fmu, replaced)  # --waypoints: the reference flies it
    # every component's interface is read once here; --param, pre-flight and the master use it
    system = system.with_interfaces()
    parameters: dict[str, object] = {}
    changed: dict[str, object] = {}
    if args.param:
        parameters = typed_parameters(split_assignments(args.param), settable_parameter_kinds(system))
        changed = _changed(parameters, {**_start_values(system), **system.parameters()})
        system = system.with_parameters(parameters)
    # a mission is planned (and refused when infeasible) before anything runs
    mission = prepare_mission(system, table, parameters)
    if mission is not None:
        system = mission.system
        step, stop = mission.run_defaults(args.step, args.stop_time, DEFAULT_STEP)
    else:
        step, stop = run_defaults(system, args.step, args.stop_time)
    out = check_output_dir(args.out)  # after the input checks: bad input leaves no folder behind
    title = _title(f"co-simulation, h = {step:g} s, {args.algorithm}", changed, replaced)
    with _drawer(args) as drawer:
        def ended(run, status: str) -> None:  # the loop has ended: the figures are drawn as the results are written
            if drawer is not None and _figures_wanted(run, status) and not STOP.requested:
                drawer.draw(run.result, out, title=title, waypoints=None if mission is None else mission.table.rows)

        progress = _Progress(system.start_time, stop, enabled=not args.no_progress)
        try:
            outcome = simulate(system, RunSettings(step=step, stop_time=stop, algorithm=args.algorithm,
                                                   **interface_settings(args)), out=out,
                               stop=STOP, progress=progress, announce=_announce, ended=ended)
        finally:
            progress.close()
        run, results_path = outcome.run, outcome.results_path
        record = provenance(argv=args.argv, started=started, ended=now(), system=system_path, system_note=note,
                            parameters=parameters, replacements=replaced, algorithm=args.algorithm, step=step,
                            stop_time=stop, model_exchange=outcome.model_exchange)
        if mission is not None:
            record["mission"] = mission.table.provenance(mission.trajectory)
        write_summary(summary_record(outcome.summary, status=outcome.status, error=outcome.error, provenance=record),
                      out / "summary.json")
        figures = _figures_wanted(run, outcome.status)
        drawn: list[Path] = []
        if drawer is not None:
            drawn = drawer.wait(stop=lambda: STOP.requested)
        if outcome.status == COMPLETED and STOP.requested:  # a stop request after the last communication point
            _stopped_while_writing(outcome.summary, record, out, STOP.signum, drawn if not args.no_plot and figures
                                   else None)
        if outcome.status == INTERRUPTED:
            detail = "; the FMU's whole log in summary.json" if outcome.brief != outcome.error else ""
            raise Interrupted(f"{outcome.brief}; results up to there in {results_path}, summary.json says "
                              f"\"status\": \"interrupted\"{detail}", outcome.signum)
        if outcome.status == FAILED:
            detail = "; the full message in summary.json" if outcome.brief != outcome.error else ""
            raise CosimError(f"{outcome.brief} (rows up to the failure in {results_path.name}{detail})")
        what = system.name if table is None else f"the mission {args.waypoints}"
        print(f"co-simulated {what}: {run.steps} steps of {step:g} s ({args.algorithm}); results in {out}")
        if not outcome.tracking:
            print(f"  no metrics or figures: the system has no {', '.join(outcome.missing)}")
        else:
            if outcome.streamed and not args.no_plot:
                print(f"  no figures: the {outcome.plan.rows} rows were streamed to disk, not kept in memory")
            _print_summary(outcome.summary)
        return 0


def _drawer(args) -> FigureDrawer | nullcontext:
    """The process that draws the figures (forked now, it imports matplotlib while the loop
    runs), or nothing with ``--no-plot``."""
    return nullcontext() if args.no_plot else FigureDrawer()


def _figures_wanted(run, status: str) -> bool:
    """Whether a run has figures to draw: it completed, with the spiral's columns, in memory
    (not streamed to disk)."""
    return (status == COMPLETED and not missing_tracking_columns(run.columns) and run.results_path is None
            and len(run.result) > 1)


def _stopped_while_writing(metrics, record, out: Path, signum: int, drawn: Sequence[Path] | None) -> None:
    """A stop requested after the last communication point, while the outputs were written:
    ``summary.json`` says so (the results and the metrics are complete; the figures not among
    ``drawn`` were not drawn, None: none were asked for), and :class:`Interrupted` ends the
    command with the signal's status."""
    undrawn: list[str] = []
    if drawn is not None:
        from cosim.spiral.figures import FIGURE_FILES

        undrawn = [name for name in FIGURE_FILES if out / name not in drawn]
    error = (f"interrupted by signal {signal_name(signum)} after the last communication point, while the "
             f"outputs were written: results.csv and the metrics are complete"
             + (f"; not drawn: {', '.join(undrawn)}" if undrawn else ""))
    write_summary(summary_record(metrics, status=INTERRUPTED, error=error, provenance=record), out / "summary.json")
    raise Interrupted(f"{error}; summary.json says \"status\": \"interrupted\"", signum)


def _announce(prepared: PreparedRun) -> None:
    """Say on stderr, before the run, that its rows go to the disk as it runs."""
    if prepared.plan.stream:
        print(f"streaming the results to {prepared.results_path} as the run goes: {prepared.plan.describe()}",
              file=sys.stderr)


def _start_values(system) -> dict[str, object]:
    """{"component.variable": start value in the FMU} of every variable with one."""
    return {f"{name}.{variable}": value for name, interface in system.interfaces.items()
            for variable, value in interface.start_values.items()}


def cmd_continuous(args) -> int:
    """``auv-cosim reference``: the continuous-time run."""
    _check_seconds(args)
    if args.stop_time is not None:  # a mission's default stop time is known once it is planned
        check_continuous_size(args.stop_time, args.step)
    out = check_output_dir(args.out, create=False)
    with FolderLock(out, "reference"):  # one command writes a folder at a time
        return _reference(args, out)


def _reference(args, out: Path) -> int:
    from cosim.spiral.continuous import (MISSION_PARAMETER_KINDS, MISSION_PARAMETER_TABLES,  # scipy
                                         PARAMETER_KINDS, PARAMETER_TABLES)

    started = now()
    table = missions.read_table(args.waypoints)
    tables, kinds = (PARAMETER_TABLES, PARAMETER_KINDS) if table is None else \
        (MISSION_PARAMETER_TABLES, MISSION_PARAMETER_KINDS)
    bindings = typed_parameters(split_assignments(args.param), kinds)
    defaults = {f"{component}.{row[0]}": row[1] for component, rows in tables.items() for row in rows}
    changed = _changed(bindings, {**defaults, **(NOMINAL_BINDINGS if table is None else {})})
    trajectory, stop, given = None, args.stop_time, bindings
    if table is not None:  # planned, and refused when infeasible, before anything runs
        bindings, trajectory = missions.continuous_mission(table, bindings, defaults)
        stop = stop if stop is not None else default_stop_time(trajectory, args.step)
    stop = stop if stop is not None else DEFAULT_STOP_TIME
    remove_temporaries(out, older_than_s=STALE_TEMPORARY_S)
    with _drawer(args) as drawer:
        progress = _Progress(0.0, stop, enabled=not args.no_progress)
        try:
            result, error, metrics = continuous(bindings, stop_time=stop, step=args.step, mission=table is not None,
                                                progress=progress)
        finally:
            progress.close()
        record = provenance(argv=args.argv, started=started, ended=now(), parameters=given,
                            algorithm=metrics["algorithm"], step=args.step, stop_time=stop)
        if table is not None:
            record["mission"] = table.provenance(trajectory)
        figures = drawer is not None and error is None and len(result) > 1
        since = time.time_ns()
        try:
            if figures:  # drawn while the results are written
                drawer.draw(result, out, title=_title("continuous-time reference", changed),
                            waypoints=None if table is None else table.rows)
            write_csv(result, out / RESULTS_FILE)
            write_summary(summary_record(metrics, status=COMPLETED if error is None else FAILED, error=error,
                                         provenance=record), out / "summary.json")
            if figures:
                drawer.wait()
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (see main), once the results were written
            if error is not None or not made_since(out / RESULTS_FILE, since):
                if drawer is not None:
                    drawer.abort()
                raise
            _stopped_while_writing(metrics, record, out, STOP.signum or signal.SIGINT,
                                   drawer.abort() if figures else None)
    if error is not None:
        raise CosimError(f"{error} (results so far in {out / 'results.csv'})")
    what = "" if table is None else f" of the mission {args.waypoints}"
    print(f"continuous-time reference{what} (solve_ivp RK45): results in {out}")
    _print_summary(metrics)
    return 0


def cmd_validate(args) -> int:
    failed = 0
    for path in args.files:
        found = ""  # what a cross-check measured
        if not path.exists():
            problems = [f"no such file: {path}"]
        elif path.is_dir():
            checked = check_cross_check(path)
            problems, found = checked.problems, checked.measured()
        elif path.suffix.lower() == ".fmu":
            problems = fmu_file_problems(path)
            if not problems:  # what a run does first: instantiate and initialize with the FMU's own values
                problems = initialization_problems(path)
        else:
            try:
                system = read_system(path).with_interfaces()
                problems = check_system(system, validate_fmus=True) + unsupported(system, system.start_time)
            except CosimError as exc:
                problems = [str(exc)]
        if problems:
            failed += 1
            print(f"{path}: {len(problems)} problem(s)")
            for p in problems:
                print(f"  - {p}")
        else:
            print(f"{path}: valid" + (f" ({found})" if found else ""))
    return 1 if failed else 0


COMMANDS = {"build": cmd_build, "run": cmd_run, "reference": cmd_continuous, "validate": cmd_validate,
            **sweep_cli.COMMANDS, **missions.COMMANDS}


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"auv-cosim: warning: {message}", file=sys.stderr if file is None else file)


class Interrupted(CosimError):
    """A command stopped by a signal; ``signum`` gives its exit status (130 for SIGINT)."""

    def __init__(self, message: str, signum: int | None) -> None:
        super().__init__(message)
        self.signum = signum or signal.SIGINT


def _sigterm_as_keyboard_interrupt(signum, frame):
    STOP.request(signum)
    raise KeyboardInterrupt(signal_name(signum))


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser().parse_args(argv)
    except KeyboardInterrupt:
        print("auv-cosim: interrupted by signal SIGINT before the command started; nothing was written",
              file=sys.stderr)
        return exit_status(signal.SIGINT)
    args.argv = argv
    command = args.command
    try:
        if command == "run":  # a signal stops the co-simulation at the next communication point
            with stop_on_signals(), warnings.catch_warnings():
                warnings.showwarning = _show_warning
                return COMMANDS[command](args)
        STOP.clear()
        main_thread = threading.current_thread() is threading.main_thread()
        previous = {signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler),
                    signal.SIGTERM: signal.signal(signal.SIGTERM, _sigterm_as_keyboard_interrupt)} \
            if main_thread else {}
        try:
            with warnings.catch_warnings():
                warnings.showwarning = _show_warning
                code = COMMANDS[command](args)
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
        return exit_status(STOP.signum) if code == exit_status(signal.SIGINT) and STOP.requested else code
    except Interrupted as exc:
        print(f"auv-cosim {command}: {exc}", file=sys.stderr)
        return exit_status(exc.signum)
    except KeyboardInterrupt:
        signum = STOP.signum or signal.SIGINT
        print(f"auv-cosim {command}: interrupted by signal {signal_name(signum)}; the outputs already "
              f"written are complete, the others were not written", file=sys.stderr)
        return exit_status(signum)
    except (CosimError, ValueError, OSError) as exc:
        lines = str(exc).strip().splitlines() or [type(exc).__name__]
        print(f"auv-cosim {command}: error: {lines[0]}", file=sys.stderr)
        for line in lines[1:]:
            print(f"  {line}", file=sys.stderr)
        return 1


def console() -> None:
    """The ``auv-cosim`` program: :func:`main` on ``sys.argv``, then the exit.

    Before it exits, the objects the command made are frozen out of the garbage collector
    (``gc.freeze``): the interpreter's last collection then skips them, which saves the 0.2 to
    0.3 s that a collection over Dask's, pyarrow's and matplotlib's objects takes. Every output
    is closed, synced and renamed into place by then; the exit handlers (``atexit``) still run,
    and a Ctrl-C no longer interrupts them.
    """
    try:
        code = main()
    except KeyboardInterrupt:  # outside a command (while it starts or ends): nothing half-written
        signum = STOP.signum or signal.SIGINT
        print(f"auv-cosim: interrupted by signal {signal_name(signum)}", file=sys.stderr)
        code = exit_status(signum)
    # the command is over and its outputs are in place: a Ctrl-C from here on interrupts nothing
    # (it would only print a traceback from the exit handlers)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    console()

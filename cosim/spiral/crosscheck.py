"""FMI cross-check folders for the project's FMUs, and the check that they reproduce.

:func:`write_cross_check` writes, for the FMUs of a spiral build folder,
``cross-check/<ModelName>/`` with the FMU, ``_in.csv``, ``_ref.csv``, ``_ref.opt`` and a
``ReadMe.md``; :func:`check_cross_check` simulates such a folder with FMPy and compares it as
FMPy's cross-check tools do. How the references are made: ``docs/third-party-masters.md``,
"The FMI cross-check folders".
"""

from __future__ import annotations

import shutil
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import read_model_description, simulate_fmu
from fmpy.cross_check import validate_result as validate_submitted_result
from fmpy.cross_check.validate_vendor_repo import read_csv as read_cross_check_csv
from fmpy.model_description import ModelDescription
from fmpy.util import read_ref_opt_file, validate_result
from cosim.build.python_fmus import BuildError, build_fmu, built_start_values

from cosim.files import atomic_path, atomic_write, staged_files
from cosim.engine.fmi import RealBuffer, extracted, instance_for
from cosim.engine.master import Master, RunSettings, step_count
from cosim.engine.results import from_arrays, write_csv
from cosim.engine.system import System
from cosim.errors import CosimError
from cosim.spiral.scenario import DEFAULT_STEP, spiral_system

CROSS_CHECK_DIR = "cross-check"

#: Outputs that vary but stay below this magnitude throughout (round-off noise, such as the
#: roll rate on the spiral, ~1e-17 rad/s) are left out of a reference: FMPy's band around a
#: signal is 10 % of its range, narrower than the round-off another importer's arithmetic adds.
ROUND_OFF = 1e-12

#: Size limits of ``fmpy.cross_check.validate_vendor_repo`` (bytes).
MAX_CSV_BYTES = 1_000_000
MAX_FMU_BYTES = 10_000_000


class CrossCheckError(CosimError, RuntimeError):
    """The cross-check artefacts could not be written; the message says which and why."""


@dataclass(frozen=True)
class CrossCheckSettings:
    """The experiment of the cross-check run (the ``_ref.opt`` of every folder).

    60 s of the spiral at the default communication step covers the transient of the
    controller; 1201 rows keep the controller's 22-column ``_in.csv`` below the rules'
    1 MB limit. ``RelTol`` is required by the rules; the FMUs integrate with a fixed step
    and do not use it.
    """

    start_time: float = 0.0
    stop_time: float = 60.0
    step: float = DEFAULT_STEP
    rel_tol: float = 1e-6


@dataclass(frozen=True)
class CrossCheckFolder:
    """One written folder: where, which files, and how the reference relates to the co-simulation."""

    model_name: str
    folder: Path
    fmu: Path
    reference: Path
    options: Path
    readme: Path
    inputs: Path | None
    #: largest |reference - co-simulation output| over the reference's variables
    deviation_from_cosimulation: float


@dataclass
class CrossCheckResult:
    """What :func:`check_cross_check` found for one folder."""

    model_name: str
    problems: list[str] = field(default_factory=list)
    #: fraction of the result's samples outside the reference band (``fmpy.util.validate_result``)
    rel_out: float | None = None
    #: largest |FMPy result - reference| at the reference's time points, if both have the same grid
    max_abs_difference: float | None = None

    @property
    def passed(self) -> bool:
        return not self.problems

    def measured(self) -> str:
        """What the comparison with the reference measured, in words."""
        parts = []
        if self.rel_out is not None:
            parts.append(f"{100 * self.rel_out:.1f} % of FMPy's samples outside the reference's band")
        if self.max_abs_difference is not None:
            parts.append(f"largest |FMPy - reference| {self.max_abs_difference:.3g} over the outputs")
        return "; ".join(parts) or "nothing compared"


# ================================================================================= writing


def write_cross_check(fmu_dir: Path, out_dir: Path | None = None,
                      settings: CrossCheckSettings = CrossCheckSettings()) -> dict[str, CrossCheckFolder]:
    """Write ``out_dir/<ModelName>/`` (default ``fmu_dir/cross-check``) for the three FMUs of
    the spiral build folder ``fmu_dir``; see the module documentation for what is written."""
    fmu_dir = Path(fmu_dir)
    out_dir = Path(out_dir) if out_dir is not None else fmu_dir / CROSS_CHECK_DIR
    system = spiral_system(fmu_dir)
    run = Master(system, RunSettings(step=settings.step, stop_time=settings.stop_time,
                                     start_time=settings.start_time)).run()
    result = run.result
    written = {}
    for component in system.components:
        path = system.source_path(component.name)
        md = read_model_description(str(path))
        written[md.modelName] = _write_folder(system, component.name, md, result, out_dir, settings)
    return written


def _write_folder(system: System, name: str, md: ModelDescription, result: np.ndarray, out_dir: Path,
                  settings: CrossCheckSettings) -> CrossCheckFolder:
    model = md.modelName
    folder = out_dir / model
    folder.mkdir(parents=True, exist_ok=True)
    fmu = _fmu_copy(system, name, md, folder)

    drivers = {c.end_variable: f"{c.start_component}.{c.start_variable}"
               for c in system.connections if c.end_component == name}
    input_names = [v.name for v in md.modelVariables if v.causality == "input"]
    missing = [n for n in input_names if n not in drivers]
    if missing:
        raise CrossCheckError(f"component '{name}': inputs {missing} are not connected in the spiral system")
    time = result["time"]
    inputs = from_arrays(time, {n: result[drivers[n]] for n in input_names}) if input_names else None

    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    replayed = replay(fmu, inputs, outputs, settings, component=name)
    noise = [n for n in outputs
             if np.abs(replayed[n]).max() < ROUND_OFF and replayed[n].min() != replayed[n].max()]
    outputs = [n for n in outputs if n not in noise]
    reference = from_arrays(replayed["time"], {n: replayed[n] for n in outputs})
    deviation = np.max([np.abs(reference[n] - result[f"{name}.{n}"]) for n in outputs], axis=0)

    in_path = write_csv(inputs, folder / f"{model}_in.csv") if input_names else None
    ref_path = write_csv(reference, folder / f"{model}_ref.csv")
    opt_path = atomic_write(folder / f"{model}_ref.opt",
                            f"StartTime, {settings.start_time!r}\nStopTime, {settings.stop_time!r}\n"
                            f"StepSize, {settings.step!r}\nRelTol, {settings.rel_tol!r}\n")
    readme = atomic_write(folder / "ReadMe.md",
                          _readme(system, name, md, input_names, drivers, outputs, noise, time, deviation, settings))
    return CrossCheckFolder(model, folder, fmu, ref_path, opt_path, readme, in_path, float(deviation.max()))


def _fmu_copy(system: System, name: str, md: ModelDescription, folder: Path) -> Path:
    """The FMU in the folder: a copy, or rebuilt with the system's bindings as defaults."""
    source = system.source_path(name)
    bindings = dict(system.component(name).parameters)
    target = folder / f"{md.modelName}.fmu"
    if not bindings:
        with atomic_path(target) as temporary:
            shutil.copy2(source, temporary)
        return target
    version = int(md.fmiVersion.split(".")[0])
    try:
        with staged_files(folder) as staging:
            built = build_fmu(md.modelName, staging, {**built_start_values(source), **bindings}, fmi_version=version)
        return folder / built.name
    except BuildError as exc:
        raise CrossCheckError(f"component '{name}': {exc}") from exc


def replay(fmu: Path, inputs: np.ndarray | None, outputs: Sequence[str],
           settings: CrossCheckSettings, *, component: str = "fmu") -> np.ndarray:
    """Step one FMU alone with the cross-check importers' protocol (module doc, item 3).

    ``inputs`` is a result (``time`` first) sampled at the communication points, or ``None``;
    returns the outputs at t0 and after every step as a result.
    """
    n = step_count(settings.start_time, settings.stop_time, settings.step)
    inst = instance_for(component, fmu)
    vr = {v.name: v.valueReference for v in inst.md.modelVariables}
    input_names = [] if inputs is None else list(inputs.dtype.names[1:])
    if not input_names:
        inputs = None
    in_buf = RealBuffer([vr[v] for v in input_names])
    out_buf = RealBuffer([vr[v] for v in outputs])
    table = None if inputs is None else np.column_stack([inputs[v] for v in input_names])
    rows = np.empty((n + 1, len(outputs)))
    t0, h = settings.start_time, settings.step
    try:
        inst.instantiate()
        inst.setup_experiment(t0, settings.stop_time)
        inst.enter_initialization_mode()
        if table is not None:
            in_buf.values[:] = table[0]
            inst.set(in_buf)
        inst.exit_initialization_mode()
        inst.get(out_buf)
        rows[0] = out_buf.values
        for k in range(n):
            if table is not None:
                in_buf.values[:] = table[k]
                inst.set(in_buf)
            inst.do_step(t0 + k * h, h)
            inst.get(out_buf)
            rows[k + 1] = out_buf.values
    finally:
        inst.terminate_and_free()
    time = t0 + np.arange(n + 1) * h
    return from_arrays(time, {v: rows[:, i] for i, v in enumerate(outputs)})


def _readme(system: System, name: str, md: ModelDescription, input_names: Sequence[str],
            drivers: Mapping[str, str], outputs: Sequence[str], noise: Sequence[str],
            time: np.ndarray, deviation: np.ndarray,
            settings: CrossCheckSettings) -> str:
    model = md.modelName
    bindings = dict(system.component(name).parameters)
    n = step_count(settings.start_time, settings.stop_time, settings.step)
    lines = [
        f"# {model} (FMI {md.fmiVersion} co-simulation)",
        "",
        f"{md.description or model}.",
        "",
        f"Exported by {md.generationTool or 'auv-cosim'} for auv-cosim; the FMU embeds the host's "
        "Python 3 with numpy (a non-Python importer needs libpython preloaded, see the project's "
        "README, \"Using the FMUs in other tools\").",
        "",
        "## How the reference was produced",
        "",
        f"1. The spiral scenario (components plant, controller, reference) was co-simulated by the "
        f"auv-cosim master, Gauss-Seidel exchange, communication step {settings.step!r} s, "
        f"from {settings.start_time!r} s to {settings.stop_time!r} s ({n} steps).",
    ]
    if input_names:
        sources = sorted({drivers[v].split(".", 1)[0] for v in input_names})
        lines.append(
            f"2. `{model}_in.csv` holds what the inputs of `{name}` received in that run at every "
            f"communication point (from {', '.join(f'`{s}`' for s in sources)}). The FMU holds its "
            "inputs over a step (zero-order hold); simulate with the `_ref.opt` StepSize so that "
            "the inputs are sampled at the same points.")
    else:
        lines.append(f"2. {model} has no inputs.")
    lines += [
        f"3. `{model}_ref.csv` is the FMU stepped alone by the auv-cosim FMI layer as FMPy and the "
        "FMI Compliance Checker step a co-simulation FMU: set the inputs of t_k, doStep(t_k, h), "
        "read the outputs at t_k + h. Variables: " + ", ".join(f"`{v}`" for v in outputs) + "."
        + (f" Left out: {', '.join(f'`{v}`' for v in noise)}, below {ROUND_OFF:g} throughout: round-off "
           "noise, narrower than the comparison's band can hold." if noise else ""),
        f"   Largest difference to the same outputs in the co-simulation: {_deviation_text(time, deviation)}",
    ]
    if bindings:
        values = ", ".join(f"{k} = {v!r}" for k, v in bindings.items())
        lines.append(f"4. The scenario's parameter values ({values}) are this FMU's parameter "
                     "defaults, since a cross-check run sets no parameters.")
    lines += [
        "",
        f"`{model}_ref.opt`: StartTime, StopTime, StepSize and RelTol of the run; the FMU "
        "integrates with a fixed internal step and does not use RelTol.",
        "",
        "Check: `auv-cosim validate <this folder>` simulates the FMU with `fmpy.simulate_fmu` "
        + (f"on `{model}_in.csv` and " if input_names else "with ")
        + "the `_ref.opt` settings and compares the result with `fmpy.util.validate_result` and "
        "`fmpy.cross_check.validate_result`.",
        "",
    ]
    return "\n".join(lines)


def _deviation_text(time: np.ndarray, deviation: np.ndarray) -> str:
    worst = int(np.argmax(deviation))
    if deviation[worst] == 0:
        return "0 (identical)."
    late = deviation[time >= 0.5 * (time[0] + time[-1])].max()
    return (f"{deviation[worst]:.3g} at t = {time[worst]:.6g} s, {late:.3g} over the second half of the "
            "run (the FMU has direct feedthrough: the co-simulation read its outputs after setting the "
            "inputs of the same time point).")


# ================================================================================ checking


def check_cross_check(folder: Path) -> CrossCheckResult:
    """Simulate the FMU of a cross-check folder with FMPy and compare with its reference.

    Every problem found goes into the result (``passed`` is true when there is none).
    """
    folder = Path(folder)
    model = folder.name
    report = CrossCheckResult(model)
    problems = report.problems
    fmu = folder / f"{model}.fmu"
    if not fmu.is_file():
        inside = sorted(child.name for child in folder.iterdir()
                        if child.is_dir() and (child / f"{child.name}.fmu").is_file())
        expected = (f"a cross-check folder <ModelName>/ holds <ModelName>.fmu, <ModelName>_ref.csv and "
                    f"<ModelName>_ref.opt: {fmu.name} is not in {folder}")
        if inside:
            expected += (f"; it holds the cross-check folders {', '.join(f'{n}/' for n in inside)}: validate "
                         f"those (auv-cosim validate {folder / '*'}/)")
        problems.append(expected)
        return report
    for path in folder.iterdir():
        limit = MAX_FMU_BYTES if path.suffix == ".fmu" else MAX_CSV_BYTES
        if path.is_file() and path.stat().st_size > limit:
            problems.append(f"{path.name} is larger than {limit / 1e6:g} MB ({path.stat().st_size / 1e6:.2f} MB)")
    try:
        md = read_model_description(str(fmu), validate=True)
    except Exception as exc:
        problems.append(f"{fmu.name}: invalid model description: {exc}")
        return report
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    try:
        opts = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    except Exception as exc:
        problems.append(f"{model}_ref.opt: {exc}")
        return report
    start, stop, step = opts["StartTime"], opts["StopTime"], opts["StepSize"]

    signals = None
    if inputs:
        in_path = folder / f"{model}_in.csv"
        try:
            signals = read_cross_check_csv(str(in_path), variable_names=inputs)
        except Exception as exc:
            problems.append(f"{in_path.name}: {exc}")
            return report
        absent = sorted(set(inputs) - set(signals.dtype.names[1:]))
        if absent:
            problems.append(f"{in_path.name} lacks the input(s) {absent}")
    try:
        reference = read_cross_check_csv(str(folder / f"{model}_ref.csv"), variable_names=outputs)
    except Exception as exc:
        problems.append(f"{model}_ref.csv: {exc}")
        return report
    t_ref = reference[reference.dtype.names[0]]
    if t_ref[0] > start or t_ref[-1] < stop:
        problems.append(f"{model}_ref.csv covers {t_ref[0]!r} s to {t_ref[-1]!r} s, not StartTime "
                        f"{start!r} s to StopTime {stop!r} s")
    if problems:
        return report

    unzipdir = extracted(fmu)
    try:
        result = simulate_fmu(
            str(unzipdir), validate=False, start_time=start, stop_time=stop, step_size=step,
            output_interval=step if step > 0 else None, relative_tolerance=opts["RelTol"],
            input=signals, output=list(reference.dtype.names[1:]),
        )
    except Exception as exc:
        problems.append(f"fmpy.simulate_fmu failed: {exc}")
        return report

    report.rel_out = float(validate_result(result=result, reference=reference, stop_time=stop))
    if report.rel_out > 0:
        problems.append(f"fmpy.util.validate_result: {100 * report.rel_out:.1f} % of the samples of the "
                        f"worst variable lie outside the band around {model}_ref.csv")
    with warnings.catch_warnings():  # fmpy.cross_check imports from scipy.ndimage.filters
        warnings.simplefilter("ignore", DeprecationWarning)
        verdict = validate_submitted_result(result=result, reference=reference, t_start=start, t_stop=stop)
    if verdict is not None:
        problems.append(f"fmpy.cross_check.validate_result: {verdict}")
    if len(result) == len(reference) and np.array_equal(result["time"], t_ref):
        report.max_abs_difference = max(
            (float(np.abs(result[n] - reference[n]).max()) for n in reference.dtype.names[1:]), default=0.0)
    return report


__all__ = [
    "CROSS_CHECK_DIR", "CrossCheckError", "CrossCheckFolder", "CrossCheckResult", "CrossCheckSettings",
    "check_cross_check", "replay", "write_cross_check",
]

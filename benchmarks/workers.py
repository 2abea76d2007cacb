"""One timed co-simulation loop per call, run in a fresh process by ``benchmarks/run.py``.

``python benchmarks/workers.py KIND SSP STEP STOP REPEATS [--stream FILE] [--uncompensated] [--param NAME=VALUE ...]``
prints a JSON object ``{"loop_s": [...], "steps": n, "max_rss_kb": ...}``. KIND is ``master``,
``master-jacobi``, ``direct`` (the pure objects, no FMI, the law at the sample instants),
``direct-compensated`` (the same with the controller's sampling compensation), ``libcosim`` or
``ecos``. ``--uncompensated`` runs the master with ``controller.compensate_sampling = false``;
``--param component.variable=VALUE`` (repeatable; ``true``/``false`` for a Boolean) binds a
parameter of the master's system (``controller.current_estimation=false``, say).
Only the stepping loop is timed: loading, instantiation and initialization are not.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from pathlib import Path

NANOSECONDS = 1_000_000_000


def time_master(ssp: str, step: float, stop: float, algorithm: str, stream: str | None,
                compensate: bool = True, bindings: dict | None = None) -> tuple[float, int]:
    from cosim.engine.master import Master, RunSettings
    from cosim.ssp.archive import read_system

    settings = RunSettings(step=step, stop_time=stop, algorithm=algorithm,
                           stream_to=Path(stream) if stream else None)
    system = read_system(ssp)
    if not compensate:
        system = system.with_parameters({"controller.compensate_sampling": False})
    if bindings:
        system = system.with_parameters(bindings)
    run = Master(system, settings).run()
    return run.wall_time_s, run.steps


def time_direct(ssp: str, step: float, stop: float) -> tuple[float, int]:
    """The limit for this Python code: the spiral's pure objects stepped exactly as the
    Gauss-Seidel master steps the FMUs (controller output from the state and reference at t_k,
    then plant and filters integrated over the step with it held), recording the same 32
    values per step into a preallocated array, with no FMI in between."""
    import numpy as np

    from auv_model import AUVModel
    from auv_model.integrators import rk4_steps
    from controller import BacksteppingController, Spiral
    from cosim.spiral.scenario import NOMINAL_BINDINGS

    plant, law, spiral = AUVModel(), BacksteppingController(), Spiral()
    x = [NOMINAL_BINDINGS.get(f"plant.eta0.{c}", 0.0) for c in ("x", "y", "z", "phi", "theta", "psi")] + [0.0] * 6
    p, v, _ = spiral.evaluate(0.0)
    z = law.initial_filter_state(x[:6], x[6:], p, v)
    n = round(stop / step)
    rows = np.empty((n + 1, 33))
    derivative, advance = plant.derivative_list, law.advance_filters
    feedforward = law.params.feedforward  # the filters fed the commands' rates, as the FMU's are
    started = time.perf_counter()
    for k in range(n + 1):
        t = k * step
        ref = spiral.evaluate(t)
        out = law.evaluate(x[:6], x[6:], *ref, z)
        rates = out.command_rate if feedforward else None
        rows[k] = (t, *x, *out.tau, out.u_d, out.theta_d, out.psi_d, out.q_d, out.r_d, *out.e, *ref[0], *ref[1], *ref[2])
        if k == n:
            break
        tau, cmd = out.tau, (out.theta_d, out.psi_d, out.u_d)
        x = rk4_steps(lambda _t, s: derivative(s, tau), t, x, step, step)
        z = advance(z, *cmd, step, rates)
    return time.perf_counter() - started, n


def time_direct_compensated(ssp: str, step: float, stop: float) -> tuple[float, int]:
    """:func:`time_direct` with the controller as the FMU runs it with its sampling
    compensation (controller.sampling.DigitalController)."""
    import numpy as np

    from auv_model import AUVModel
    from auv_model.integrators import rk4_steps
    from controller import BacksteppingController, Spiral
    from controller.sampling import DigitalController
    from cosim.spiral.scenario import NOMINAL_BINDINGS

    plant, spiral = AUVModel(), Spiral()
    ctrl = DigitalController(BacksteppingController())
    x = [NOMINAL_BINDINGS.get(f"plant.eta0.{c}", 0.0) for c in ("x", "y", "z", "phi", "theta", "psi")] + [0.0] * 6
    n = round(stop / step)
    rows = np.empty((n + 1, 33))
    derivative = plant.derivative_list
    started = time.perf_counter()
    for k in range(n + 1):
        t = k * step
        ref = spiral.evaluate(t)
        given = ctrl.output(t, x[:6], x[6:], *ref)
        out = given[1]
        rows[k] = (t, *x, *out.tau, out.u_d, out.theta_d, out.psi_d, out.q_d, out.r_d, *out.e, *ref[0], *ref[1], *ref[2])
        if k == n:
            break
        tau = out.tau
        x = rk4_steps(lambda _t, s: derivative(s, tau), t, x, step, step)
        ctrl.step(step, given)
    return time.perf_counter() - started, n


def time_libcosim(ssp: str, step: float, stop: float) -> tuple[float, int]:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    h = round(step * NANOSECONDS)
    execution = CosimExecution.from_ssp_file(ssp, step_size=h)
    execution.add_observer(CosimObserver.create_last_value())
    execution.step(1)  # initialization happens here, outside the timed loop
    n = round(stop / step)
    started = time.perf_counter()
    execution.simulate_until(n * h)
    return time.perf_counter() - started, n - 1


def time_ecos(ssp: str, step: float, stop: float) -> tuple[float, int]:
    saved = os.environ.get("PATH")
    import ecospy

    if saved is not None:
        os.environ["PATH"] = saved
    from cosim.ssp.archive import PARAMETER_SET_NAME

    ecospy.EcosLib.set_log_level("err")
    simulation = ecospy.EcosSimulation(step_size=step, ssp_path=ssp)
    simulation.init(0.0, PARAMETER_SET_NAME)
    n = round(stop / step)
    started = time.perf_counter()
    simulation.step(n)
    elapsed = time.perf_counter() - started
    simulation.terminate()
    simulation.free()
    return elapsed, n


def _binding(text: str) -> tuple[str, object]:
    """``controller.integral_action=false`` -> ("controller.integral_action", False); numbers as floats."""
    name, _, value = text.partition("=")
    if value.lower() in ("true", "false"):
        return name, value.lower() == "true"
    return name, float(value)


def main(argv: list[str]) -> int:
    kind, ssp, step, stop, repeats = argv[0], argv[1], float(argv[2]), float(argv[3]), int(argv[4])
    stream = argv[argv.index("--stream") + 1] if "--stream" in argv else None
    bindings = dict(_binding(argv[i + 1]) for i, a in enumerate(argv) if a == "--param")
    loops, steps = [], 0
    for _ in range(repeats):
        if kind in ("master", "master-jacobi"):
            elapsed, steps = time_master(ssp, step, stop, "jacobi" if kind == "master-jacobi" else "gauss-seidel", stream,
                                         "--uncompensated" not in argv, bindings)
        elif kind == "direct":
            elapsed, steps = time_direct(ssp, step, stop)
        elif kind == "direct-compensated":
            elapsed, steps = time_direct_compensated(ssp, step, stop)
        elif kind == "libcosim":
            elapsed, steps = time_libcosim(ssp, step, stop)
        elif kind == "ecos":
            elapsed, steps = time_ecos(ssp, step, stop)
        else:
            raise SystemExit(f"unknown kind {kind!r}")
        loops.append(elapsed)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"loop_s": loops, "steps": steps, "max_rss_kb": rss}), flush=True)
    sys.stdout.flush()
    os._exit(0)  # third-party runtimes may crash in their own exit handlers; the figures are out


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    raise SystemExit(main(sys.argv[1:]))

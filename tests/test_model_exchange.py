"""The master runs model-exchange components: the native plant (and the Python plant, when its FMU
offers model exchange) integrated between communication points by RK4 substeps or scipy's RK45,
in the compiled loop and the Python loop, against the co-simulation plant in the spiral; the
interface chosen per component (``RunSettings.interfaces``, ``--interface``) and recorded; what
cannot run is refused with the reason."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.build.native_plant import build_native_plant, native_compiler_available
from cosim.cli import main
from cosim.engine.fmi import CO_SIMULATION, MODEL_EXCHANGE
from cosim.engine.master import CompiledLoopWarning, Master, RunSettings
from cosim.engine.model_exchange import RK45, Integration, interface_problems
from cosim.errors import CosimError, SystemCheckError
from cosim.spiral.scenario import spiral_system
from cosim.spiral.summary import error_norm

pytestmark = pytest.mark.skipif(not native_compiler_available(), reason="no C compiler (gcc) on the PATH")

H, STOP = 0.05, 300.0


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    root = tmp_path_factory.mktemp("model_exchange")
    return {v: build_native_plant(root / f"fmi{v}", fmi_version=v) for v in (2, 3)}


@pytest.fixture(scope="module")
def system(fmu_dir, native):
    """The spiral with the native plant (FMI 2.0), which offers both interfaces."""
    return spiral_system(fmu_dir).replace_component("plant", native[2])


def run(system, **settings):
    result = Master(system, RunSettings(step=H, stop_time=settings.pop("stop_time", STOP), **settings)).run()
    assert result.completed, result.error
    return result


def positions(run):
    return np.column_stack([run.result[f"plant.eta.{c}"] for c in "xyz"])


@pytest.fixture(scope="module")
def co_simulation(system):
    return run(system)


def test_rk4_with_the_plants_own_substep_retraces_the_co_simulation_plant_to_the_last_bit(system, co_simulation):
    """RK4 in 0.05-s substeps is what the co-simulation plant does in a step of 0.05 s (still water:
    the same operations on the same numbers), here done by the master through fmi2GetDerivatives."""
    me = run(system, interfaces={"plant": "me"}, integration=Integration(substep=H))
    assert me.loop == "compiled"
    assert np.array_equal(positions(me), positions(co_simulation))
    assert np.array_equal(me.result["controller.tau.X"], co_simulation.result["controller.tau.X"])


@pytest.mark.slow
def test_the_model_exchange_plant_tracks_the_spiral_like_the_co_simulation_plant(system, co_simulation):
    """The default RK4 (substeps of 0.01 s) and RK45 at its default tolerance: the tracking error
    within 1e-4 m of the co-simulation plant's at every point. Measured (max position difference
    over 300 s): RK4 7.0e-8 m, RK45 (1e-8) 1.5e-9 m from a fine RK4 solution."""
    cs_error = error_norm(co_simulation.result)
    for integration, bound in ((Integration(), 1e-6), (Integration(solver=RK45), 1e-6)):
        with pytest.warns(CompiledLoopWarning) if integration.solver == RK45 else _no_warning():
            me = run(system, interfaces={"plant": "me"}, integration=integration)
        difference = np.abs(positions(me) - positions(co_simulation)).max()
        assert 0.0 < difference < bound, integration
        assert np.abs(error_norm(me.result) - cs_error).max() < 1e-4
        assert error_norm(me.result)[-1] < 1e-5  # it tracks: 2.6e-6 m at 300 s, as the co-simulation plant
        assert me.loop == ("python" if integration.solver == RK45 else "compiled")


class _no_warning:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_the_compiled_and_the_python_loop_integrate_alike(system):
    compiled = run(system, interfaces={"plant": "me"}, stop_time=20.0)
    python = Master(system, RunSettings(step=H, stop_time=20.0, interfaces={"plant": "me"}),
                    compiled_loop=False).run()
    assert (compiled.loop, python.loop) == ("compiled", "python")
    assert np.array_equal(positions(compiled), positions(python))


def test_rk4_converges_at_fourth_order_and_rk45_meets_its_tolerance(system):
    """Against RK4 in 0.0005-s substeps over 20 s (the transient, where the vehicle moves most).
    The motion is smooth on the scale of a step: RK45 accepts steps of about the communication step
    at either tolerance (measured 1.1e-9 m at 1e-4, 1.7e-9 m at 1e-8)."""
    fine = positions(run(system, interfaces={"plant": "me"}, integration=Integration(substep=0.0005), stop_time=20.0))
    errors = {dt: np.abs(positions(run(system, interfaces={"plant": "me"}, integration=Integration(substep=dt),
                                       stop_time=20.0)) - fine).max() for dt in (0.05, 0.025)}
    assert 10.0 < errors[0.05] / errors[0.025] < 24.0  # 2^4 = 16
    adaptive = {tol: np.abs(positions(run(system, interfaces={"plant": "me"}, stop_time=20.0,
                                          integration=Integration(solver=RK45, tolerance=tol))) - fine).max()
                for tol in (1e-4, 1e-8)}
    assert adaptive[1e-8] < 1e-8 and adaptive[1e-4] < 1e-8


def test_the_fmi3_plant_runs_as_model_exchange_in_the_fmi2_system(fmu_dir, native, co_simulation):
    mixed = spiral_system(fmu_dir).replace_component("plant", native[3])
    me = run(mixed, interfaces={"plant": "me"}, integration=Integration(substep=H))
    assert np.array_equal(positions(me), positions(co_simulation))


def test_the_interface_is_chosen_per_component_and_recorded(system):
    master = Master(system, RunSettings(step=H, stop_time=1.0, interfaces={"plant": "me"}))
    assert master.interfaces == {"plant": MODEL_EXCHANGE, "controller": CO_SIMULATION, "reference": CO_SIMULATION,
                                 "current": CO_SIMULATION}
    assert master.interface_record() == {
        "components": {"reference": "co-simulation", "controller": "co-simulation", "plant": "model exchange",
                       "current": "co-simulation"},
        "solver": "rk4", "substep_s": 0.01}
    assert Master(system, RunSettings(step=H, stop_time=1.0)).interface_record() is None
    rk45 = Master(system, RunSettings(step=H, stop_time=1.0, interfaces={"plant": "me"},
                                      integration=Integration(solver=RK45, tolerance=1e-6)))
    assert rk45.interface_record()["solver"] == "rk45" and rk45.interface_record()["relative_tolerance"] == 1e-6


def test_what_cannot_run_as_asked_is_refused_with_the_reason(system):
    with pytest.raises(SystemCheckError) as info:
        Master(system, RunSettings(step=H, stop_time=1.0, interfaces={"controller": "me", "ghost": "cs"}))
    problems = info.value.problems
    assert "component 'controller': its FMU offers no model exchange (it offers co-simulation)" in problems
    assert any(p.startswith("interface ghost=cs: the system has no component 'ghost'") for p in problems)
    with pytest.raises(CosimError, match="interface plant=ode: the interface must be one of cs, me"):
        RunSettings(interfaces={"plant": "ode"})
    for field, value, message in (("substep", 0.0, "must be a finite number > 0, got 0.0"),
                                  ("tolerance", 2.0, "must be < 1, got 2.0"), ("solver", "euler", "unknown")):
        with pytest.raises(CosimError, match=message):
            Integration(**{field: value})


def test_an_fmu_with_event_indicators_is_refused_as_model_exchange(native):
    md = read_model_description(str(native[2]))
    md.numberOfEventIndicators = 2
    assert interface_problems({"plant": md}, {"plant": "me"}) == [
        "component 'plant': the model-exchange FMU has 2 event indicator(s) (state events), and the master "
        "does not locate them; run it as co-simulation (interface cs)"]
    md.coSimulation = None  # an FMU that offers model exchange only runs as model exchange, and is refused
    assert interface_problems({"plant": md}, {})[0].startswith("component 'plant': the model-exchange FMU has 2")


def test_run_interface_plant_me_with_the_native_plant(spiral_ssp, native, tmp_path, capsys):
    out = tmp_path / "me"
    assert main(["run", "--system", str(spiral_ssp), "--replace", f"plant={native[2]}", "--interface", "plant=me",
                 "--me-substep", "0.025", "--out", str(out), "--no-plot", "--stop-time", "20"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["loop"] == "compiled"
    assert summary["provenance"]["model_exchange"]["components"]["plant"] == "model exchange"
    assert summary["provenance"]["model_exchange"]["substep_s"] == 0.025
    assert main(["run", "--system", str(spiral_ssp), "--interface", "plant=xx", "--out", str(out)]) == 1
    assert "interface plant=xx: the interface must be one of cs, me" in capsys.readouterr().err
    assert main(["run", "--system", str(spiral_ssp), "--me-tolerance", "0", "--out", str(out)]) == 1
    assert "--me-tolerance 0.0: must be a finite number > 0, got 0.0" in capsys.readouterr().err


# ------------------------------------------------------------------------------ events

EVENTS_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Events" guid="{events}" numberOfEventIndicators="%d"
                     variableNamingConvention="structured">
  <ModelExchange modelIdentifier="Events"/>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="exact">
      <Real start="1"/></ScalarVariable>
    <ScalarVariable name="der(y)" valueReference="1" causality="local" variability="continuous"
                    initial="calculated"><Real derivative="1"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="2" causality="parameter" variability="fixed" initial="exact">
      <Real start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies=""/></Outputs>
    <Derivatives><Unknown index="2" dependencies="1"/></Derivatives>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def events(tmp_path_factory) -> dict[int, object]:
    """Events.fmu (tests/fmus/events_model.c on the project's core), model exchange only, FMI 2.0,
    by its number of event indicators (0, or 1: state events)."""
    import zipfile
    from pathlib import Path

    import fmu_src
    from cosim.build import compiler

    native = Path(fmu_src.__file__).parent / "native"
    sources = [Path(__file__).parent / "fmus" / "events_model.c", native / "fmu_core.c", native / "fmi2_functions.c"]
    library = compiler.compile_shared("Events", sources, flags=("-std=c99", "-fvisibility=hidden"),
                                      include_dirs=[compiler.fmi_headers(), native], libraries=["-lm"],
                                      depends=[native / "fmu_core.h"])
    binaries, suffix = compiler.fmi_platform(2)
    out = {}
    for indicators in (0, 1):
        fmu = tmp_path_factory.mktemp("events") / "Events.fmu"
        with zipfile.ZipFile(fmu, "w") as archive:
            archive.writestr("modelDescription.xml", EVENTS_DESCRIPTION % indicators)
            archive.write(library, f"binaries/{binaries}/Events{suffix}")
        out[indicators] = fmu
    return out


def events_system(fmu, mode: float):
    from cosim.engine.system import Component, System

    return System("events", (Component("m", fmu, {"mode": mode}),))


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_a_model_exchange_fmu_without_events_is_integrated_and_events_end_the_run_naming_the_time(events, compiled):
    from cosim.engine.master import SimulationError

    settings = RunSettings(step=0.05, stop_time=2.0)
    calm = Master(events_system(events[0], 0.0), settings, compiled_loop=compiled).run()
    assert calm.completed and calm.loop == ("compiled" if compiled else "python")
    assert calm.result["m.y"][-1] == pytest.approx(np.exp(-2.0), abs=1e-10)  # RK4 in substeps of 0.01 s
    expected = {
        1.0: "component 'm' (Events.fmu): fmi2NewDiscreteStates returned fmi2OK with nextEventTimeDefined = true (a "
             "time event at t = 1.0 s; the master integrates model-exchange FMUs without events) at t = 0.0 s",
        2.0: "component 'm' (Events.fmu): fmi2CompletedIntegratorStep returned fmi2OK with enterEventMode = true (a "
             "step event; the master integrates model-exchange FMUs without events) at t = 0.95 s",
        3.0: "component 'm' (Events.fmu): fmi2CompletedIntegratorStep returned fmi2OK with terminateSimulation = true "
             "at t = 0.95 s",
    }
    for mode, message in expected.items():
        with pytest.raises(SimulationError) as info:
            Master(events_system(events[0], mode), settings, compiled_loop=compiled).run()
        assert str(info.value) == message


def test_an_fmu_that_declares_event_indicators_is_refused_before_the_run(events):
    with pytest.raises(SystemCheckError) as info:
        Master(events_system(events[1], 0.0), RunSettings(step=0.05, stop_time=2.0))
    assert info.value.problems == [
        "component 'm': the model-exchange FMU has 1 event indicator(s) (state events), and the master does "
        "not locate them"]


# ------------------------------------------------------------- the Python plant as model exchange


@pytest.fixture(scope="module")
def python_plants(fmu_dir, fmi3_dir):
    return {2: fmu_dir / "AUVPlant.fmu", 3: fmi3_dir / "AUVPlant.fmu"}


@pytest.mark.parametrize("version", [2, 3])
def test_the_python_plant_offers_model_exchange_and_fmpy_integrates_it(python_plants, native, version):
    """Validated by fmpy; FMPy's own CVode on it (10 s of constant thrust) agrees with its
    co-simulation and with the native plant's model exchange."""
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    fmu = python_plants[version]
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == "AUVPlant"
    assert [d.variable.name for d in md.derivatives] == [f"der({n})" for n in (*_ETA, *_NU)]
    assert [d.variable.derivative.name for d in md.derivatives] == [*_ETA, *_NU]
    start = {"tau.X": 66.2, "tau.N": 5.0, "nu0.u": 0.5}
    runs = {(f, interface): simulate_fmu(str(f), fmi_type=interface, stop_time=10.0, output_interval=H,
                                          start_values=start, **({"solver": "CVode", "relative_tolerance": 1e-10}
                                                                 if interface == "ModelExchange" else {}))
            for f in (fmu, native[version]) for interface in ("ModelExchange", "CoSimulation")}
    me, cs, native_me = runs[fmu, "ModelExchange"], runs[fmu, "CoSimulation"], runs[native[version], "ModelExchange"]
    assert me["nu.u"][-1] == pytest.approx(0.97976, abs=1e-4)  # surge, turning under the yaw moment
    assert np.abs(me["eta.y"] - cs["eta.y"]).max() < 1e-7
    assert np.array_equal(me["eta.y"], native_me["eta.y"])  # the same derivatives, to the last bit


@pytest.mark.parametrize("version", [2, 3])
def test_the_python_plants_derivatives_are_the_models_to_the_last_bit(python_plants, version):
    """At random states, inputs and currents: der(x) through fmi2GetDerivatives / fmi3GetContinuous-
    StateDerivatives and through the der() variables is AUVModel.derivative_list or
    derivative_in_current; nu_r is that of the states in the current input."""
    import ctypes

    from auv_model import CANONICAL, AUVModel, relative_velocity

    fmu = python_plants[version]
    inst = model_exchange_instance_for(fmu)
    model, rng = AUVModel(CANONICAL), np.random.default_rng(23)
    inputs = RealBuffer([inst.variables[n].valueReference for n in (*_TAU, *_V_C, *_V_C_DOT)])
    out = RealBuffer([inst.variables[n].valueReference for n in (*_NU_R, *(f"der({n})" for n in (*_ETA, *_NU)))])
    x, dx = (ctypes.c_double * 12)(), (ctypes.c_double * 12)()
    try:
        for k in range(40):
            state = [*rng.uniform(-50, 50, 3), *rng.uniform(-1.2, 1.2, 3), *rng.uniform(-2, 2, 6)]
            tau = list(rng.uniform(-500, 500, 3))
            v_c, a_c = (list(rng.uniform(-1, 1, 3)), list(rng.uniform(-0.1, 0.1, 3))) if k % 2 else ([0.0] * 3,) * 2
            x[:] = state
            inst._check("set states", inst._set_states(inst._c, x, 12))
            inputs.values[:] = [*tau, *v_c, *a_c]
            inst.set(inputs)
            inst._check("derivatives", inst._get_derivatives(inst._c, dx, 12))
            expected = model.derivative_in_current(state, tau, v_c, a_c) if k % 2 else model.derivative_list(state, tau)
            assert list(dx) == expected
            inst.get(out)
            assert list(out.values[3:]) == expected
            assert list(out.values[:3]) == list(relative_velocity(state, state[6:], v_c))
    finally:
        inst.free()


def model_exchange_instance_for(fmu):
    """An initialized model-exchange instance in continuous-time mode."""
    from cosim.engine.model_exchange import model_exchange_instance

    inst = model_exchange_instance("plant", fmu, read_model_description(str(fmu)))
    inst.instantiate()
    inst.setup_experiment(0.0)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    return inst


@pytest.mark.slow
def test_run_interface_plant_me_tracks_the_spiral_like_the_co_simulation_plant(spiral_ssp, tmp_path):
    """The default spiral (the Python plant) as model exchange: within 1e-4 m of the co-simulation
    plant's tracking error at every point (measured 7.0e-8 m in position with RK4 in 0.01-s
    substeps; RK4 in 0.05-s substeps retraces it to the last bit)."""
    from cosim.engine.results import read_csv

    runs = {}
    for name, options in (("cs", []), ("me", ["--interface", "plant=me"]),
                          ("me05", ["--interface", "plant=me", "--me-substep", "0.05"])):
        assert main(["run", "--system", str(spiral_ssp), *options, "--out", str(tmp_path / name), "--no-plot"]) == 0
        runs[name] = read_csv(tmp_path / name / "results.csv")
    summary = json.loads((tmp_path / "me" / "summary.json").read_text())
    assert summary["provenance"]["model_exchange"] == {
        "components": {"reference": "co-simulation", "controller": "co-simulation", "plant": "model exchange",
                       "current": "co-simulation"},
        "solver": "rk4", "substep_s": 0.01}
    assert summary["loop"] == "compiled" and summary["final_error_m"] < 1e-5
    assert np.abs(error_norm(runs["me"]) - error_norm(runs["cs"])).max() < 1e-4
    assert 0.0 < np.abs(positions_of(runs["me"]) - positions_of(runs["cs"])).max() < 1e-6
    assert np.array_equal(positions_of(runs["me05"]), positions_of(runs["cs"]))


def positions_of(result):
    return np.column_stack([result[f"plant.eta.{c}"] for c in "xyz"])


from cosim.engine.fmi import RealBuffer  # noqa: E402
from fmu_src.interface import ETA as _ETA, NU as _NU, NU_R as _NU_R, TAU as _TAU, V_C as _V_C  # noqa: E402
from fmu_src.interface import V_C_DOT as _V_C_DOT  # noqa: E402


# ---------------------------------------------------------------------- in an ocean current


@pytest.fixture(scope="module")
def in_current(fmu_dir, native):
    """The spiral system (its current component drives the plant's current inputs; the
    controller reads the plant's nu_r) with either plant: {plant kind: system}."""
    systems = {"python": spiral_system(fmu_dir)}
    systems["native"] = systems["python"].replace_component("plant", native[2])
    return systems


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["python", "native"])
def test_in_a_current_the_plant_orders_before_the_controller_and_tracks_as_model_exchange(in_current, kind):
    """nu_r depends on the current input (declared for model exchange): the plant goes after the
    current and before the controller, which drives its late input tau. In a steady current the
    model-exchange plant (RK4 in the co-simulation plant's substeps) retraces the co-simulation
    plant to the last bit; in a turning current it sees the current held over each step where the
    co-simulation plant holds it first-order (measured 1.3e-4 m apart in position, the tracking
    error after 100 s 3.21 mm against 3.25 mm)."""
    steady = in_current[kind].with_parameters({"current.speed": 0.5})
    master = Master(steady, RunSettings(step=H, stop_time=STOP))
    assert master.order == ["reference", "current", "plant", "controller"]
    cs = master.run()
    me = run(steady, interfaces={"plant": "me"}, integration=Integration(substep=H))
    assert np.array_equal(positions(me), positions(cs))
    # 0.095 mm: the observer, integral action and the command feed-forward at work
    assert 5e-5 < error_norm(cs.result)[2000:].max() < 2e-4
    turning = in_current[kind].with_parameters({"current.speed": 0.5, "current.rotation_period": 600.0})
    cs, me = run(turning), run(turning, interfaces={"plant": "me"}, integration=Integration(substep=H))
    assert 5e-5 < np.abs(positions(me) - positions(cs)).max() < 5e-4
    after = {name: error_norm(r.result)[2000:].max() for name, r in (("cs", cs), ("me", me))}
    assert abs(after["me"] - after["cs"]) < 1e-4

"""Saved FMU states restore the trajectory, in the order the masters that roll back use them.

libcosim and ecos step a system in Jacobi order: at each communication point they read every
output, set every input, then step. A master that rolls back (an iterative one, or one that
controls its step size) takes ``fmi2GetFMUstate`` at a communication point after it has read the
outputs there, and after ``fmi2SetFMUstate`` it sets the inputs from those outputs and steps
again. Every FMU the project builds is driven that way, in the spiral system of its kind; the 101
steps after the state is set again, and after the state is serialized and deserialized into a
new instance, must repeat the first pass to the last bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.engine.fmi import RealBuffer, instance_for
from cosim.ssp.archive import read_system

#: Steps before the state is taken, and steps compared after it.
BEFORE, AFTER = 40, 101
STEP = 0.05


class JacobiSystem:
    """The components of a system as fmpy instances, stepped in libcosim's and ecos's order."""

    def __init__(self, system) -> None:
        self.system = system.with_interfaces()
        self.names = list(self.system.component_names)
        self.nodes = {}
        for name in self.names:
            interface = self.system.interfaces[name]
            inst = instance_for(name, self.system.source_path(name), interface.model_description)
            outputs = interface.real_outputs
            into = [c for c in self.system.connections if c.end_component == name]
            self.nodes[name] = (inst, RealBuffer([v.valueReference for v in outputs]), [v.name for v in outputs],
                                RealBuffer([interface.variables[c.end_variable].valueReference for c in into]),
                                [(c.start_component, c.start_variable) for c in into])
        for inst, *_ in self.nodes.values():
            inst.instantiate()
        for name, (inst, *_) in self.nodes.items():
            inst.set_start_values(self.system.component(name).parameters)
            inst.setup_experiment(0.0, None)
        for inst, *_ in self.nodes.values():
            inst.enter_initialization_mode()
        self.exchange(self.read())
        for inst, *_ in self.nodes.values():
            inst.exit_initialization_mode()

    def read(self) -> dict[tuple[str, str], float]:
        values = {}
        for name, (inst, outputs, names, *_) in self.nodes.items():
            inst.get(outputs)
            values.update({(name, n): float(x) for n, x in zip(names, outputs.values)})
        return values

    def exchange(self, values) -> None:
        for inst, _, _, inputs, sources in self.nodes.values():
            if inputs.n:
                inputs.values[:] = [values[s] for s in sources]
                inst.set(inputs)

    def step(self, t: float) -> None:
        for inst, *_ in self.nodes.values():
            inst.do_step(t, STEP)

    def run(self, k0: int, read: dict, steps: int) -> np.ndarray:
        """From the outputs ``read`` at t_k0: set the inputs, step, read; ``steps`` times."""
        rows = []
        for k in range(k0, k0 + steps):
            self.exchange(read)
            self.step(k * STEP)
            read = self.read()
            rows.append(list(read.values()))
        return np.array(rows)

    # -- the FMU states, through fmpy's FMI 2.0 and 3.0 calls

    def _fmu(self, name):
        return self.nodes[name][0].fmu

    def get_states(self) -> dict:
        return {n: (self._fmu(n).getFMUstate() if _fmi2(self._fmu(n)) else self._fmu(n).getFMUState())
                for n in self.names}

    def set_states(self, states) -> None:
        for n, state in states.items():
            fmu = self._fmu(n)
            fmu.setFMUstate(state) if _fmi2(fmu) else fmu.setFMUState(state)

    def serialize(self, states) -> dict[str, bytes]:
        return {n: bytes(self._fmu(n).serializeFMUstate(s) if _fmi2(self._fmu(n)) else
                         self._fmu(n).serializeFMUState(s)) for n, s in states.items()}

    def deserialize(self, blobs) -> dict:
        return {n: (self._fmu(n).deSerializeFMUstate(b) if _fmi2(self._fmu(n)) else
                    self._fmu(n).deserializeFMUState(b)) for n, b in blobs.items()}

    def free(self) -> None:
        for inst, *_ in self.nodes.values():
            inst.terminate_and_free()


def _fmi2(fmu) -> bool:
    return hasattr(fmu, "getFMUstate")


def check_round_trips(system) -> dict[str, np.ndarray]:
    """Drive ``system`` as the module doc says; the first pass after the state, by column."""
    first = JacobiSystem(system)
    try:
        read = first.read()
        for k in range(BEFORE):
            first.exchange(read)
            first.step(k * STEP)
            read = first.read()
        states = first.get_states()  # after the outputs at t_k were read
        blobs = first.serialize(states)
        columns = [f"{c}.{v}" for c, v in read]
        once = first.run(BEFORE, read, AFTER)
        first.set_states(states)
        again = first.run(BEFORE, read, AFTER)
    finally:
        first.free()
    fresh = JacobiSystem(system)  # a new instance of each, given the serialized state
    try:
        fresh.set_states(fresh.deserialize(blobs))
        elsewhere = fresh.run(BEFORE, read, AFTER)
    finally:
        fresh.free()
    assert np.array_equal(once, again), f"after fmi*SetFMUstate: differs by up to {np.max(np.abs(once - again)):.3g}"
    assert np.array_equal(once, elsewhere), \
        f"serialized into a new instance: differs by up to {np.max(np.abs(once - elsewhere)):.3g}"
    assert np.all(np.isfinite(once)) and np.ptp(once, axis=0).max() > 0  # the system moved
    return dict(zip(columns, once.T))


@pytest.fixture(scope="module")
def native_plants(tmp_path_factory) -> dict[int, Path]:
    from cosim.build.native_plant import build_native_plant

    folder = tmp_path_factory.mktemp("native_state")
    return {v: build_native_plant(folder / f"fmi{v}", fmi_version=v) for v in (2, 3)}


@pytest.fixture(scope="module")
def waypoint_references(tmp_path_factory) -> dict[int, Path]:
    from cosim.build.python_fmus import build_fmu

    folder = tmp_path_factory.mktemp("waypoint_state")
    return {v: build_fmu("WaypointReference", folder / f"fmi{v}", fmi_version=v) for v in (2, 3)}


@pytest.mark.parametrize("version", [2, 3])
def test_the_python_fmus_restore_their_trajectory_from_a_state_taken_after_the_outputs(fmu_dir, fmi3_dir, version):
    """The controller, the Python plant and the spiral reference."""
    check_round_trips(read_system((fmu_dir if version == 2 else fmi3_dir) / "spiral.ssp"))


@pytest.mark.parametrize("version", [2, 3])
def test_the_native_plant_restores_its_trajectory_from_a_state_taken_after_the_outputs(fmu_dir, fmi3_dir,
                                                                                      native_plants, version):
    system = read_system((fmu_dir if version == 2 else fmi3_dir) / "spiral.ssp")
    check_round_trips(system.replace_component("plant", native_plants[version]))


@pytest.mark.parametrize("version", [2, 3])
def test_the_waypoint_reference_restores_its_trajectory_from_a_state_taken_after_the_outputs(
        fmu_dir, fmi3_dir, waypoint_references, version):
    system = read_system((fmu_dir if version == 2 else fmi3_dir) / "spiral.ssp")
    check_round_trips(system.replace_component("reference", waypoint_references[version]))


#: A current that turns and wanders (its Gauss-Markov part drawn from its seeded generator, whose
#: state the saved FMU state must hold), so that the current FMU's outputs move in the passes.
WANDERING_CURRENT = {"current.speed": 0.3, "current.rotation_period": 120.0, "current.speed_sigma": 0.1,
                     "current.direction_sigma": 0.5, "current.time_constant": 4.0, "current.seed": 7}


@pytest.mark.parametrize("version", [2, 3])
def test_the_current_and_the_controller_estimating_it_restore_their_trajectory(fmu_dir, fmi3_dir, version):
    system = read_system((fmu_dir if version == 2 else fmi3_dir) / "spiral.ssp")
    assert "current" in system.component_names
    passed = check_round_trips(system.with_parameters(WANDERING_CURRENT))
    for name in ("current.v_c.x", "current.v_c.y", "controller.v_c_hat.x"):
        assert np.ptp(passed[name]) > 1e-3, name  # they move over the 101 steps

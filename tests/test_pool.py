"""Reused FMU instances: reset between runs, same results."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.engine.master import Master, RunSettings, SimulationError
from cosim.studies.pool import InstancePool
from cosim.spiral.scenario import spiral_system

SHORT = RunSettings(step=0.05, stop_time=5.0)


def test_pooled_runs_equal_fresh_ones_bit_for_bit_and_reset_restores_the_defaults(fmu_dir):
    system = spiral_system(fmu_dir)
    other = system.with_parameters({"reference.radius": 30.0, "controller.K.x": 0.3, "plant.eta0.y": 27.0})
    fresh, fresh_other = (Master(s, SHORT).run().result for s in (system, other))
    pool = InstancePool()
    try:
        runs = [Master(s, SHORT, instance_factory=pool).run().result for s in (system, other, system, other)]
        n = len(system.components)  # one instance each, reset before each of the three later runs
        assert pool.stats.instantiated == n and pool.stats.reset == 3 * n and pool.idle == n
    finally:
        pool.close()
    assert pool.stats.freed == n and pool.idle == 0
    assert not np.array_equal(fresh, fresh_other)
    for run, want in zip(runs, (fresh, fresh_other, fresh, fresh_other)):
        assert np.array_equal(run, want)  # the parameters of the run before never leak into the next


def test_an_instance_that_failed_is_freed_and_replaced_the_others_are_reused(fmu_dir, faulty_plant):
    faulty = spiral_system(fmu_dir).replace_component("plant", faulty_plant)
    pool = InstancePool()

    def run(system):  # the pool is under test, not the pre-flight check of the test FMU's bundle
        return Master(system, SHORT, instance_factory=pool, check=False).run()

    try:
        good = run(faulty.with_parameters({"plant.fail_at": 100.0}))
        assert good.completed
        with pytest.raises(SimulationError, match="injected fault"):
            run(faulty)
        n = len(faulty.components)
        assert pool.stats.freed == 1 and pool.idle == n - 1 and not pool.poisoned  # fmi2Discard, not fatal
        again = run(faulty.with_parameters({"plant.fail_at": 100.0}))
        # every instance reset for the second run, the failed plant then instantiated anew and the
        # others reset for the third
        assert pool.stats.instantiated == n + 1 and pool.stats.reset == n + (n - 1)
        assert np.array_equal(again.result, good.result)
    finally:
        pool.close()

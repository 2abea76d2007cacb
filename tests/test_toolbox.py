"""fmu-manipulation-toolbox's container of the spiral system, run by FMPy.

The container's parallel mode is a Jacobi master: it must give the project's Jacobi mode to the
last bit, in every output. Its sequential mode steps the embedded FMUs one after the other and
hands each one's new outputs on at once: when the controller sits between the plant and the
reference in the order, it sees one of them a step ahead of the other, which shifts the track by
the reference's distance in one step, |p_d_dot| h (docs/third-party-masters.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("fmu_manipulation_toolbox")

from cosim.engine.master import Master, RunSettings  # noqa: E402
from cosim.interop.plan import InteropError  # noqa: E402
from cosim.interop.runners import run_toolbox  # noqa: E402
from cosim.interop.toolbox import container_description  # noqa: E402
from cosim.ssp.archive import read_system  # noqa: E402
from cosim.spiral.summary import error_norm  # noqa: E402
from controller import Spiral  # noqa: E402

H = 0.05


@pytest.mark.slow
def test_the_parallel_container_is_the_jacobi_master_to_the_last_bit(spiral_ssp):
    container = run_toolbox(spiral_ssp, H, 120.0)
    master = Master(read_system(spiral_ssp), RunSettings(step=H, stop_time=120.0, algorithm="jacobi")).run()
    assert master.completed and len(container) == len(master.result) == 2401
    assert set(container.dtype.names) == set(master.result.dtype.names)  # every output of every component
    differ = [n for n in container.dtype.names if not np.array_equal(container[n], master.result[n])]
    assert differ == []
    assert 1e-6 < error_norm(container)[-1] < 1e-5  # it did track: about 2.7e-6 m at h = 0.05 s


@pytest.mark.slow
@pytest.mark.parametrize("order, shifted", [
    (("current", "plant", "reference", "controller"), False),
    (("controller", "plant", "current", "reference"), False),
    (("reference", "controller", "current", "plant"), True),
    (("current", "plant", "controller", "reference"), True),
])
def test_the_sequential_container_shifts_the_track_when_the_controller_sits_between(spiral_ssp, order, shifted):
    result = run_toolbox(spiral_ssp, H, 150.0, ["plant.eta.x", "plant.eta.y", "plant.eta.z", "reference.p_d.x",
                                                 "reference.p_d.y", "reference.p_d.z"],
                         sequential=True, order=order)
    late = error_norm(result)[result["time"] >= 100.0].max()
    if shifted:
        assert late == pytest.approx(Spiral().speed * H, rel=0.01)  # 5.0e-2 m: one step of the path
    else:
        assert late < 1e-5  # Jacobi-like: about 2.7e-6 m


def test_a_description_must_order_every_component_once(spiral_ssp):
    system = read_system(spiral_ssp)
    outputs = {name: () for name in system.component_names}
    with pytest.raises(InteropError, match="must name each component of the system once"):
        container_description(system, H, outputs, order=("plant", "controller"))
    description = container_description(system, H, outputs)
    assert description["start"] == [["plant.fmu", "eta0.x", "-3.0"], ["plant.fmu", "eta0.y", "17.0"],
                                     ["plant.fmu", "eta0.z", "2.0"]]
    assert len(description["link"]) == len(system.connections)
    assert math.isclose(description["step_size"], H)

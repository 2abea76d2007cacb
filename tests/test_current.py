"""The ocean current: the plant FMU in a current (FMI 2.0 and 3.0)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_model import AUVModel, ned_to_body, relative_velocity
from fmu_src import interface as io

from fmi_helpers import Standalone


def folder(request, version):
    return request.getfixturevalue("fmu_dir" if version == 2 else "fmi3_dir")


@pytest.mark.parametrize("version", [2, 3])
def test_a_plant_at_rest_in_the_water_drifts_with_the_current(request, version):
    """tau = 0, nu_r(0) = 0 in a constant current: p(t) = p(0) + v_c t, nu_r = 0 throughout,
    and nu_r at the start comes from the current inputs of initialization."""
    eta0 = [4.0, -2.0, 10.0, 0.1, -0.2, 2.5]
    v_c = (0.3, -0.4, 0.05)
    nu0 = [*ned_to_body(*eta0[3:], *v_c), 0.0, 0.0, 0.0]
    starts = {**dict(zip(io.ETA0, eta0)), **dict(zip(io.NU0, nu0))}
    plant = Standalone(folder(request, version) / "AUVPlant.fmu", "plant", starts)
    plant.initialize(dict(zip(io.V_C, v_c)))
    assert np.abs(plant.get(io.NU_R)).max() < 1e-15
    h = 0.05
    for k in range(400):
        plant.step(k * h, h)
    out = plant.get(io.PLANT_ALL_OUTPUTS)
    plant.free()
    assert np.allclose(out[:3], np.array(eta0[:3]) + 20.0 * np.array(v_c), rtol=0, atol=1e-11)
    assert np.abs(out[12:15]).max() < 1e-14


@pytest.mark.parametrize("version", [2, 3])
def test_the_plant_in_a_varying_current_is_the_pure_model(request, version):
    """With current and its rate as inputs (a first-order hold over each step), the FMU's state
    is the pure model's bit for bit and nu_r is that of the state in the current at the step's
    end; at the start, nu_r comes from the current inputs of initialization."""
    plant = Standalone(folder(request, version) / "AUVPlant.fmu", "plant", {"eta0.x": 1.0, "nu0.u": 1.0})
    v_c0 = (0.2, 0.1, 0.0)
    plant.initialize(dict(zip(io.V_C, v_c0)))
    assert np.array_equal(plant.get(io.NU_R), [1.0 - 0.2, -0.1, 0.0])
    model = AUVModel()
    x = [1.0, 0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0]
    h = 0.05
    for k in range(100):
        t = k * h
        tau = (60.0, 5.0 * np.sin(0.1 * t), -3.0)
        v_c = (0.3 * np.cos(0.01 * t), 0.3 * np.sin(0.01 * t), 0.02)
        a_c = (-0.003 * np.sin(0.01 * t), 0.003 * np.cos(0.01 * t), 0.0)
        plant.set(dict(zip(io.PLANT_INPUTS, (*tau, *v_c, *a_c))))
        plant.step(t, h)
        x = model.advance(x, tau, h, 0.05, t, v_c, a_c)
        out = plant.get(io.PLANT_ALL_OUTPUTS)
        assert out[:12].tolist() == x
        end = [c + a * h for c, a in zip(v_c, a_c)]
        assert out[12:].tolist() == list(relative_velocity(x, x[6:], end))
    plant.free()
    assert 0.1 < abs(out[12] - out[6]) < 0.4  # the current showed in nu_r

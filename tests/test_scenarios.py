"""Scenarios A-G of docs/control.md in the continuous-time closed loop (solve_ivp)."""

import math
from functools import cache

import numpy as np
import pytest

from auv_model import CANONICAL, LAMBDA, AUVModel
from controller import NOMINAL, BacksteppingController, ClosedLoop, Spiral, simulate_continuous

ETA0 = (-3.0, 17.0, 2.0, 0.0, 0.0, 0.0)
NU0 = (0.0,) * 6
E0 = math.sqrt(3**2 + 3**2 + 2**2)

#: The paper's law: no current estimation, no integral action.
PAPER = NOMINAL.replace(current_estimation=False, integral_action=False)

SCENARIOS = {
    "A": dict(),
    "A5": dict(plant_five_dof=True, ctrl=NOMINAL.replace(five_dof=True)),
    "B": dict(plant=LAMBDA),
    "C": dict(plant=CANONICAL.with_couplings(), model=CANONICAL.with_couplings()),
    "D": dict(plant=CANONICAL.with_couplings()),
    "D3": dict(plant=CANONICAL.with_couplings(3.0)),
    "F": dict(ctrl=NOMINAL.replace(command_filtered=True)),
    "F8": dict(ctrl=NOMINAL.replace(command_filtered=True, omega_f=8.0)),
    "G": dict(ctrl=NOMINAL.replace(saturate_tau=True)),
    "psi180": dict(eta0=(-3.0, 17.0, 2.0, 0.0, 0.0, math.pi)),
    "offset": dict(eta0=(-10.0, 10.0, 5.0, 0.0, 0.0, 0.0)),
    "offset_esat": dict(eta0=(-10.0, 10.0, 5.0, 0.0, 0.0, 0.0), ctrl=NOMINAL.replace(saturate_error=True, e_sat=5.0)),
    "A_paper": dict(ctrl=PAPER),
    "B_paper": dict(plant=LAMBDA, ctrl=PAPER),
    "D_paper": dict(plant=CANONICAL.with_couplings(), ctrl=PAPER),
    "D3_paper": dict(plant=CANONICAL.with_couplings(3.0), ctrl=PAPER),
    "F_paper": dict(ctrl=PAPER.replace(command_filtered=True)),
    "F8_paper": dict(ctrl=PAPER.replace(command_filtered=True, omega_f=8.0)),
}


@cache
def run(name):
    s = SCENARIOS[name]
    ctrl = s.get("ctrl", NOMINAL)
    loop = ClosedLoop(
        AUVModel(s.get("plant", CANONICAL), five_dof=s.get("plant_five_dof", False)),
        BacksteppingController(ctrl, s.get("model", CANONICAL)),
        Spiral(),
    )
    r = simulate_continuous(loop, s.get("eta0", ETA0), NU0, stop_time=300.0, output_step=0.05)
    assert r.completed, r.error
    return r


def metrics(r):
    e, t = r.position_error, r.time
    after = t >= 100.0

    def settle(th):
        above = np.nonzero(e >= th)[0]
        if len(above) == 0:
            return t[0]
        return None if above[-1] == len(t) - 1 else t[above[-1] + 1]

    return dict(
        final=e[-1], max_after=e[after].max(), settle10=settle(0.1), settle1=settle(0.01),
        peak=np.abs(r.tau).max(axis=0), mean=r.tau[after].mean(axis=0), emax=e.max(),
    )


@pytest.mark.slow
def test_A_nominal():
    r = run("A")
    m = metrics(r)
    assert m["final"] < 1e-8 and m["max_after"] < 3e-8  # measured 8.4e-10, 1.1e-8
    assert m["settle10"] == pytest.approx(20.15, abs=0.3) and m["settle1"] == pytest.approx(31.7, abs=0.3)
    assert np.allclose(m["peak"], [644, 65.6, 114], rtol=0.02)
    assert m["mean"][0] == pytest.approx(66.2, abs=1.5)
    after = r.time >= 100
    assert np.abs(r.tau[after, 1]).max() <= 2.6 * 1.05 and np.abs(r.tau[after, 2]).max() <= 1.0 * 1.05
    e, t = r.position_error, r.time
    assert e[t >= 25].max() <= 0.1 and e[t >= 40].max() <= 0.01
    assert m["emax"] <= 1.05 * E0
    # steady state
    assert np.abs(r.nu[after, 0] - 1.004).max() < 0.01
    assert np.abs(np.degrees(r.eta[after, 4]) + 5.7).max() < 0.2
    # transients: |X| <= 100 N after 2 s (96 N for the paper's law); rate and attitude peaks
    # (the paper's law: q 0.128, r 0.247 rad/s; the fed-forward filters turn the vehicle sooner)
    assert np.abs(r.tau[r.time >= 2.0, 0]).max() < 101
    assert np.abs(r.nu[:, 4]).max() == pytest.approx(0.163, abs=0.01)
    assert np.abs(r.nu[:, 5]).max() == pytest.approx(0.29, abs=0.02)
    # the paper's law: 7.4e-7 m (its filters lag the commands), settled 0.4 s and 0.55 s later
    paper = metrics(run("A_paper"))
    assert paper["max_after"] == pytest.approx(7.4e-7, rel=0.05) and m["max_after"] < paper["max_after"] / 30
    assert paper["settle10"] == pytest.approx(20.55, abs=0.1) and paper["settle1"] == pytest.approx(32.25, abs=0.1)
    assert np.allclose(paper["peak"], [680, 94, 195], rtol=0.02)
    assert np.degrees(np.abs(r.eta[:, 4]).max()) == pytest.approx(10, abs=1.5)
    # roll: p stays at round-off, phi drifts by the helix geometry (Euler kinematics)
    assert np.abs(r.nu[:, 3]).max() < 1e-12
    assert r.eta[-1, 3] == pytest.approx(1.44, abs=0.03)


@pytest.mark.slow
def test_A5_five_dof():
    r = run("A5")
    m = metrics(r)
    assert m["final"] < 1e-10 and m["max_after"] < 3e-8  # measured 9.0e-12, 1.2e-8
    assert m["settle10"] == pytest.approx(20.15, abs=0.3) and m["settle1"] == pytest.approx(31.7, abs=0.3)
    assert np.allclose(m["peak"], [644, 65.8, 114], rtol=0.02)
    assert m["mean"][0] == pytest.approx(66.2, abs=1.5)
    assert abs(m["mean"][1]) < 0.05 and m["mean"][2] == pytest.approx(1.0, abs=0.3)
    assert r.nu[-1, 1] == pytest.approx(0.037, abs=0.002)
    assert np.all(r.eta[:, 3] == 0.0) and np.all(r.nu[:, 3] == 0.0)


@pytest.mark.slow
def test_B_lambda_added_masses_in_the_plant():
    """The paper's law keeps a bias of 0.71 mm from the added masses it does not know; integral
    action takes it down to 11 um by 300 s."""
    m = metrics(run("B_paper"))
    assert m["final"] == pytest.approx(7.1e-4, rel=0.15) and m["max_after"] == pytest.approx(7.1e-4, rel=0.15)
    assert m["settle10"] == pytest.approx(20.5, abs=0.5) and m["settle1"] == pytest.approx(32.0, abs=0.5)
    m = metrics(run("B"))
    assert m["max_after"] < 2e-5  # measured 1.1e-5 m
    assert m["settle10"] == pytest.approx(20.15, abs=0.3) and m["settle1"] == pytest.approx(31.7, abs=0.3)


@pytest.mark.slow
def test_C_couplings_known_to_the_controller():
    """The couplings in the controller's model too: 5.9 um (the command rates leave out the
    actuators' share of the sway and heave accelerations, nonzero for a coupled model: still
    ten times below the 51 um of the diagonal model in D)."""
    m = metrics(run("C"))
    assert m["final"] < 1e-5 and m["max_after"] < 1e-5  # measured 3.4e-6, 5.9e-6
    assert m["max_after"] < metrics(run("D"))["max_after"] / 5
    assert m["settle1"] == pytest.approx(31.7, abs=0.3)
    assert np.allclose(m["peak"], [644, 62.2, 108.5], rtol=0.02)
    assert m["mean"][0] == pytest.approx(66.0, abs=1.5)


@pytest.mark.slow
def test_D_couplings_ignored_by_the_controller():
    """The insensitivity claim: the paper's law with a diagonal controller model on a coupled
    plant keeps a few-mm bias (3.3 mm at scale 1, 4.4 mm at scale 3); integral action leaves
    51 um and 66 um."""
    m = metrics(run("D_paper"))
    assert m["final"] == pytest.approx(3.3e-3, rel=0.15) and m["max_after"] == pytest.approx(3.3e-3, rel=0.15)
    assert m["max_after"] < 5e-3
    assert m["settle1"] == pytest.approx(33.7, abs=0.7)
    assert m["mean"][0] == pytest.approx(66.0, abs=1.5)
    m3 = metrics(run("D3_paper"))
    assert m3["max_after"] == pytest.approx(4.4e-3, rel=0.15)
    for name, measured in (("D", 5.1e-5), ("D3", 6.6e-5)):
        m = metrics(run(name))
        assert m["max_after"] == pytest.approx(measured, rel=0.15)
        assert m["settle1"] == pytest.approx(31.7, abs=0.3)


@pytest.mark.slow
def test_F_command_filtered_lag():
    """The law on the filtered commands: fed the command rates, the filters do not lag (1.1e-7 m
    at omega_f = 4 rad/s, 3.2e-8 m at 8). Without the feed-forward (the paper's law) they lag by
    2 zeta / omega_f, which costs 0.12 m at 4 rad/s and half of it at 8."""
    m = metrics(run("F"))
    assert m["final"] < 3e-7 and m["max_after"] < 3e-7  # measured 6.2e-8, 1.1e-7
    assert m["settle10"] == pytest.approx(20.3, abs=0.3) and m["settle1"] == pytest.approx(31.9, abs=0.3)
    assert m["mean"][0] == pytest.approx(66.2, abs=1.5)
    m8 = metrics(run("F8"))
    assert m8["max_after"] < m["max_after"]  # measured 3.2e-8
    paper = metrics(run("F_paper"))
    assert paper["final"] == pytest.approx(0.122, rel=0.05) and paper["max_after"] == pytest.approx(0.122, rel=0.05)
    assert paper["settle10"] is None and paper["settle1"] is None
    assert paper["mean"][0] == pytest.approx(66.7, abs=1.5)
    paper8 = metrics(run("F8_paper"))
    assert paper8["final"] == pytest.approx(0.061, rel=0.05)
    assert paper8["settle10"] == pytest.approx(17.6, abs=1.0) and paper8["settle1"] is None


@pytest.mark.slow
def test_G_actuator_saturation():
    m = metrics(run("G"))
    assert m["final"] < 1e-6 and m["max_after"] < 1e-6
    assert m["settle10"] == pytest.approx(20.5, abs=0.3) and m["settle1"] == pytest.approx(32.0, abs=0.3)
    assert m["peak"][0] == pytest.approx(300.0) and m["peak"][2] == pytest.approx(100.0)
    assert m["peak"][1] == pytest.approx(54.5, rel=0.02)


@pytest.mark.slow
def test_robustness_heading_reversed():
    r = run("psi180")
    m = metrics(r)
    assert m["final"] < 1e-4
    assert m["peak"][2] == pytest.approx(1610, rel=0.1)


@pytest.mark.slow
def test_robustness_large_offset():
    m = metrics(run("offset"))
    assert m["final"] < 1e-4
    assert m["peak"][0] == pytest.approx(1340, rel=0.05)
    m_sat = metrics(run("offset_esat"))
    assert m_sat["final"] < 1e-4
    assert m_sat["peak"][0] == pytest.approx(885, rel=0.05)

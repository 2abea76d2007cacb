"""What the FMUs need at run time: their Python code (fmu_src's adapters and bindings, the
slave scripts and what they use of auv_model and controller) imports neither numpy nor scipy,
and computes the same numbers as when it did (tests/data/fmu_steps.json, see
tests/fmu_entry_points.py)."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

import fmu_entry_points as entry
from auv_model import CANONICAL, LAMBDA, AUVModel
from auv_model.parameters import smallest_eigenvalue
from controller import backstepping
from controller.backstepping import filter_transition

TESTS = Path(__file__).parent
ROOT = TESTS.parent
RECORDED = json.loads(entry.DATA.read_text())

BLOCKED_RUN = textwrap.dedent(
    """
    import json, sys
    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in ('numpy', 'scipy'):
                raise ImportError('blocked: ' + name)
    sys.meta_path.insert(0, Block())
    sys.path[:0] = [{root!r}, {tests!r}]
    import fmu_entry_points as entry
    recorded = json.loads(entry.DATA.read_text())
    out = {{case: {{'loop': entry.closed_loop({version}, case), 'replay': entry.replay({version}, case, recorded[case])}}
           for case in entry.CASES}}
    loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'scipy'))
    assert not loaded, loaded
    try:
        import numpy
    except ImportError:
        print(json.dumps(out))
    """
)


def column_scaled_difference(a: list[list[float]], b: list[list[float]]) -> float:
    """max |a - b| over each column, relative to the largest |a| of that column."""
    worst = 0.0
    for j in range(len(a[0])):
        scale = max(abs(row[j]) for row in a) or 1.0
        worst = max(worst, max(abs(x[j] - y[j]) for x, y in zip(a, b)) / scale)
    return worst


@pytest.mark.parametrize("version", (2, 3))
def test_fmus_run_without_numpy_and_scipy_and_step_as_recorded(version):
    """The three FMUs' entry points in a process where numpy and scipy cannot be imported: the
    closed loop runs, and each FMU fed with its recorded inputs gives its recorded outputs,
    the plant and the reference bit for bit, the controller to the rounding of its filter
    transition (closed form now, scipy's expm then: a few ulps, see the tests below)."""
    code = BLOCKED_RUN.format(root=str(ROOT), tests=str(TESTS), version=version)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    results = json.loads(proc.stdout)
    for case, rows in RECORDED.items():
        loop, replay = results[case]["loop"], results[case]["replay"]
        recorded = entry.recorded_outputs(rows)
        assert replay["AUVPlant"] == recorded["AUVPlant"], case
        assert replay["SpiralReference"] == recorded["SpiralReference"], case
        assert column_scaled_difference(recorded["BacksteppingController"], replay["BacksteppingController"]) < 1e-14
        # the closed loop: the same trajectory to 12 digits (all quantities are O(0.01 ... 100) in SI units)
        assert len(loop) == len(rows) == entry.STEPS + 1
        assert max(abs(x - y) / (1.0 + abs(x)) for r, s in zip(rows, loop) for x, y in zip(r, s)) < 1e-12


def test_only_the_filter_discretization_changed_the_numbers(monkeypatch):
    """With the filter transition computed by scipy's expm as before, every FMU step result
    is bit for bit the recorded one, for FMI 2.0 and 3.0: the numpy-free plant (closed-form
    block inverses of M) and control law (closed-form W_aa^-1) compute exactly as before."""
    monkeypatch.setattr(backstepping, "filter_transition", lambda w, zeta, h: tuple(
        float(x) for x in expm(np.array([[0.0, 1.0], [-w * w, -2.0 * zeta * w]]) * h).ravel()))
    for version in (2, 3):
        assert entry.all_results(version) == RECORDED


def _scaled(phi: np.ndarray, w: float) -> np.ndarray:
    """diag(1, 1/w) Phi diag(1, w): the transition in units where both states are O(1)."""
    return np.array([[phi[0, 0], phi[0, 1] * w], [phi[1, 0] / w, phi[1, 1]]])


OMEGAS = (0.1, 1.0, 4.0, 10.0)
ZETAS = (0.05, 0.5, 0.9, 1.0 - 1e-9, 1.0, 1.0 + 1e-9, 1.0 + 1e-6, 1.01, 1.5, 5.0, 50.0)
STEPS = (1e-3, 0.01, 0.05, 0.2, 1.0)


@pytest.mark.parametrize("w", OMEGAS)
def test_filter_transition_is_expm(w):
    """The closed form of exp(A h), A = [[0, 1], [-w^2, -2 zeta w]], equals scipy's expm to
    1e-13 (norm-wise, in scaled units) under-, critically and overdamped, for w h up to 10."""
    for zeta, h in itertools.product(ZETAS, STEPS):
        reference = _scaled(expm(np.array([[0.0, 1.0], [-w * w, -2.0 * zeta * w]]) * h), w)
        closed = _scaled(np.array(filter_transition(w, zeta, h)).reshape(2, 2), w)
        assert np.abs(closed - reference).max() <= 1e-13 * np.abs(reference).max(), (w, zeta, h)


def test_filter_transition_is_a_semigroup_also_for_long_steps():
    """Phi(2h) = Phi(h)^2 to 1e-13, also where expm's own rounding is larger (w h up to 200),
    and a long overdamped step neither overflows nor loses the slow mode."""
    for w, zeta, h in itertools.product((0.1, 4.0, 40.0), ZETAS, (0.05, 1.0, 5.0)):
        one = np.array(filter_transition(w, zeta, h)).reshape(2, 2)
        two = _scaled(np.array(filter_transition(w, zeta, 2 * h)).reshape(2, 2), w)
        squared = _scaled(one @ one, w)
        assert np.abs(two - squared).max() <= 1e-13 * np.abs(two).max(), (w, zeta, h)
    a00, a01, a10, a11 = filter_transition(4.0, 50.0, 1000.0)
    slow = 4.0 * (50.0 - np.sqrt(50.0**2 - 1.0))  # the slow eigenvalue's magnitude
    assert np.isfinite([a00, a01, a10, a11]).all()
    assert a00 == pytest.approx(np.exp(-slow * 1000.0), rel=1e-3)


@pytest.mark.parametrize("params", [CANONICAL, LAMBDA, CANONICAL.with_couplings(), CANONICAL.with_couplings(3.0)],
                         ids=["canonical", "lambda", "coupled", "coupled-x3"])
def test_closed_form_block_inverse_and_eigenvalues(params):
    """The numpy-free entries of M^-1 (closed-form 2 x 2 block inverses) equal numpy's inverse,
    exactly for a diagonal vehicle; the closed-form smallest eigenvalues equal eigvalsh's."""
    model = AUVModel(params)
    inverse = np.linalg.inv(params.mass_matrix())
    for (i, j), x in model.M_inv_entries.items():
        if params.is_diagonal:
            assert x == inverse[i, j]
        else:
            assert x == pytest.approx(inverse[i, j], rel=4e-16, abs=4e-16 * abs(inverse[i, i]))
    assert np.count_nonzero(inverse) == np.count_nonzero([x for x in model.M_inv_entries.values()])
    for entries, matrix in ((params.mass_entries(), params.mass_matrix()),
                            (params.linear_damping_entries(), params.linear_damping_matrix())):
        expected = np.linalg.eigvalsh(0.5 * (matrix + matrix.T))[0]
        assert smallest_eigenvalue(entries) == pytest.approx(expected, rel=1e-14, abs=1e-12)

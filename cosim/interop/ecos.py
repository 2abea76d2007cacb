"""A run of a :class:`~cosim.interop.plan.Plan` in ecos (ecospy), in this process."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from cosim.interop.plan import InteropError, Plan, result_of

# ecospy is imported when a run starts: an optional dependency (the test extra)


@contextlib.contextmanager
def _child_environment(active: bool, path_prefix: Path | None = None) -> Iterator[None]:
    """Put ``path_prefix`` first on ``PATH`` while a tool starts processes (ecos finds its
    ``proxyfmu`` program there); the FMUs need nothing else set.

    os.environ is restored afterwards: only the processes started meanwhile see the change.
    """
    if not active:
        yield
        return
    saved = dict(os.environ)
    if path_prefix is not None:
        os.environ["PATH"] = os.pathsep.join([str(path_prefix), saved.get("PATH", "")])
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def _import_ecos():
    saved_path = os.environ.get("PATH")  # ecospy prepends its binaries folder on import
    try:
        import ecospy
    except ImportError as exc:
        raise InteropError(f"ecospy is not importable ({exc}); install it with "
                           "'python -m pip install ecospy==0.7.2'") from None
    except OSError as exc:
        raise InteropError(f"ecospy's native library does not load ({exc}); it needs Debian's "
                           "libtbb12: 'apt-get install -y libtbb12'") from None
    finally:
        if saved_path is None:
            os.environ.pop("PATH", None)
        else:
            os.environ["PATH"] = saved_path
    return ecospy


def run_here(plan: Plan) -> np.ndarray:
    ecospy = _import_ecos()
    binaries = Path(ecospy.__file__).parent / "binaries"
    if plan.proxied:
        proxy = binaries / "proxyfmu"
        if not os.access(proxy, os.X_OK):
            raise InteropError(f"{proxy} is not executable (ecospy ships it without the "
                               f"execute bit): chmod +x {proxy}")
    ecospy.EcosLib.set_log_level("warn")
    parameter_set = plan.parameter_set
    if parameter_set is None and len(plan.parameter_sets) == 1:
        parameter_set = plan.parameter_sets[0]
    try:
        with _child_environment(plan.proxied, path_prefix=binaries):
            simulation = ecospy.EcosSimulation(step_size=plan.step, ssp_path=plan.ssp)
    except Exception as exc:  # noqa: BLE001  (ecospy raises bare Exception with ecos's error)
        raise InteropError(f"ecos rejected {plan.ssp}: {exc}") from None
    try:
        if not simulation.init(0.0, parameter_set):
            raise InteropError(f"ecos failed to initialize {plan.ssp}: "
                               f"{ecospy.EcosLib.get_last_error()}")
        getters = {"Real": simulation.get_real, "Integer": simulation.get_integer}
        readers = [(getters[kind], f"{comp}::{var}") for comp, var, kind in plan.observed]
        rows = plan.steps + 1
        time = np.empty(rows)
        columns = np.empty((rows, len(readers)))
        time[0] = simulation.get_time()
        columns[0] = [get(identifier) for get, identifier in readers]
        for k in range(1, rows):
            time[k] = simulation.step(1)
            if not time[k] > time[k - 1]:
                raise InteropError(f"ecos did not advance past t = {time[k - 1]} s: "
                                   f"{ecospy.EcosLib.get_last_error()}")
            columns[k] = [get(identifier) for get, identifier in readers]
        simulation.terminate()
    except InteropError:
        raise
    except Exception as exc:  # noqa: BLE001  (ecospy raises bare Exception with ecos's error)
        raise InteropError(f"ecos failed running {plan.ssp}: {exc}") from None
    finally:
        simulation.free()
    return result_of(plan, time, columns, "ecos")

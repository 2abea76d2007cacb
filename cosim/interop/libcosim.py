"""A run of a :class:`~cosim.interop.plan.Plan` in libcosim (libcosimpy), in this process."""

from __future__ import annotations

import ctypes

import numpy as np

from cosim.interop.plan import NANOSECONDS, InteropError, Plan, result_of

# libcosimpy is imported when a run starts: an optional dependency (the test extra)


def _import_libcosim():
    try:
        from libcosimpy import CosimExecution, CosimLogging, CosimObserver, _internal
    except ImportError as exc:
        raise InteropError(f"libcosimpy is not importable ({exc}); install it with "
                           "'python -m pip install libcosimpy==0.0.6'") from None
    return CosimExecution, CosimLogging, CosimObserver, _internal


def run_here(plan: Plan) -> np.ndarray:
    execution_mod, logging_mod, observer_mod, internal = _import_libcosim()
    from libcosimpy.CosimEnums import CosimVariableType

    logging_mod.log_output_level(logging_mod.CosimLogLevel.WARNING)
    step_ns = round(plan.step * NANOSECONDS)
    try:
        execution = execution_mod.CosimExecution.from_ssp_file(plan.ssp, step_size=step_ns)
    except AssertionError:
        raise InteropError(f"libcosim rejected {plan.ssp}: "
                           f"{internal.get_last_error_message()}") from None
    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    observer = observer_mod.CosimObserver.create_time_series()
    execution.add_observer(observer)

    kinds = {"Real": CosimVariableType.REAL, "Integer": CosimVariableType.INTEGER}
    observed = []
    references: dict[str, dict[str, int]] = {}
    for comp, var, kind in plan.observed:
        index = slaves[comp]
        if comp not in references:
            references[comp] = {v.name.decode(): v.reference
                                for v in execution.slave_variables(index)}
        reference = references[comp][var]
        if not observer.start_time_series(index, reference, kinds[kind]):
            raise InteropError(f"libcosim cannot observe {comp}.{var}: "
                               f"{internal.get_last_error_message()}")
        observed.append((index, reference, kind))

    if not execution.simulate_until(plan.steps * step_ns):
        raise InteropError(f"libcosim failed before t = {plan.steps * plan.step} s: "
                           f"{internal.get_last_error_message()}")
    status = execution.status()
    if status.current_time != plan.steps * step_ns:
        raise InteropError(f"libcosim stopped at {status.current_time} ns, expected "
                           f"{plan.steps * step_ns} ns")

    rows = plan.steps + 1
    columns = np.empty((rows, len(observed)))
    times = None
    for i, (index, reference, kind) in enumerate(observed):
        values, steps, times_ns = _libcosim_samples(internal, observer, index, reference, kind,
                                                    rows)
        if not np.array_equal(steps, np.arange(rows)):
            raise InteropError(f"libcosim recorded steps {steps[:3]}... for slave {index} "
                               f"reference {reference}, expected 0..{rows - 1}")
        columns[:, i] = values
        times = times_ns
    del execution, observer
    if times is None:
        times = np.arange(rows, dtype=np.int64) * step_ns
    return result_of(plan, times / NANOSECONDS, columns, "libcosim")


def _libcosim_samples(internal, observer, index: int, reference: int, kind: str, rows: int):
    """All samples of one observed variable (libcosimpy's wrapper drops one; see tests)."""
    c_type, function = {"Real": (ctypes.c_double, "cosim_observer_slave_get_real_samples"),
                        "Integer": (ctypes.c_int, "cosim_observer_slave_get_integer_samples")}[kind]
    get = getattr(internal.libcosimc(), function)
    get.restype = ctypes.c_int64
    get.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
                    ctypes.POINTER(c_type), ctypes.POINTER(ctypes.c_int64),
                    ctypes.POINTER(ctypes.c_int64)]
    values = (c_type * rows)()
    steps = np.zeros(rows, dtype=np.int64)
    times = np.zeros(rows, dtype=np.int64)
    pointer = ctypes.cast(observer.ptr(), ctypes.c_void_p)
    got = get(pointer, index, reference, 0, rows, values,
              steps.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
              times.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)))
    if got != rows:
        raise InteropError(f"libcosim returned {got} samples for slave {index} reference "
                           f"{reference}, expected {rows}")
    return np.array(values[:], dtype=np.float64), steps, times

"""The master's stepping loop compiled to C (``cosim/engine/master_loop.c``), driven by ctypes.

The Python master sets up a run (instances, value references, connections, order,
initialization); :class:`CompiledLoop` then runs the communication points in C: exchange,
record, step, with no Python between FMI calls. The library is compiled on first use with
:func:`cosim.build.compiler.compile_shared` (``CC`` may carry arguments) into the ``native`` cache;
where it cannot be built, :func:`compiled_loop_library` returns None, :func:`unavailable_reason`
says why, and the master keeps its Python loop (same semantics, slower). The codes the loop
and Python exchange (:data:`CODES`) are written here only: the C source includes the header
:func:`codes_header` generates from them.
"""

from __future__ import annotations

import ctypes
import os
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from cosim.build.compiler import CompilerError, compile_shared

from cosim.cache import cache_dir

SOURCE = Path(__file__).with_name("master_loop.c")
#: The header the C source includes, generated from :data:`CODES`.
CODES_HEADER = "master_loop_codes.h"
#: The FMI call that failed (``Failure.function``).
GET, SET, STEP = 0, 1, 2
#: The status the loop reports when an FMI 3.0 FMU asks to terminate in fmi3DoStep (or a
#: model-exchange FMU in CompletedIntegratorStep), asks for a step event, or a model-exchange
#: node's states became non-finite in its RK4.
TERMINATED, STEP_EVENT, NONFINITE_STATE = 100, 101, 102
#: The worst FMI status a call may return and the loop go on (fmi2Warning, fmi3Warning).
LAST_GOOD_STATUS = 1
#: Every code the C loop shares with this module, by its name in C.
#: The call of a model-exchange node's step that failed (``ModelExchange.failed``).
ME_SET_TIME, ME_SET_STATES, ME_DERIVATIVES, ME_COMPLETED = range(4)
CODES = {"GET": GET, "SET": SET, "STEP": STEP, "TERMINATED": TERMINATED, "STEP_EVENT": STEP_EVENT,
         "NONFINITE_STATE": NONFINITE_STATE, "LAST_GOOD_STATUS": LAST_GOOD_STATUS, "ME_SET_TIME": ME_SET_TIME,
         "ME_SET_STATES": ME_SET_STATES, "ME_DERIVATIVES": ME_DERIVATIVES, "ME_COMPLETED": ME_COMPLETED}
#: the FMI function behind GET, SET, STEP, per FMI major version
FUNCTION_NAMES = {2: ("fmi2GetReal", "fmi2SetReal", "fmi2DoStep"), 3: ("fmi3GetFloat64", "fmi3SetFloat64", "fmi3DoStep")}
#: the FMI function of a model-exchange node's step that failed (ModelExchange.failed: ME_SET_TIME ...), per
#: FMI major version
MODEL_EXCHANGE_FUNCTIONS = {
    2: ("fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives", "fmi2CompletedIntegratorStep"),
    3: ("fmi3SetTime", "fmi3SetContinuousStates", "fmi3GetContinuousStateDerivatives", "fmi3CompletedIntegratorStep"),
}

_lock = threading.Lock()
_library: ctypes.PyDLL | None = None
_unavailable: str | None = None


class ModelExchange(ctypes.Structure):
    _fields_ = [
        ("set_time", ctypes.c_void_p), ("set_states", ctypes.c_void_p), ("get_derivatives", ctypes.c_void_p),
        ("completed", ctypes.c_void_p), ("nx", ctypes.c_size_t), ("substep", ctypes.c_double),
        ("x", ctypes.POINTER(ctypes.c_double)), ("work", ctypes.POINTER(ctypes.c_double)), ("failed", ctypes.c_int),
    ]


class Node(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_int), ("feedthrough", ctypes.c_int), ("independent", ctypes.c_int),
        ("instance", ctypes.c_void_p), ("get", ctypes.c_void_p), ("set", ctypes.c_void_p), ("step", ctypes.c_void_p),
        ("out_vr", ctypes.POINTER(ctypes.c_uint)), ("n_out", ctypes.c_size_t), ("out", ctypes.POINTER(ctypes.c_double)),
        ("in_vr", ctypes.POINTER(ctypes.c_uint)), ("n_in", ctypes.c_size_t), ("in_", ctypes.POINTER(ctypes.c_double)),
        ("src_node", ctypes.POINTER(ctypes.c_int)), ("src_pos", ctypes.POINTER(ctypes.c_int)),
        ("n_early", ctypes.c_size_t), ("me", ctypes.POINTER(ModelExchange)),
    ]


class Failure(ctypes.Structure):
    _fields_ = [("node", ctypes.c_int), ("function", ctypes.c_int), ("status", ctypes.c_int), ("tick", ctypes.c_long)]


def compiled_loop_library() -> ctypes.PyDLL | None:
    """The compiled loop (compiled on first use), or None if it cannot be built here
    (:func:`unavailable_reason` says why).

    Loaded as a PyDLL: the loop runs with the GIL held, which the pythonfmu FMUs it calls
    take at once (no release and re-acquire per call).
    """
    global _library, _unavailable
    with _lock:
        if _library is not None or _unavailable is not None:
            return _library
        if os.environ.get("AUV_COSIM_PYTHON_LOOP"):
            _unavailable = "AUV_COSIM_PYTHON_LOOP is set"
            return None
        try:
            _library = _load_or_build()
        except CompilerError as exc:  # no compiler, or the source does not compile
            _unavailable = str(exc)
        except OSError as exc:  # an unwritable cache, a library that does not load
            _unavailable = f"the compiled loop is unavailable: {exc}"
        return _library


def codes_header() -> str:
    """The C header of :data:`CODES` that ``master_loop.c`` includes."""
    lines = [f"/* {CODES_HEADER}: generated by cosim/engine/loop.py from its CODES; do not edit. */",
             "#ifndef MASTER_LOOP_CODES_H", "#define MASTER_LOOP_CODES_H"]
    lines += [f"#define {name} {value}" for name, value in CODES.items()]
    return "\n".join([*lines, "#endif", ""])


def _load_or_build() -> ctypes.PyDLL:
    """The compiled loop from the cache, compiling it first if needed."""
    with tempfile.TemporaryDirectory(prefix="auv_cosim_loop_") as tmp:
        header = Path(tmp) / CODES_HEADER
        header.write_text(codes_header(), encoding="utf-8")
        # -ffp-contract=off: a * b + c in two roundings, as numpy computes the Python loop's RK4
        target = compile_shared("master_loop", [SOURCE], flags=("-ffp-contract=off",), libraries=["-lm"],
                                include_dirs=[Path(tmp)], depends=[header],
                                cache=cache_dir("native"))
    lib = ctypes.PyDLL(str(target))
    lib.run_points.restype = ctypes.c_long
    lib.run_points.argtypes = [
        ctypes.POINTER(Node), ctypes.POINTER(ctypes.c_int), ctypes.c_int, ctypes.c_int, ctypes.c_double,
        ctypes.c_double, ctypes.c_long, ctypes.c_long, ctypes.c_long, ctypes.POINTER(ctypes.c_double),
        ctypes.c_long, ctypes.POINTER(Failure), ctypes.POINTER(ctypes.c_int),
    ]
    return lib


def unavailable_reason() -> str | None:
    """Why the compiled loop cannot be used here (None if it can)."""
    compiled_loop_library()
    return _unavailable


class CompiledLoop:
    """The C loop over one run's nodes.

    ``nodes`` are the master's nodes in execution order, each with ``inst`` (offering
    ``loop_handles()``: (version, instance, get, set, step) of a co-simulation instance, with the
    step None and the model-exchange handles after it for a model-exchange one), ``outputs`` and
    ``inputs`` buffers (the early inputs first), ``n_early``, ``feedthrough``, ``independent`` and
    ``input_sources`` (per input: node index, output position).
    """

    def __init__(self, lib: ctypes.PyDLL, nodes: Sequence, jacobi: bool) -> None:
        self.lib = lib
        self.jacobi = int(jacobi)
        self.nodes = nodes
        self._c_nodes = (Node * len(nodes))()
        self._keep = []
        for c, node in zip(self._c_nodes, nodes):
            version, instance, get, set_, step, *model_exchange = node.inst.loop_handles()
            if model_exchange:
                set_time, set_states, get_derivatives, completed, nx, substep, x = model_exchange[0]
                work = (ctypes.c_double * max(5 * nx, 1))()
                me = ModelExchange(set_time, set_states, get_derivatives, completed, nx, substep, x,
                                   ctypes.cast(work, ctypes.POINTER(ctypes.c_double)))
                self._keep += [work, me]
                c.me = ctypes.pointer(me)
            src = [s for s, _ in node.input_sources] or [0]
            pos = [p for _, p in node.input_sources] or [0]
            src_arr, pos_arr = (ctypes.c_int * len(src))(*src), (ctypes.c_int * len(pos))(*pos)
            self._keep += [src_arr, pos_arr]
            c.version, c.feedthrough, c.independent = version, int(node.feedthrough), int(node.independent)
            c.instance, c.get, c.set, c.step = instance, get, set_, step
            c.out_vr, c.n_out, c.out = node.outputs.vr, node.outputs.n, node.outputs.c_values
            c.in_vr, c.n_in, c.in_ = node.inputs.vr, node.inputs.n, node.inputs.c_values
            c.src_node, c.src_pos = src_arr, pos_arr
            c.n_early = node.n_early
        self._order = (ctypes.c_int * len(nodes))(*range(len(nodes)))
        self.failure = Failure()
        self.versions = [c.version for c in self._c_nodes]

    def failed_function(self) -> str:
        """The FMI function that failed (after :meth:`run` returned -1)."""
        node = self._c_nodes[self.failure.node]
        if self.failure.function == STEP and node.me:
            return MODEL_EXCHANGE_FUNCTIONS[node.version][node.me.contents.failed]
        return FUNCTION_NAMES[self.versions[self.failure.node]][self.failure.function]

    def run(self, t0: float, h: float, k0: int, block: np.ndarray, last: int, stop=None) -> int:
        """Communication points k0 .. k0 + len(block) - 1 into ``block`` (rows: time, outputs).

        ``stop`` is a ``ctypes.c_int`` read after every recorded point: non-zero ends the block
        there (before the step). Returns the rows written; -1 if an FMU failed (see
        :attr:`failure`).
        """
        assert block.flags.c_contiguous and block.dtype == np.float64
        k1 = k0 + block.shape[0] - 1
        return self.lib.run_points(
            self._c_nodes, self._order, len(self.nodes), self.jacobi, t0, h, k0, k1, last,
            block.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), block.shape[1], ctypes.byref(self.failure),
            None if stop is None else ctypes.pointer(stop),
        )

"""The master's stepping loop compiled to C (``cosim/engine/native/master_loop.c``), driven by ctypes.

The Python master sets up a run (instances, value references, connections, order,
initialization); :class:`NativeLoop` then runs the communication points in C: exchange,
record, step, with no Python between FMI calls. The library is compiled on first use with
:func:`cosim.build.compiler.compile_shared` (``CC`` may carry arguments) into the ``native`` cache;
where it cannot be built, :func:`native_loop_library` returns None, :func:`unavailable_reason`
says why, and the master keeps its Python loop (same semantics, slower).
"""

from __future__ import annotations

import ctypes
import os
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from cosim.build.compiler import CompilerError, compile_shared

from cosim.cache import cache_dir

SOURCE = Path(__file__).with_name("native") / "master_loop.c"
GET, SET, STEP = 0, 1, 2
#: the FMI function behind GET, SET, STEP, per FMI major version
FUNCTION_NAMES = {2: ("fmi2GetReal", "fmi2SetReal", "fmi2DoStep"), 3: ("fmi3GetFloat64", "fmi3SetFloat64", "fmi3DoStep")}
#: the status the loop reports when an FMI 3.0 FMU asks to terminate in fmi3DoStep
TERMINATED = 100

_lock = threading.Lock()
_library: ctypes.PyDLL | None = None
_unavailable: str | None = None


class Node(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_int), ("feedthrough", ctypes.c_int), ("independent", ctypes.c_int),
        ("instance", ctypes.c_void_p), ("get", ctypes.c_void_p), ("set", ctypes.c_void_p), ("step", ctypes.c_void_p),
        ("out_vr", ctypes.POINTER(ctypes.c_uint)), ("n_out", ctypes.c_size_t), ("out", ctypes.POINTER(ctypes.c_double)),
        ("in_vr", ctypes.POINTER(ctypes.c_uint)), ("n_in", ctypes.c_size_t), ("in_", ctypes.POINTER(ctypes.c_double)),
        ("src_node", ctypes.POINTER(ctypes.c_int)), ("src_pos", ctypes.POINTER(ctypes.c_int)),
    ]


class Failure(ctypes.Structure):
    _fields_ = [("node", ctypes.c_int), ("function", ctypes.c_int), ("status", ctypes.c_int), ("tick", ctypes.c_long)]


def native_loop_library() -> ctypes.PyDLL | None:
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


def _load_or_build() -> ctypes.PyDLL:
    """The compiled loop from the cache, compiling it first if needed."""
    target = compile_shared("master_loop", [SOURCE], cache=cache_dir("native"))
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
    native_loop_library()
    return _unavailable


class NativeLoop:
    """The C loop over one run's nodes.

    ``nodes`` are the master's nodes in execution order, each with ``inst`` (offering
    ``native_handles()``), ``outputs`` and ``inputs`` buffers, ``feedthrough`` and
    ``input_sources`` (per input: node index, output position).
    """

    def __init__(self, lib: ctypes.PyDLL, nodes: Sequence, jacobi: bool) -> None:
        self.lib = lib
        self.jacobi = int(jacobi)
        self.nodes = nodes
        self._c_nodes = (Node * len(nodes))()
        self._keep = []
        for c, node in zip(self._c_nodes, nodes):
            version, instance, get, set_, step = node.inst.native_handles()
            src = [s for s, _ in node.input_sources] or [0]
            pos = [p for _, p in node.input_sources] or [0]
            src_arr, pos_arr = (ctypes.c_int * len(src))(*src), (ctypes.c_int * len(pos))(*pos)
            self._keep += [src_arr, pos_arr]
            c.version, c.feedthrough, c.independent = version, int(node.feedthrough), int(node.independent)
            c.instance, c.get, c.set, c.step = instance, get, set_, step
            c.out_vr, c.n_out, c.out = node.outputs.vr, node.outputs.n, node.outputs.c_values
            c.in_vr, c.n_in, c.in_ = node.inputs.vr, node.inputs.n, node.inputs.c_values
            c.src_node, c.src_pos = src_arr, pos_arr
        self._order = (ctypes.c_int * len(nodes))(*range(len(nodes)))
        self.failure = Failure()
        self.versions = [c.version for c in self._c_nodes]

    def failed_function(self) -> str:
        """The FMI function that failed (after :meth:`run` returned -1)."""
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

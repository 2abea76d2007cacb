"""FMU instances kept instantiated across runs in one process, reset between runs.

Many ``fmi2Instantiate``/``fmi2FreeInstance`` cycles in one process crash or hang with some
FMUs, so a process that runs many cases (a sweep worker) keeps one instance per component and
FMU: it is terminated at the end of a run and reset (``fmi2Reset``, ``fmi3Reset``) at the start of
the next. :class:`InstancePool` is an instance factory for :class:`~cosim.engine.master.Master`;
an instance that failed is freed and replaced. With pythonfmu 0.7.0, freeing an instance
silences the logger of every other live instance of its FMU (so pooled and unpooled instances
of one FMU are not mixed), and a fatal error can leave the process unable to instantiate
(:attr:`InstancePool.poisoned`).
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description
from fmpy.model_description import ModelDescription

from cosim.errors import FMUError
from cosim.engine.fmi import Fmi2Instance, Fmi3Instance, State, instance_class


@functools.lru_cache(maxsize=256)
def _resolved(path: str) -> str:
    """The absolute ``path`` with its links resolved, once per path (the key of every instance a
    case asks for)."""
    return str(Path(path).resolve())


@dataclass
class PoolStats:
    instantiated: int = 0  # fmi2Instantiate calls
    reset: int = 0  # runs that reused an instance (fmi2Reset)
    freed: int = 0  # instances freed (after an error, or when the pool closed)
    abandoned: int = 0  # instances left alone after fmi2Fatal


class _Pooled:
    """Mixed into an FMI instance class: ``instantiate`` resets an instance that its pool kept
    terminated, and ``terminate_and_free`` terminates it and returns it to its pool. The
    lifecycle is the instance's own :attr:`~cosim.engine.fmi._Instance.state`."""

    def __init__(self, pool: InstancePool, key: tuple[str, str, str], component: str, fmu_path: Path,
                 model_description: ModelDescription | None = None) -> None:
        super().__init__(component, fmu_path, model_description)
        self._pool = pool
        self._key = key

    def instantiate(self, logging_on: bool = True) -> None:
        self.log.clear()
        self.time = None
        if self.state is State.TERMINATED:
            self.reset()
            self._pool.stats.reset += 1
            return
        try:
            super().instantiate(logging_on=logging_on)
        except FMUError:
            self._pool.poisoned = True
            raise
        self._pool.stats.instantiated += 1

    def terminate_and_free(self) -> None:
        if self.state is State.FATAL:  # nothing may be called on it any more
            self._pool.stats.abandoned += 1
            self._pool._drop(self)
            self._pool._to_probe.append((self.component, self.fmu_path, self.md))
            return
        if self.state is State.LIVE and self.terminate():  # a run without failures: keep it
            self._pool._give_back(self)
            return
        self.free()

    def free(self) -> None:
        """Free the instance for good (terminating it first if a run still has it)."""
        if self.state not in (State.NEW, State.FREED, State.FATAL):
            super().free()
            self._pool.stats.freed += 1
        self._pool._drop(self)


class PooledFmi2Instance(_Pooled, Fmi2Instance):
    """A pooled FMI 2.0 instance."""


class PooledFmi3Instance(_Pooled, Fmi3Instance):
    """A pooled FMI 3.0 instance."""


POOLED_CLASSES = {"2": PooledFmi2Instance, "3": PooledFmi3Instance}

PooledInstance = PooledFmi2Instance | PooledFmi3Instance


class InstancePool:
    """A factory of reusable FMU instances; call it as ``pool(component, fmu_path, md)``."""

    def __init__(self) -> None:
        self.stats = PoolStats()
        #: True once an instantiation failed, including the probe that :meth:`settle` makes
        #: after an instance returned fmi2Fatal. A fatal error of a pythonfmu FMU has been seen
        #: to damage the process's interpreter (with pythonfmu 0.7.0 and the adapters before
        #: their fix of its reference counting, every later fmi2Instantiate failed in findClass
        #: with "module has no attribute ..."), so a process whose pool is poisoned should run
        #: nothing more.
        self.poisoned = False
        self._to_probe: list[tuple[str, Path, ModelDescription]] = []
        self._lock = threading.Lock()
        self._idle: dict[tuple[str, str, str], list[PooledInstance]] = {}
        self._in_use: set[int] = set()
        self._all: dict[int, PooledInstance] = {}

    @staticmethod
    def _key_of(component: str, fmu_path: Path, md: ModelDescription | None) -> tuple[str, str, str]:
        path = Path(fmu_path)  # an absolute path's resolution is kept; a relative one depends on the directory
        resolved = _resolved(str(path)) if path.is_absolute() else str(path.resolve())
        return component, resolved, md.guid if md is not None else ""

    def __call__(self, component: str, fmu_path: Path, model_description: ModelDescription | None = None
                 ) -> PooledInstance:
        key = self._key_of(component, fmu_path, model_description)
        with self._lock:
            idle = self._idle.get(key)
            if idle:
                inst = idle.pop()
                self._in_use.add(id(inst))
                return inst
        md = model_description or read_model_description(str(fmu_path))
        inst = instance_class(component, fmu_path, md, POOLED_CLASSES)(self, key, component, fmu_path, md)
        with self._lock:
            self._all[id(inst)] = inst
            self._in_use.add(id(inst))
        return inst

    def _give_back(self, inst: PooledInstance) -> None:
        with self._lock:
            self._in_use.discard(id(inst))
            self._idle.setdefault(inst._key, []).append(inst)

    def _drop(self, inst: PooledInstance) -> None:
        with self._lock:
            self._in_use.discard(id(inst))
            self._all.pop(id(inst), None)
            idle = self._idle.get(inst._key, [])
            if inst in idle:
                idle.remove(inst)

    @property
    def idle(self) -> int:
        with self._lock:
            return sum(len(v) for v in self._idle.values())

    def settle(self) -> None:
        """After a run: free instances handed out but never given back (a run that failed while
        setting up), and replace each instance abandoned after fmi2Fatal by a fresh one, which
        also shows whether the process can still instantiate (else :attr:`poisoned`)."""
        with self._lock:
            stray = [self._all[i] for i in self._in_use if i in self._all]
            probes, self._to_probe = self._to_probe, []
        for inst in stray:
            inst.free()
        for component, fmu_path, md in probes:
            inst = self(component, fmu_path, md)
            try:
                inst.instantiate()
            except FMUError:
                self._drop(inst)  # poisoned is set
                continue
            inst.terminate()  # idle: the next run resets it, closing frees it
            self._give_back(inst)

    def close(self) -> None:
        """Free every instance of the pool."""
        self.settle()
        with self._lock:
            idle = [inst for insts in self._idle.values() for inst in insts]
        for inst in idle:
            inst.free()

"""What the command's and the workers' sides of a sweep share: the statuses, the error, the
system package and the metric columns of a case's row."""

from __future__ import annotations

import functools
import hashlib
import math
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.engine.results import from_arrays
from cosim.errors import CosimError
from cosim.spiral.summary import SEGMENT_COLUMN, TRACKING_COLUMNS, summarize
from cosim.ssp.archive import read_system, write_ssp

OK, FAILED = "ok", "failed"

#: The archive of a system inside a sweep folder (and the name of a packed one).
SYSTEM_FILE = "system.ssp"


class SweepError(CosimError, RuntimeError):
    """A sweep that cannot start or go on (an unusable folder, no workers, ...)."""


@dataclass(frozen=True)
class SystemPackage:
    """A system as the bytes of one ``.ssp`` archive, named by their sha256."""

    data: bytes = field(repr=False)
    digest: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "digest", hashlib.sha256(self.data).hexdigest())

    @classmethod
    def from_path(cls, path: Path) -> SystemPackage:
        """An ``.ssp`` as it is; an ``.ssd`` or a folder packed with its FMUs (reproducibly)."""
        path = Path(path)
        if path.is_file() and (path.suffix.lower() == ".ssp"):
            read_system(path)  # fail here, not on every worker, if it is not a system
            return cls(path.read_bytes())
        with tempfile.TemporaryDirectory(prefix="auv_cosim_pack_") as tmp:
            packed = write_ssp(read_system(path), Path(tmp) / SYSTEM_FILE)
            return cls(packed.read_bytes())


def _metric_template(mission: bool = False) -> dict[str, Any]:
    """The flattened summary of a run, every value None: the metric columns, in order (with
    ``mission``, of a mission's run)."""
    columns = TRACKING_COLUMNS + ((SEGMENT_COLUMN,) if mission else ())
    dummy = from_arrays(np.zeros(1), {n: np.zeros(1) for n in columns})
    flat = flatten(summarize(dummy, stop_time=0.0, step=1.0, algorithm="", wall_time_s=0.0, steps=0))
    return dict.fromkeys(flat)


def flatten(summary: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"peak_abs_tau": {"X": 1.0}}`` -> ``{"peak_abs_tau.X": 1.0}``; non-finite floats -> None."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, float) and not math.isfinite(value):
            out[name] = None
        else:
            out[name] = value
    return out


@functools.cache
def metric_columns() -> tuple[str, ...]:
    """The flattened keys of ``summary.json`` (``final_error_m``, ``peak_abs_tau.X``, ...)."""
    return tuple(_metric_template())


@functools.cache
def mission_metric_columns() -> tuple[str, ...]:
    """The flattened keys a mission's ``summary.json`` has besides :func:`metric_columns`
    (``mission.legs.max_error_after_100s_m``, ...)."""
    return tuple(k for k in _metric_template(mission=True) if k not in metric_columns())

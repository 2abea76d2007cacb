"""Summary metrics of a tracking run: ``summary.json`` (its keys: README, "Reading summary.json").

The position error is e = plant (x, y, z) − reference p_d at the same time row, i.e. the
columns :data:`POSITION_COLUMNS` minus :data:`REFERENCE_COLUMNS`. Time means the recorded
``time`` column; "after 100 s" means t ≥ 100 s (:data:`TRANSIENT_END_S`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from fmu_src.interface import ETA, P_D, TAU

from cosim.engine.results import TIME, column, require_columns

#: Component names of the spiral system.
PLANT = "plant"
CONTROLLER = "controller"
REFERENCE = "reference"

#: Result columns the metrics read.
POSITION_COLUMNS = tuple(column(PLANT, name) for name in ETA[:3])
REFERENCE_COLUMNS = tuple(column(REFERENCE, name) for name in P_D)
TAU_COLUMNS = tuple(column(CONTROLLER, name) for name in TAU)

#: The three actuated generalised forces, by the key used in the summary.
TAU_KEYS = tuple(name.split(".", 1)[1] for name in TAU)  # ("X", "M", "N")

#: End of the transient: the steady-state metrics use the samples with t >= this (s).
TRANSIENT_END_S = 100.0

#: Summary key of each settle time, and its threshold on |e| (m).
SETTLE_THRESHOLDS_M = {"settle_time_10cm_s": 0.10, "settle_time_1cm_s": 0.01}

#: Slack on "t >= 100 s" so that a grid point computed as t0 + k*h that lands a few ulps below
#: 100 s still counts (s).
_TIME_SLACK_S = 1e-9

#: The keys of a summary, in the order they are written.
SUMMARY_KEYS = (
    "stop_time_s",
    "step_s",
    "algorithm",
    "final_error_m",
    "max_error_after_100s_m",
    "rms_error_after_100s_m",
    "settle_time_10cm_s",
    "settle_time_1cm_s",
    "peak_abs_tau",
    "mean_tau_after_100s",
    "steps",
    "wall_time_s",
    "loop",
)


#: The columns a tracking summary and its figures need.
TRACKING_COLUMNS = POSITION_COLUMNS + REFERENCE_COLUMNS + TAU_COLUMNS


def missing_columns(result: np.ndarray, names) -> list[str]:
    """The names among ``names`` that ``result`` has no column for."""
    present = set(result.dtype.names or ())
    return [n for n in names if n not in present]


def position_error(result: np.ndarray) -> np.ndarray:
    """The position error e = p − p_d (m), shape (rows, 3), columns (x, y, z), NED."""
    require_columns(result, POSITION_COLUMNS + REFERENCE_COLUMNS, "position_error")
    e = np.empty((result.shape[0], 3), dtype=np.float64)
    for i, (p, p_d) in enumerate(zip(POSITION_COLUMNS, REFERENCE_COLUMNS)):
        e[:, i] = result[p] - result[p_d]
    return e


def error_norm(result: np.ndarray) -> np.ndarray:
    """|e| (m) at every row of ``result``: the Euclidean norm of :func:`position_error`."""
    return np.linalg.norm(position_error(result), axis=1)


def settle_time(time: np.ndarray, error: np.ndarray, threshold: float) -> float | None:
    """The first sample time from which ``error`` stays below ``threshold`` to the last sample.

    None if the last sample is not below it (or there are no samples). A NaN counts as not below.
    Only recorded samples are looked at, so the result is exact to within the sample spacing.
    """
    time = np.asarray(time, dtype=np.float64)
    error = np.asarray(error, dtype=np.float64)
    if time.shape != error.shape or time.ndim != 1:
        raise ValueError(f"time and error must be 1-D and equally long, got {time.shape} and {error.shape}")
    not_below = np.flatnonzero(~(error < threshold))
    if not_below.size == 0:
        return float(time[0]) if time.size else None
    last = not_below[-1]
    if last == time.size - 1:
        return None
    return float(time[last + 1])


def summarize(
    result: np.ndarray,
    *,
    stop_time: float,
    step: float,
    algorithm: str,
    wall_time_s: float,
    steps: int,
    loop: str | None = None,
) -> dict[str, Any]:
    """The metrics of ``summary.json`` for one run, as a dict with the keys :data:`SUMMARY_KEYS`.

    ``result`` needs the columns :data:`POSITION_COLUMNS`, :data:`REFERENCE_COLUMNS` and
    :data:`TAU_COLUMNS` (a :class:`~cosim.engine.results.MissingColumnsError` names any that are absent).
    ``stop_time``, ``step``, ``algorithm`` (``"reference"`` for the continuous-time reference run),
    ``wall_time_s`` (of the simulation loop alone), ``steps`` and ``loop`` (the master's stepping
    loop, ``"compiled"`` or ``"python"``; None for the reference run) are copied into the summary.

    * ``final_error_m``: |e| at the last recorded row, which is the stop time unless the run
      failed early.
    * ``max_error_after_100s_m``, ``rms_error_after_100s_m``, ``mean_tau_after_100s``: over the
      samples with t ≥ 100 s, each sample weighted equally (the grids are uniform). If the run
      recorded nothing at t ≥ 100 s (a stop time below 100 s, or a failure before), these are
      None (``mean_tau_after_100s`` is then ``{"X": None, "M": None, "N": None}``).
    * ``settle_time_10cm_s``, ``settle_time_1cm_s``: see :func:`settle_time`; None if never settled.
    * ``peak_abs_tau``: max |X|, |M|, |N| over the whole run (N, N m, N m).

    Values are Python floats or None; a non-finite value (a diverged run) stays a float here and
    becomes null in :func:`write_summary`.
    """
    require_columns(result, TRACKING_COLUMNS, "summarize")
    time = np.asarray(result[TIME], dtype=np.float64)
    error = error_norm(result)
    steady = time >= TRANSIENT_END_S - _TIME_SLACK_S
    has_steady = bool(np.any(steady))
    has_rows = time.size > 0

    def tau(key: str) -> np.ndarray:
        return np.asarray(result[column(CONTROLLER, "tau." + key)], dtype=np.float64)

    summary: dict[str, Any] = {
        "stop_time_s": float(stop_time),
        "step_s": float(step),
        "algorithm": str(algorithm),
        "final_error_m": float(error[-1]) if has_rows else None,
        "max_error_after_100s_m": float(np.max(error[steady])) if has_steady else None,
        "rms_error_after_100s_m": (
            float(np.sqrt(np.mean(np.square(error[steady])))) if has_steady else None
        ),
    }
    for key, threshold in SETTLE_THRESHOLDS_M.items():
        summary[key] = settle_time(time, error, threshold)
    summary["peak_abs_tau"] = {
        key: float(np.max(np.abs(tau(key)))) if has_rows else None for key in TAU_KEYS
    }
    summary["mean_tau_after_100s"] = {
        key: float(np.mean(tau(key)[steady])) if has_steady else None for key in TAU_KEYS
    }
    summary["steps"] = int(steps)
    summary["wall_time_s"] = float(wall_time_s)
    summary["loop"] = loop
    return summary


def write_summary(summary: Mapping[str, Any], path: Path | str) -> Path:
    """Write ``summary`` as JSON (indent 2, trailing newline) and return the path.

    NaN and infinities become null, so the file is strict JSON that any parser reads.
    """
    path = Path(path)
    text = json.dumps(_json_safe(summary), indent=2, allow_nan=False)
    path.write_text(text + "\n", encoding="utf-8")
    return path


def read_summary(path: Path | str) -> dict[str, Any]:
    """Read a summary written by :func:`write_summary`."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def _json_safe(value: Any) -> Any:
    """``value`` with numpy scalars made Python numbers and non-finite floats made None."""
    if isinstance(value, Mapping):
        return {str(key): _json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(item) for item in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


__all__ = [
    "CONTROLLER", "PLANT", "POSITION_COLUMNS", "REFERENCE", "REFERENCE_COLUMNS", "SETTLE_THRESHOLDS_M",
    "SUMMARY_KEYS", "TAU_COLUMNS", "TAU_KEYS", "TRANSIENT_END_S", "error_norm", "position_error",
    "read_summary", "settle_time", "summarize", "write_summary",
]

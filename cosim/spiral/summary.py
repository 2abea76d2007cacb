"""Summary metrics of a tracking run: ``summary.json`` (its keys: README, "Reading summary.json").

The position error is e = plant (x, y, z) − reference p_d at the same time row, i.e. the
columns :data:`POSITION_COLUMNS` minus :data:`REFERENCE_COLUMNS`. Time means the recorded
``time`` column; "after 100 s" means t ≥ 100 s (:data:`TRANSIENT_END_S`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fmu_src.interface import ETA, P_D, TAU

from cosim.engine.results import TIME, column, read_csv_blocks, require_columns
from cosim.files import atomic_write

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
    "time_reached_s",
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

#: How a run ended, as ``summary.json`` says in ``status``.
STATUSES = ("completed", "interrupted", "failed")

#: The keys of ``summary.json``: how the run ended, the metrics, how it was made.
RECORD_KEYS = ("status", "error", *SUMMARY_KEYS, "provenance")

#: The columns a tracking summary and its figures need.
TRACKING_COLUMNS = POSITION_COLUMNS + REFERENCE_COLUMNS + TAU_COLUMNS


def missing_tracking_columns(columns: Iterable[str]) -> list[str]:
    """The :data:`TRACKING_COLUMNS` that a run with these columns lacks: the one rule of "a
    tracking system" (none lacking), which decides whether a run gets metrics and figures."""
    present = set(columns)
    return [n for n in TRACKING_COLUMNS if n not in present]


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


class _Metrics:
    """The summary metrics, accumulated over the rows of a run in blocks (so that a run
    streamed to disk is summarised without holding it in memory); one block gives exactly
    what :func:`summarize` computes."""

    def __init__(self) -> None:
        self.rows = 0
        self.last_time: float | None = None
        self.last_error: float | None = None
        self.steady = 0
        self.steady_max = -math.inf
        self.steady_square_sum = 0.0
        self.peak = dict.fromkeys(TAU_KEYS, 0.0)
        self.steady_tau_sum = dict.fromkeys(TAU_KEYS, 0.0)
        # per threshold: the settle time candidate, and whether the last sample was not below
        self.settle: dict[str, float | None] = dict.fromkeys(SETTLE_THRESHOLDS_M)
        self.pending = dict.fromkeys(SETTLE_THRESHOLDS_M, False)

    def add(self, time: np.ndarray, error: np.ndarray, tau: dict[str, np.ndarray]) -> None:
        if time.size == 0:
            return
        steady = time >= TRANSIENT_END_S - _TIME_SLACK_S
        n_steady = int(np.count_nonzero(steady))
        if n_steady:
            self.steady += n_steady
            self.steady_max = float(np.max([self.steady_max, np.max(error[steady])]))
            self.steady_square_sum += float(np.sum(np.square(error[steady])))
            for key in TAU_KEYS:
                self.steady_tau_sum[key] += float(np.sum(tau[key][steady]))
        for key in TAU_KEYS:
            self.peak[key] = float(np.max([self.peak[key], np.max(np.abs(tau[key]))]))
        for key, threshold in SETTLE_THRESHOLDS_M.items():
            not_below = np.flatnonzero(~(error < threshold))
            if not_below.size == 0:
                if self.pending[key] or self.rows == 0:
                    self.settle[key] = float(time[0])
                self.pending[key] = False
            elif not_below[-1] == time.size - 1:
                self.settle[key], self.pending[key] = None, True
            else:
                self.settle[key], self.pending[key] = float(time[not_below[-1] + 1]), False
        self.rows += time.size
        self.last_time, self.last_error = float(time[-1]), float(error[-1])

    def summary(self, *, stop_time: float, step: float, algorithm: str, wall_time_s: float, steps: int,
                completed: bool = True, loop: str | None = None) -> dict[str, Any]:
        reached = completed and self.rows > 0
        has_steady = reached and self.steady > 0
        summary: dict[str, Any] = {
            "stop_time_s": float(stop_time),
            "time_reached_s": self.last_time,
            "step_s": float(step),
            "algorithm": str(algorithm),
            "final_error_m": self.last_error if reached else None,
            "max_error_after_100s_m": self.steady_max if has_steady else None,
            "rms_error_after_100s_m": math.sqrt(self.steady_square_sum / self.steady) if has_steady else None,
        }
        for key in SETTLE_THRESHOLDS_M:
            summary[key] = self.settle[key] if reached and not self.pending[key] else None
        summary["peak_abs_tau"] = {key: self.peak[key] if reached else None for key in TAU_KEYS}
        summary["mean_tau_after_100s"] = {
            key: self.steady_tau_sum[key] / self.steady if has_steady else None for key in TAU_KEYS}
        summary["steps"] = int(steps)
        summary["wall_time_s"] = float(wall_time_s)
        summary["loop"] = loop
        return summary


def _add_rows(metrics: _Metrics, result: np.ndarray) -> None:
    metrics.add(np.asarray(result[TIME], dtype=np.float64), error_norm(result),
                {key: np.asarray(result[column(CONTROLLER, "tau." + key)], dtype=np.float64)
                 for key in TAU_KEYS})


def summarize(
    result: np.ndarray,
    *,
    stop_time: float,
    step: float,
    algorithm: str,
    wall_time_s: float,
    steps: int,
    completed: bool = True,
    loop: str | None = None,
) -> dict[str, Any]:
    """The metrics of one run, keys :data:`SUMMARY_KEYS` (their meaning: README, "Reading summary.json").

    ``result`` needs :data:`TRACKING_COLUMNS` (else :class:`~cosim.engine.results.MissingColumnsError`);
    the other arguments are copied into the summary. A run that did not complete has no metrics
    (None): it never covered the windows they are defined over. Values are floats or None; a
    non-finite one stays a float here and becomes null in :func:`write_summary`.
    """
    require_columns(result, TRACKING_COLUMNS, "summarize")
    metrics = _Metrics()
    _add_rows(metrics, result)
    return metrics.summary(stop_time=stop_time, step=step, algorithm=algorithm, wall_time_s=wall_time_s,
                           steps=steps, completed=completed, loop=loop)


def run_summary(columns: Iterable[str], rows: Callable[[Sequence[str]], Iterable[np.ndarray]], *, stop_time: float,
                step: float, algorithm: str, wall_time_s: float, steps: int, completed: bool = True,
                loop: str | None = None, time_reached: float | None = None) -> dict[str, Any]:
    """The summary of one run with these result columns, keys :data:`SUMMARY_KEYS`: the metrics of
    :func:`summarize` for a tracking system (``rows(TRACKING_COLUMNS)`` gives its rows, in blocks),
    else the run's description with null metrics. Every kind of run is summarised here."""
    if not missing_tracking_columns(columns):
        metrics = _Metrics()
        for block in rows(TRACKING_COLUMNS):
            _add_rows(metrics, block)
        return metrics.summary(stop_time=stop_time, step=step, algorithm=algorithm, wall_time_s=wall_time_s,
                               steps=steps, completed=completed, loop=loop)
    summary = _Metrics().summary(stop_time=stop_time, step=step, algorithm=algorithm, wall_time_s=wall_time_s,
                                 steps=steps, completed=False, loop=loop)
    summary["time_reached_s"] = time_reached
    return summary


def summarize_csv(path: Path | str, *, block_rows: int = 1 << 20, **settings: Any) -> dict[str, Any]:
    """:func:`summarize` of a results CSV, read a block of rows at a time, so that memory stays
    bounded however long the run (``settings`` as for :func:`summarize`)."""
    metrics = _Metrics()
    for block in read_csv_blocks(path, TRACKING_COLUMNS, block_rows):
        _add_rows(metrics, block)
    return metrics.summary(**settings)


def summary_record(metrics: Mapping[str, Any] | None, *, status: str, error: str | None = None,
                   provenance: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The content of ``summary.json``: ``status`` (one of :data:`STATUSES`), ``error`` (the
    message of a failed run, the signal of an interrupted one, else None), the metrics of
    :func:`summarize` (None for a system without the tracking columns) and ``provenance``
    (:func:`cosim.engine.provenance.provenance`)."""
    if status not in STATUSES:
        raise ValueError(f"status must be one of {', '.join(STATUSES)}, got {status!r}")
    record: dict[str, Any] = {"status": status, "error": error}
    record.update(metrics if metrics is not None else dict.fromkeys(SUMMARY_KEYS))
    record["provenance"] = dict(provenance) if provenance is not None else None
    return record


def write_summary(summary: Mapping[str, Any], path: Path | str) -> Path:
    """Write ``summary`` as JSON (indent 2, trailing newline) and return the path.

    NaN and infinities become null, so the file is strict JSON that any parser reads. The file
    is replaced atomically (:func:`cosim.files.atomic_write`).
    """
    path = Path(path)
    text = json.dumps(_json_safe(summary), indent=2, allow_nan=False)
    return atomic_write(path, text + "\n")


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
    "RECORD_KEYS", "STATUSES", "SUMMARY_KEYS", "TAU_COLUMNS", "TAU_KEYS", "TRANSIENT_END_S", "error_norm",
    "missing_tracking_columns", "position_error", "read_summary", "run_summary", "settle_time", "summarize",
    "summarize_csv", "summary_record",
    "write_summary",
]

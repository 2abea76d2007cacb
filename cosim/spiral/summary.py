"""Summary metrics of a tracking run: ``summary.json`` (its keys: README, "Reading summary.json").

The position error is e = plant (x, y, z) − reference p_d at the same time row, i.e. the
columns :data:`POSITION_COLUMNS` minus :data:`REFERENCE_COLUMNS`. Time means the recorded
``time`` column; "after 100 s" means t ≥ 100 s (:data:`TRANSIENT_END_S`).

A mission run (the reference a WaypointReference, whose :data:`SEGMENT_COLUMN` says whether p_d
is on the straight part of a leg, in a turn or past the last waypoint) also gets
:data:`MISSION_KEY`: the errors on the legs and in the turns separately, and when the reference
passed the last waypoint (:class:`_MissionMetrics`). A run without that column has none.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fmu_src.interface import ETA, MISSION_DIAGNOSTICS, P_D, SEGMENT_CODES, TAU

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

#: A mission's column: what the reference is on (:data:`fmu_src.interface.SEGMENT_CODES`).
SEGMENT_COLUMN = column(REFERENCE, MISSION_DIAGNOSTICS[0])

#: The summary key of a mission's metrics (present only for a run with :data:`SEGMENT_COLUMN`).
MISSION_KEY = "mission"

#: The parts of a mission the errors are split into: summary key and segment kind.
MISSION_PARTS = (("legs", "leg"), ("turns", "turn"))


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


def has_segments(columns: Iterable[str]) -> bool:
    """Whether a run with these columns is a mission's (it records :data:`SEGMENT_COLUMN`)."""
    return SEGMENT_COLUMN in set(columns)


class _MissionMetrics:
    """A mission's metrics over the rows of a run in blocks: per part (legs, turns) the max and
    RMS of |e| over t >= 100 s, and the first recorded time at which the reference is past the
    last waypoint (within one step after it passed it) with |e| then."""

    def __init__(self) -> None:
        self.count = dict.fromkeys(dict(MISSION_PARTS), 0)
        self.max = dict.fromkeys(dict(MISSION_PARTS), -math.inf)
        self.square_sum = dict.fromkeys(dict(MISSION_PARTS), 0.0)
        self.last_waypoint: tuple[float, float] | None = None

    def add(self, time: np.ndarray, error: np.ndarray, segment: np.ndarray, steady: np.ndarray) -> None:
        for part, kind in MISSION_PARTS:
            on = steady & (segment == SEGMENT_CODES[kind])
            n = int(np.count_nonzero(on))
            if n:
                self.count[part] += n
                self.max[part] = max(self.max[part], float(np.max(error[on])))
                self.square_sum[part] += float(np.sum(np.square(error[on])))
        if self.last_waypoint is None:
            past = np.flatnonzero(segment == SEGMENT_CODES["after"])
            if past.size:
                self.last_waypoint = (float(time[past[0]]), float(error[past[0]]))

    def summary(self, reached: bool) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for part, _ in MISSION_PARTS:
            n = self.count[part] if reached else 0
            out[part] = {"max_error_after_100s_m": self.max[part] if n else None,
                         "rms_error_after_100s_m": math.sqrt(self.square_sum[part] / n) if n else None}
        time, error = self.last_waypoint if reached and self.last_waypoint else (None, None)
        out["last_waypoint_time_s"] = time
        out["last_waypoint_error_m"] = error
        return out


class _Metrics:
    """The summary metrics, accumulated over the rows of a run in blocks (so that a run
    streamed to disk is summarised without holding it in memory); one block gives exactly
    what :func:`summarize` computes. With ``mission``, a mission's metrics too
    (:class:`_MissionMetrics`, from each block's ``segment``)."""

    def __init__(self, mission: bool = False) -> None:
        self.mission = _MissionMetrics() if mission else None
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

    def add(self, time: np.ndarray, error: np.ndarray, tau: dict[str, np.ndarray],
            segment: np.ndarray | None = None) -> None:
        if time.size == 0:
            return
        steady = time >= TRANSIENT_END_S - _TIME_SLACK_S
        if self.mission is not None:
            self.mission.add(time, error, segment, steady)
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
        if self.mission is not None:
            summary[MISSION_KEY] = self.mission.summary(reached)
        return summary


def _add_rows(metrics: _Metrics, result: np.ndarray) -> None:
    segment = None if metrics.mission is None else np.asarray(result[SEGMENT_COLUMN], dtype=np.float64)
    metrics.add(np.asarray(result[TIME], dtype=np.float64), error_norm(result),
                {key: np.asarray(result[column(CONTROLLER, "tau." + key)], dtype=np.float64)
                 for key in TAU_KEYS}, segment)


def _read_columns(mission: bool) -> tuple[str, ...]:
    """The columns the metrics read: :data:`TRACKING_COLUMNS`, and a mission's segment."""
    return TRACKING_COLUMNS + ((SEGMENT_COLUMN,) if mission else ())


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
    """The metrics of one run, keys :data:`SUMMARY_KEYS` (their meaning: README, "Reading summary.json"),
    and :data:`MISSION_KEY` for a result with :data:`SEGMENT_COLUMN`.

    ``result`` needs :data:`TRACKING_COLUMNS` (else :class:`~cosim.engine.results.MissingColumnsError`);
    the other arguments are copied into the summary. A run that did not complete has no metrics
    (None): it never covered the windows they are defined over. Values are floats or None; a
    non-finite one stays a float here and becomes null in :func:`write_summary`.
    """
    require_columns(result, TRACKING_COLUMNS, "summarize")
    metrics = _Metrics(has_segments(result.dtype.names or ()))
    _add_rows(metrics, result)
    return metrics.summary(stop_time=stop_time, step=step, algorithm=algorithm, wall_time_s=wall_time_s,
                           steps=steps, completed=completed, loop=loop)


def run_summary(columns: Iterable[str], rows: Callable[[Sequence[str]], Iterable[np.ndarray]], *, stop_time: float,
                step: float, algorithm: str, wall_time_s: float, steps: int, completed: bool = True,
                loop: str | None = None, time_reached: float | None = None) -> dict[str, Any]:
    """The summary of one run with these result columns, keys :data:`SUMMARY_KEYS`: the metrics of
    :func:`summarize` for a tracking system (``rows(TRACKING_COLUMNS)`` gives its rows, in blocks),
    else the run's description with null metrics; a mission's metrics too when the run has
    :data:`SEGMENT_COLUMN`. Every kind of run is summarised here."""
    columns = tuple(columns)
    if not missing_tracking_columns(columns):
        mission = has_segments(columns)
        metrics = _Metrics(mission)
        for block in rows(_read_columns(mission)):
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
    with open(path, encoding="utf-8", newline="") as file:
        mission = has_segments(next(csv.reader([file.readline()]), ()))
    metrics = _Metrics(mission)
    for block in read_csv_blocks(path, _read_columns(mission), block_rows):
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


#: The current the plant is in (the current component's outputs, NED) and the controller's
#: estimate of it, north and east: what the plan view draws as arrows when the result has them.
CURRENT_COLUMNS = ("current.v_c.x", "current.v_c.y")
ESTIMATE_COLUMNS = ("controller.v_c_hat.x", "controller.v_c_hat.y")

#: The roll angle column: when it drifts after the transient, the moments M and N drift with it.
ROLL_COLUMN = "plant.eta.phi"

#: File names written by :func:`cosim.spiral.figures.plot_all`, in order (the figures' columns above).
FIGURE_FILES = ("trajectory.png", "errors.png", "controls.png")


__all__ = [
    "CURRENT_COLUMNS", "ESTIMATE_COLUMNS", "FIGURE_FILES", "ROLL_COLUMN",
    "CONTROLLER", "MISSION_KEY", "MISSION_PARTS", "PLANT", "POSITION_COLUMNS", "REFERENCE", "REFERENCE_COLUMNS", "SETTLE_THRESHOLDS_M",
    "RECORD_KEYS", "SEGMENT_COLUMN", "STATUSES", "SUMMARY_KEYS", "TAU_COLUMNS", "TAU_KEYS", "TRANSIENT_END_S", "error_norm",
    "has_segments", "missing_tracking_columns", "position_error", "read_summary", "run_summary", "settle_time", "summarize",
    "summarize_csv", "summary_record",
    "write_summary",
]

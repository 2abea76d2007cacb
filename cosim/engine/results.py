"""Simulation results: recording, and the CSV and Parquet files they are kept in.

A result is a numpy structured array, one row per recorded time point: ``time`` (s) first, then
one float64 per output named ``component.variable`` (``plant.eta.x``). :class:`Recorder` fills a
preallocated buffer, or streams chunks to a CSV file; :func:`write_csv` and :func:`read_csv` use
the FMI cross-check layout and round-trip every float64; :func:`write_parquet` and
:func:`read_parquet` (optional ``pyarrow``) are the columnar form. Every file is replaced
atomically (:mod:`cosim.files`).
"""

from __future__ import annotations

import csv
import shutil
import itertools
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np
from numpy.lib import recfunctions

from cosim.errors import CosimError
from cosim.files import AtomicFile, atomic_path
from cosim.limits import (DEFAULT_MEMORY_LIMIT_MB, MEMORY_LIMIT_ENV, count_text, memory_limit, size_text,
                          streaming_threshold)

TIME = "time"

#: Rows per chunk flushed to disk by a streaming :class:`Recorder` (65536 rows of 40 columns
#: is 20 MiB of float64).
DEFAULT_CHUNK_ROWS = 65536

#: Rows formatted into one string before it is written to a CSV file.
_ROWS_PER_WRITE = 4096


class ResultsError(CosimError, ValueError):
    """A result, a results file or a recorder call is malformed; the message says what and where."""


class MissingColumnsError(ResultsError):
    """A result lacks columns that a computation needs.

    ``missing`` holds the absent names in the order they were asked for.
    """

    def __init__(self, missing: Sequence[str], available: Sequence[str], needed_by: str) -> None:
        self.missing = tuple(missing)
        self.available = tuple(available)
        super().__init__(
            f"{needed_by} needs columns that the result lacks: {', '.join(self.missing)} "
            f"(the result has {len(self.available)} columns: {', '.join(self.available)})"
        )


def column(component: str, variable: str) -> str:
    """The result column name of ``variable`` of ``component``: ``'plant', 'eta.x'`` -> ``'plant.eta.x'``."""
    return f"{component}.{variable}"


def result_dtype(columns: Iterable[str]) -> np.dtype:
    """The structured dtype of a result with these value columns (``time`` is prepended)."""
    names = (TIME,) + _check_columns(columns)
    return np.dtype([(name, np.float64) for name in names])


def from_arrays(time: np.ndarray, columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """A result built from a time vector and one equally long 1-D array per column.

    The arrays are copied; column order is the mapping's order.
    """
    time = np.asarray(time, dtype=np.float64)
    if time.ndim != 1:
        raise ResultsError(f"time must be a 1-D array, got shape {time.shape}")
    out = np.empty(time.shape[0], dtype=result_dtype(columns))
    out[TIME] = time
    for name, values in columns.items():
        values = np.asarray(values, dtype=np.float64)
        if values.shape != time.shape:
            raise ResultsError(
                f"column {name!r} has shape {values.shape}, expected {time.shape} like time"
            )
        out[name] = values
    return out


def require_columns(result: np.ndarray, names: Iterable[str], needed_by: str) -> None:
    """Raise :class:`MissingColumnsError` naming every one of ``names`` that ``result`` lacks."""
    available = _field_names(result)
    missing = [name for name in names if name not in available]
    if missing:
        raise MissingColumnsError(missing, available, needed_by)


#: Characters a value takes in a CSV row, for the size estimate (a float64's shortest repr,
#: typically 17 to 19 digits with sign, point and exponent, and the comma).
CSV_BYTES_PER_VALUE = 20


def memory_limit_bytes() -> int:
    """The size beyond which a run's results are streamed to disk
    (:func:`cosim.limits.streaming_threshold`), in bytes."""
    return streaming_threshold().bytes


def check_in_memory(rows: int, columns: int, what: str = "the run", *, bytes_per_row: int | None = None,
                    advice: str = "") -> None:
    """Refuse (:class:`ResultsError`, with the figures) ``rows`` rows of ``columns`` values
    (time excluded) that would take more than the memory limit; ``bytes_per_row`` replaces
    the float64 a value of the rows (for a computation that holds more than its result),
    ``advice`` ends the message."""
    per_row = (int(columns) + 1) * 8 if bytes_per_row is None else int(bytes_per_row)
    size = int(rows) * per_row
    limit = memory_limit()
    if size > limit.bytes:
        raise ResultsError(f"{what} would hold {count_text(rows)} rows of {int(columns) + 1} columns in memory "
                           f"(about {size_text(size)}), above {limit}" + (f"; {advice}" if advice else ""))


@dataclass(frozen=True)
class RecordingPlan:
    """How a run of ``rows`` rows of ``columns`` values (time excluded) is recorded: in memory,
    or streamed to the CSV file when the rows would take more than :func:`memory_limit_bytes`."""

    rows: int
    columns: int
    memory_bytes: int
    csv_bytes: int
    stream: bool

    def describe(self) -> str:
        return (f"{count_text(self.rows)} rows of {self.columns + 1} columns (about {size_text(self.memory_bytes)} in "
                f"memory, {size_text(self.csv_bytes)} of CSV)")


def plan_recording(rows: int, columns: int, folder: Path | str, *, what: str = "the run") -> RecordingPlan:
    """The :class:`RecordingPlan` of a run, estimated before it starts; a run whose CSV would not
    fit in the free space of ``folder`` is refused with the figures (:class:`ResultsError`)."""
    values = int(rows) * (int(columns) + 1)
    memory = values * 8
    csv_bytes = values * CSV_BYTES_PER_VALUE
    plan = RecordingPlan(int(rows), int(columns), memory, csv_bytes, memory > memory_limit_bytes())
    free = shutil.disk_usage(folder).free
    if csv_bytes > free:
        raise ResultsError(f"{what} would record {plan.describe()}, more than the {size_text(free)} free in "
                           f"{folder}; choose a larger --step or a shorter --stop-time")
    return plan


class Recorder:
    """Collects the rows of a run: one call of :meth:`record` per communication point.

    ``columns`` are the value columns (``component.variable``; ``time`` is added in front);
    ``capacity_hint`` the rows expected (the buffer doubles when full, so a wrong hint costs
    time only). With ``stream_to`` the rows go to that CSV file (as :func:`write_csv`) a chunk
    of ``chunk_rows`` at a time, so memory stays at one chunk. A failed run keeps what it
    recorded: :meth:`result` gives the rows so far, :meth:`finish` (also on leaving a ``with``
    block) completes the file.
    """

    def __init__(
        self,
        columns: Sequence[str],
        capacity_hint: int,
        stream_to: Path | None = None,
        chunk_rows: int = DEFAULT_CHUNK_ROWS,
    ) -> None:
        self.columns = _check_columns(columns)
        self.names = (TIME,) + self.columns
        self._width = len(self.columns)
        capacity_hint = int(capacity_hint)
        chunk_rows = int(chunk_rows)
        if capacity_hint < 0:
            raise ResultsError(f"capacity_hint must be >= 0 rows, got {capacity_hint}")
        if chunk_rows < 1:
            raise ResultsError(f"chunk_rows must be >= 1, got {chunk_rows}")
        self.chunk_rows = chunk_rows
        self.path = None if stream_to is None else Path(stream_to)
        rows = max(capacity_hint, 1)
        if self.path is not None:
            rows = min(rows, chunk_rows)
        else:
            check_in_memory(capacity_hint, self._width, advice="stream them to a file (RunSettings(stream_to=...))")
        self._buffer = np.empty((rows, self._width + 1), dtype=np.float64)
        self._count = 0  # rows held in the buffer
        self._flushed = 0  # rows already written to the stream
        self._flushed_time: float | None = None  # the time of the last row written to the stream
        self._finished = False
        self._file: AtomicFile | None = None
        if self.path is not None:
            self._file = AtomicFile(self.path)
            self._file.write(_csv_header(self.names))
            self._file.flush()
        self._row_format = _row_format(self._width + 1)

    # -- recording -------------------------------------------------------------------------

    def record(self, time: float, values: np.ndarray) -> None:
        """Append one row: ``time`` (s) and ``values`` (1-D floats in column order), copied."""
        if self._finished:
            raise ResultsError(
                f"record at time {time} after finish(): the recorder is closed"
                + (f" and {self.path} is complete" if self.path is not None else "")
            )
        n = self._count
        if n == self._buffer.shape[0]:
            self._make_room()
            n = self._count
        if len(values) != self._width:
            raise ResultsError(
                f"record at time {time} got {len(values)} values, expected {self._width} "
                f"(one per column: {', '.join(self.columns)})"
            )
        row = self._buffer[n]
        row[0] = time
        row[1:] = values
        self._count = n + 1

    def reserve(self, rows: int) -> np.ndarray:
        """A writable block of up to ``rows`` free rows (time, then the values) at the end of the
        buffer, to be filled in place and confirmed with :meth:`commit`; for writers that fill
        many rows at once (the compiled stepping loop). At least one row is returned."""
        if self._finished:
            raise ResultsError("reserve after finish(): the recorder is closed")
        if self._count == self._buffer.shape[0]:
            self._make_room()
        free = self._buffer.shape[0] - self._count
        return self._buffer[self._count: self._count + max(1, min(int(rows), free))]

    def commit(self, rows: int) -> None:
        """Confirm that the first ``rows`` rows of the last :meth:`reserve` block are filled."""
        if rows < 0 or self._count + rows > self._buffer.shape[0]:
            raise ResultsError(f"commit of {rows} rows: only {self._buffer.shape[0] - self._count} were reserved")
        self._count += rows

    def _make_room(self) -> None:
        capacity = self._buffer.shape[0]
        if self.path is not None and capacity >= self.chunk_rows:
            self._flush()
            return
        new_capacity = 2 * capacity
        if self.path is not None:
            new_capacity = min(new_capacity, self.chunk_rows)
        grown = np.empty((new_capacity, self._width + 1), dtype=np.float64)
        grown[:capacity] = self._buffer
        self._buffer = grown

    def _flush(self) -> None:
        """Append the buffered rows to the stream and empty the buffer."""
        assert self._file is not None
        if self._count:
            _write_rows(self._file, self._buffer[: self._count], self._row_format)
            self._flushed += self._count
            self._flushed_time = float(self._buffer[self._count - 1, 0])
            self._count = 0
        self._file.flush()

    def finish(self) -> Path | None:
        """End recording; in streaming mode write the remaining rows and put the file in place.

        The streamed rows go to a temporary file beside :attr:`path` that replaces it only
        here (:class:`cosim.files.AtomicFile`): until then, and if the process is killed, the
        folder keeps whatever file it held. Returns the streamed file's path (None in memory
        mode). Calling it again does nothing; :meth:`record` afterwards is an error,
        :meth:`result` still works.
        """
        if not self._finished:
            self._finished = True
            if self._file is not None:
                try:
                    self._flush()
                    self._file.commit()
                finally:
                    self._file.discard()
                    self._file = None
        return self.path

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.finish()

    # -- inspection ------------------------------------------------------------------------

    def __len__(self) -> int:
        """Rows recorded so far, streamed or buffered."""
        return self._flushed + self._count

    @property
    def last_time(self) -> float | None:
        """The time of the last row recorded (None before the first), streamed or buffered."""
        return float(self._buffer[self._count - 1, 0]) if self._count else self._flushed_time

    @property
    def capacity(self) -> int:
        """Rows the in-memory buffer holds now (at most ``chunk_rows`` when streaming)."""
        return self._buffer.shape[0]

    @property
    def buffered_rows(self) -> int:
        """Rows held in memory and not yet streamed to disk."""
        return self._count

    @property
    def stream_file(self) -> Path | None:
        """The file the rows are streamed to now: a temporary file beside :attr:`path` until
        :meth:`finish` puts it in place, then :attr:`path` (None in memory mode)."""
        return self._file.temporary if self._file is not None else self.path

    @property
    def streaming(self) -> bool:
        """True if the rows go to :attr:`path`."""
        return self.path is not None

    def result(self, columns: Sequence[str] | None = None) -> np.ndarray:
        """The rows recorded so far as a result (a copy; recording may go on).

        In streaming mode the pending rows are first flushed, then the file is read back, which
        costs memory in proportion to the run: pass ``columns`` to read only those (plus time).
        """
        if self.path is None:
            block = self._buffer[: self._count]
            names = _selected_columns(self.names, columns, "Recorder.result")
            if columns is not None:
                block = block[:, [self.names.index(name) for name in names]]
            dtype = np.dtype([(name, np.float64) for name in names])
            return recfunctions.unstructured_to_structured(np.array(block, copy=True), dtype=dtype)
        if self._file is not None:
            self._flush()
            return read_csv(self._file.temporary, columns=columns)
        return read_csv(self.path, columns=columns)


# -- CSV -----------------------------------------------------------------------------------


def write_csv(result: np.ndarray, path: Path | str) -> Path:
    """Write ``result`` as CSV in the FMI cross-check layout and return the path.

    The layout (FMI cross-check rules, Appendix B, as fmpy's ``write_csv``): comma separators,
    first line the column names in double quotes with ``time`` first, then one line per row of
    unquoted C floating-point literals. Numbers are written as Python's shortest repr, which
    reads back to the identical float64 (non-finite values as ``nan``, ``inf``, ``-inf``).
    The cross-check's 1 MB file limit is for submissions and is not enforced.
    """
    path = Path(path)
    names = _field_names(result)
    _check_result_layout(result, names)
    row_format = _row_format(len(names))
    values = recfunctions.structured_to_unstructured(result[list(names)], dtype=np.float64)
    with AtomicFile(path) as file:
        file.write(_csv_header(names))
        _write_rows(file, values, row_format)
    return path


def _read_header(file, path: Path) -> tuple[str, ...]:
    """The column names of a results CSV file open at its start: ``time`` first, no name twice."""
    header_line = file.readline()
    if not header_line.strip():
        raise ResultsError(f"{path}: empty file, expected a header line starting with \"time\"")
    names = tuple(next(csv.reader([header_line])))
    if names[0] != TIME:
        raise ResultsError(f"{path}: the first column is {names[0]!r}, expected 'time'")
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ResultsError(f"{path}: duplicate column names {', '.join(duplicates)}")
    return names


def read_csv(path: Path | str, columns: Sequence[str] | None = None) -> np.ndarray:
    """Read a CSV file written by :func:`write_csv` (or any FMI cross-check CSV) as a result.

    ``columns`` selects value columns to read (``time`` always comes first). Float64 values
    round-trip exactly.
    """
    path = Path(path)
    with open(path, encoding="utf-8", newline="") as file:
        names = _read_header(file, path)
        selected = _selected_columns(names, columns, f"read_csv({path})")
        usecols = [names.index(name) for name in selected]
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*[Ee]mpty input.*|.*no data.*")
            try:
                data = np.loadtxt(
                    file, delimiter=",", dtype=np.float64, ndmin=2, usecols=usecols, encoding="utf-8"
                )
            except ValueError as exc:
                raise ResultsError(f"{path}: not a numeric CSV with {len(names)} columns: {exc}") from exc
    if data.size == 0:
        data = np.empty((0, len(selected)), dtype=np.float64)
    dtype = np.dtype([(name, np.float64) for name in selected])
    return recfunctions.unstructured_to_structured(np.ascontiguousarray(data), dtype=dtype)


def read_csv_blocks(path: Path | str, columns: Sequence[str] | None = None,
                    block_rows: int = 1 << 20) -> Iterator[np.ndarray]:
    """The rows of a CSV file written by :func:`write_csv` as results of at most ``block_rows``
    rows each, in order (``columns`` as for :func:`read_csv`), so that a file larger than memory
    can be reduced block by block."""
    path = Path(path)
    with open(path, encoding="utf-8", newline="") as file:
        names = _read_header(file, path)
        selected = _selected_columns(names, columns, f"read_csv_blocks({path})")
        usecols = [names.index(name) for name in selected]
        dtype = np.dtype([(name, np.float64) for name in selected])
        while lines := list(itertools.islice(file, block_rows)):
            try:
                data = np.loadtxt(lines, delimiter=",", dtype=np.float64, ndmin=2, usecols=usecols)
            except ValueError as exc:
                raise ResultsError(f"{path}: not a numeric CSV with {len(names)} columns: {exc}") from exc
            yield recfunctions.unstructured_to_structured(np.ascontiguousarray(data), dtype=dtype)


# -- Parquet -------------------------------------------------------------------------------


def write_parquet(result: np.ndarray, path: Path | str) -> Path:
    """Write ``result`` as a Parquet file (one float64 column per field, ``time`` first).

    Needs the optional ``pyarrow`` package.
    """
    pa, pq = _import_pyarrow("write_parquet")
    path = Path(path)
    names = _field_names(result)
    _check_result_layout(result, names)
    table = pa.table({name: np.ascontiguousarray(result[name], dtype=np.float64) for name in names})
    with atomic_path(path) as temporary:
        pq.write_table(table, temporary)
    return path


def read_parquet(path: Path | str, columns: Sequence[str] | None = None) -> np.ndarray:
    """Read a Parquet file written by :func:`write_parquet` as a result. Needs ``pyarrow``."""
    _, pq = _import_pyarrow("read_parquet")
    path = Path(path)
    names = tuple(pq.read_schema(path).names)
    if not names or names[0] != TIME:
        raise ResultsError(f"{path}: the first column is {names[:1]}, expected 'time'")
    selected = _selected_columns(names, columns, f"read_parquet({path})")
    table = pq.read_table(path, columns=list(selected))
    out = np.empty(table.num_rows, dtype=np.dtype([(name, np.float64) for name in selected]))
    for name in selected:
        out[name] = table.column(name).to_numpy()
    return out


def _import_pyarrow(caller: str):
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as exc:
        raise ImportError(
            f"{caller} needs the optional package pyarrow, which is not installed "
            "(pip install pyarrow); write_csv needs nothing extra"
        ) from exc
    return pyarrow, pyarrow.parquet


# -- helpers -------------------------------------------------------------------------------


def _selected_columns(names: tuple[str, ...], columns: Sequence[str] | None, reader: str) -> tuple[str, ...]:
    """The columns to read of a file holding ``names``: all, or time and ``columns`` (which must exist)."""
    if columns is None:
        return names
    wanted = _check_columns(columns)
    missing = [name for name in wanted if name not in names]
    if missing:
        raise MissingColumnsError(missing, names, reader)
    return (TIME,) + wanted


def _check_columns(columns: Iterable[str]) -> tuple[str, ...]:
    """The value column names as a tuple, after checking that a CSV header can hold them."""
    if isinstance(columns, str):
        raise ResultsError(f"columns must be a sequence of names, got the string {columns!r}")
    names = tuple(columns)
    problems = []
    for name in names:
        if not isinstance(name, str) or not name:
            problems.append(f"{name!r} is not a non-empty string")
        elif name == TIME:
            problems.append("'time' is added by the recorder and must not be a value column")
        elif any(ch in name for ch in '",\r\n'):
            problems.append(f"{name!r} contains a quote, comma or line break")
    duplicates = sorted({name for name in names if names.count(name) > 1 and isinstance(name, str)})
    if duplicates:
        problems.append(f"duplicate names {', '.join(duplicates)}")
    if problems:
        raise ResultsError("bad result column names: " + "; ".join(problems))
    return names


def _field_names(result: np.ndarray) -> tuple[str, ...]:
    names = getattr(getattr(result, "dtype", None), "names", None)
    if names is None:
        raise ResultsError(
            f"expected a result (numpy structured array with a 'time' field), got {type(result).__name__}"
        )
    return tuple(names)


def _check_result_layout(result: np.ndarray, names: tuple[str, ...]) -> None:
    if result.ndim != 1:
        raise ResultsError(f"a result is 1-D (one row per time point), got shape {result.shape}")
    if names[0] != TIME:
        raise ResultsError(f"a result's first field must be 'time', got {names[0]!r}")
    _check_columns(names[1:])
    not_scalar = [
        name
        for name in names
        if result.dtype[name].shape != () or result.dtype[name].kind not in "fiub"
    ]
    if not_scalar:
        raise ResultsError(f"result fields must be real scalars; not so: {', '.join(not_scalar)}")


def _csv_header(names: Sequence[str]) -> str:
    return ",".join(f'"{name}"' for name in names) + "\n"


def _row_format(width: int) -> str:
    return ",".join(["%r"] * width) + "\n"


def _write_rows(file: IO[str] | AtomicFile, block: np.ndarray, row_format: str) -> None:
    """Append the CSV lines of a 2-D float64 block; ``%r`` of a float is its shortest exact repr.

    Formatted a few thousand rows at a time, so the text never costs more memory than the block.
    """
    for start in range(0, block.shape[0], _ROWS_PER_WRITE):
        rows = block[start : start + _ROWS_PER_WRITE].tolist()
        file.write("".join([row_format % tuple(row) for row in rows]))


__all__ = [
    "DEFAULT_CHUNK_ROWS", "DEFAULT_MEMORY_LIMIT_MB", "MEMORY_LIMIT_ENV", "MissingColumnsError", "Recorder",
    "check_in_memory",
    "RecordingPlan", "memory_limit_bytes", "plan_recording", "ResultsError", "TIME", "column", "from_arrays",
    "read_csv", "read_csv_blocks", "read_parquet", "require_columns", "result_dtype", "write_csv", "write_parquet",
]

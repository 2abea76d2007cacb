"""The table of a sweep's finished cases, safe against interruption.

Each finished case is written at once as a one-row Parquet file ``cases/<case id>.parquet``
(to a temporary name, then renamed, so a file is either complete or absent); the table of all
cases, ``cases.parquet``, is rewritten from them atomically, after every case while that is
cheap and at least every few seconds otherwise (its rewrite is kept under a tenth of the
time between two rewrites), and always when the sweep ends or is interrupted. The per-case
files are the record: a sweep killed at any instant loses no finished case, and the next
run's :meth:`CaseStore.load` rebuilds the table from them. A case id has one file, so a case
can never appear twice.
"""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

CASES_DIR = "cases"
TABLE = "cases.parquet"
ID = "case_id"

#: The table rewrite may take at most this share of the time since the last rewrite.
_REWRITE_SHARE = 0.1


def _infer_type(values: Iterable[Any]):
    seen = [v for v in values if v is not None]
    if not seen:
        return pa.float64()
    if all(isinstance(v, bool) for v in seen):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in seen):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in seen):
        return pa.float64()
    return pa.string()


def _temporary_sibling(path: Path) -> Path:
    """A unique hidden name beside ``path`` (created with the usual permissions, not 0600)."""
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")


def _atomic_write_table(table, path: Path) -> None:
    tmp = _temporary_sibling(path)
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


class CaseStore:
    """The finished cases of the sweep in ``folder``, by case id (see module doc).

    ``types`` fixes the Arrow type of known columns (``{"final_error_m": pa.float64()}``);
    other columns get a type inferred from their values.
    """

    def __init__(self, folder: Path, types: Mapping[str, Any] | None = None) -> None:
        self.folder = Path(folder)
        self.cases_dir = self.folder / CASES_DIR
        self.table_path = self.folder / TABLE
        self.types = dict(types or {})
        self.rows: dict[str, dict[str, Any]] = {}
        self._columns: list[str] = []
        self._last_rewrite = 0.0
        self._rewrite_cost = 0.0

    # -- reading ------------------------------------------------------------------------

    def load(self) -> dict[str, dict[str, Any]]:
        """Read the finished cases: the table where it is up to date, the per-case files for
        the rest (cases finished after the table was last written)."""
        self.cases_dir.mkdir(parents=True, exist_ok=True)
        ids = {p.name[: -len(".parquet")] for p in self.cases_dir.iterdir()
               if p.name.endswith(".parquet") and not p.name.startswith(".")}
        rows: dict[str, dict[str, Any]] = {}
        if self.table_path.is_file():
            try:
                written = self.table_path.stat().st_mtime
                table = pq.read_table(self.table_path)
                self._note_columns(table.column_names, table.schema)
                for row in table.to_pylist():
                    # a case rewritten after the table (a retried failure) is read from its own file
                    if row.get(ID) in ids and (self.cases_dir / f"{row[ID]}.parquet").stat().st_mtime <= written:
                        rows[row[ID]] = row
            except (OSError, pa.ArrowException):  # a damaged table is rebuilt from the per-case files
                rows = {}
        for case_id in sorted(ids - rows.keys()):
            table = pq.read_table(self.cases_dir / f"{case_id}.parquet")
            self._note_columns(table.column_names, table.schema)
            rows[case_id] = table.to_pylist()[0]
        self.rows = rows
        return rows

    def _note_columns(self, names: Sequence[str], schema) -> None:
        for name in names:
            if name not in self._columns:
                self._columns.append(name)
            self.types.setdefault(name, schema.field(name).type)

    # -- writing ------------------------------------------------------------------------

    def _table(self, rows: Sequence[Mapping[str, Any]], columns: Sequence[str]):
        fields = []
        for name in columns:
            kind = self.types.get(name) or _infer_type(r.get(name) for r in rows)
            fields.append(pa.field(name, kind))
        schema = pa.schema(fields)
        return pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows], schema=schema)

    def columns(self, first: Sequence[str] = ()) -> list[str]:
        """Every column: ``first`` in its order, then the others in the order they appeared."""
        out = [ID] + [c for c in first if c != ID]
        return out + [c for c in self._columns if c not in out]

    def add(self, row: Mapping[str, Any], *, order: Sequence[str] = (), column_order: Sequence[str] = ()) -> None:
        """Record a finished case: its file at once, the table when due (see module doc)."""
        row = dict(row)
        case_id = row[ID]
        for name in row:
            if name not in self._columns:
                self._columns.append(name)
        self.cases_dir.mkdir(parents=True, exist_ok=True)
        columns = [c for c in self.columns(column_order) if c in row]
        _atomic_write_table(self._table([row], columns), self.cases_dir / f"{case_id}.parquet")
        self.rows[case_id] = row
        if time.monotonic() - self._last_rewrite >= self._rewrite_cost / _REWRITE_SHARE:
            self.write_table(order=order, column_order=column_order)

    def write_table(self, *, order: Sequence[str] = (), column_order: Sequence[str] = ()) -> Path:
        """Rewrite ``cases.parquet`` atomically: the cases of ``order`` (case ids) first, in that
        order, then any others in the order they finished."""
        started = time.monotonic()
        ranked = [i for i in order if i in self.rows]
        ranked += [i for i in self.rows if i not in set(ranked)]
        rows = [self.rows[i] for i in ranked]
        self.folder.mkdir(parents=True, exist_ok=True)
        _atomic_write_table(self._table(rows, self.columns(column_order)), self.table_path)
        self._last_rewrite = time.monotonic()
        self._rewrite_cost = self._last_rewrite - started
        return self.table_path


def read_cases(folder: Path | str) -> list[dict[str, Any]]:
    """The rows of a sweep folder's cases (up to date even if the sweep was interrupted)."""
    store = CaseStore(Path(folder))
    return list(store.load().values())

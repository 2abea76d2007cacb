"""The table of a sweep's finished cases: append-only part files, consolidated on demand.

Each finished batch is one part, ``cases/part-<seq>-<random>.parquet`` (complete or absent);
``cases.parquet`` is the consolidated table, whose metadata names the last part it holds, so a
reader takes the table plus the few parts after it, and the row written last wins for a case
id. The table is rewritten only after :data:`CONSOLIDATE_AFTER_PARTS` parts (and at most a
tenth of the time since), when a sweep ends or is interrupted, never by a reader; a killed
writer loses no part, and :meth:`CaseStore.load` removes its temporaries and rebuilds a damaged
table (``docs/sweeps.md``, "The sweep folder").

Every file is written with page checksums, so damage inside one is found when it is read, not
taken for data. A damaged part (cut short, or not matching its checksums) is set aside in
``cases/damaged/`` with a :class:`DamagedStoreWarning` naming it: if the table holds its rows (the
parts it covers are checked for a whole footer at every load), a new part records them again;
otherwise its cases are missing from the record, and the sweep runs them again.
"""

from __future__ import annotations

import os
import re
import secrets
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..files import atomic_path, remove_temporaries

CASES_DIR = "cases"
TABLE = "cases.parquet"
ID = "case_id"

#: Parts written since the last consolidation after which the table is rewritten during a sweep.
CONSOLIDATE_AFTER_PARTS = 64

#: A rewrite during a sweep may take at most this share of the time since the last one.
_REWRITE_SHARE = 0.1

#: Key of the consolidated table's metadata: the highest part number it includes.
_THROUGH = b"auv_cosim.parts_through"

#: Where damaged parts are set aside (inside the cases folder).
DAMAGED_DIR = "damaged"

#: How the store writes and reads Parquet: with page checksums, checked.
_WRITE_OPTIONS = {"write_page_checksum": True}
_READ_OPTIONS = {"page_checksum_verification": True}

_PART = re.compile(r"^part-(\d+)-[0-9a-f]+\.parquet$")
_LEGACY = re.compile(r"^[0-9a-f]{16}\.parquet$")


class DamagedStoreWarning(UserWarning):
    """A file of a sweep's record that cannot be read; the message names it and what follows."""


def _footer_problem(path: Path) -> str | None:
    """Why the Parquet file ``path`` is not whole (its head, its footer and their magic), or None;
    reads 12 bytes, not the file."""
    try:
        with open(path, "rb") as file:
            size = os.fstat(file.fileno()).st_size
            if size < 12:
                return f"cut short: {size} bytes"
            head = file.read(4)
            file.seek(size - 8)
            tail = file.read(8)
    except OSError as error:
        return f"cannot be read: {error.strerror or error}"
    footer = int.from_bytes(tail[:4], "little")
    if head != b"PAR1" or tail[4:] != b"PAR1":
        return "cut short or overwritten: no Parquet magic at its " + ("start" if head != b"PAR1" else "end")
    if footer > size - 12:
        return f"cut short: its footer of {footer} bytes does not fit in its {size} bytes"
    return None


def _read(path: Path) -> pa.Table:
    """A Parquet file of the store, its page checksums checked; :class:`_Damaged` if it cannot be read."""
    problem = _footer_problem(path)
    if problem is not None:
        raise _Damaged(path, problem)
    try:
        return pq.read_table(path, **_READ_OPTIONS)
    except (OSError, pa.ArrowException) as error:
        text = " ".join(str(error).replace(f"Could not open Parquet input source '{path}': ", "").split())
        raise _Damaged(path, f"unreadable ({text})") from None


class _Damaged(Exception):
    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path, self.problem = path, problem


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


def schema_for(columns: Sequence[str], types: Mapping[str, Any], rows: Sequence[Mapping[str, Any]] = ()) -> pa.Schema:
    """The schema of ``columns``: the type given in ``types``, else one inferred from ``rows``."""
    return pa.schema([pa.field(c, types.get(c) or _infer_type(r.get(c) for r in rows)) for c in columns])


def rows_table(rows: Sequence[Mapping[str, Any]], schema: pa.Schema) -> pa.Table:
    """``rows`` (dicts) as a table of ``schema`` (a missing value is null)."""
    return pa.Table.from_pydict({f.name: [r.get(f.name) for r in rows] for f in schema}, schema=schema)


def _concat(tables: Sequence[pa.Table]) -> pa.Table:
    if len(tables) == 1:
        return tables[0]
    return pa.concat_tables(tables, promote_options="permissive")


def _latest(table: pa.Table) -> pa.Table:
    """``table`` with each case id once: its last row."""
    ids = table.column(ID).to_pylist()
    last = {case_id: k for k, case_id in enumerate(ids)}
    if len(last) == len(ids):
        return table
    return table.take(sorted(last.values()))


class CaseStore:
    """The finished cases of the sweep in ``folder`` (see the module doc).

    ``types`` fixes the Arrow type of known columns (``{"final_error_m": pa.float64()}``);
    other columns get a type inferred from their values.
    """

    def __init__(self, folder: Path | str, types: Mapping[str, Any] | None = None) -> None:
        self.folder = Path(folder)
        self.cases_dir = self.folder / CASES_DIR
        self.table_path = self.folder / TABLE
        self.types = dict(types or {})
        self.status: dict[str, str | None] = {}  # case id -> status of its latest row
        self._merged: pa.Table | None = None  # the rows read or merged so far (ids may repeat)
        self._pending: list[pa.Table] = []  # parts appended since the last merge
        self._next_seq = 1
        self._through = 0  # the highest part number whose rows are in memory
        self._unconsolidated = 0  # parts written since the table was last written
        self._last_rewrite = time.monotonic()
        self._rewrite_cost = 0.0

    def __len__(self) -> int:
        return len(self.status)

    def __contains__(self, case_id: object) -> bool:
        return case_id in self.status

    # -- reading ------------------------------------------------------------------------

    def _part_files(self) -> tuple[list[tuple[int, Path]], list[Path]]:
        parts, legacy = [], []
        try:
            names = [p.name for p in self.cases_dir.iterdir()]
        except FileNotFoundError:
            return [], []
        for name in names:
            match = _PART.match(name)
            if match:
                parts.append((int(match.group(1)), self.cases_dir / name))
            elif _LEGACY.match(name):
                legacy.append(self.cases_dir / name)
        parts.sort()
        return parts, sorted(legacy)

    def _read_table(self) -> tuple[pa.Table | None, int]:
        """The consolidated table and the highest part it includes; (None, 0) if there is
        none or it is damaged (then the parts are the record, and a warning says so)."""
        if not self.table_path.is_file():
            return None, 0
        try:
            table = _read(self.table_path)
        except _Damaged as damage:
            warnings.warn(f"{damage}; the record is rebuilt from the parts in {self.cases_dir}",
                          DamagedStoreWarning, stacklevel=3)
            return None, 0
        through = (table.schema.metadata or {}).get(_THROUGH)
        if through is None:  # an earlier version's table: its per-case files are the record
            return (None, 0) if self._part_files()[1] else (table.replace_schema_metadata(None), 0)
        return table.replace_schema_metadata(None), int(through)

    def load(self, *, clean: bool = True) -> dict[str, str | None]:
        """Read the record: the table, then the parts written after it; returns
        :attr:`status` (case id -> status of its latest row). ``clean`` removes the temporary
        files a killed writer left (only the sweep that owns the folder may do that)."""
        if clean:
            remove_temporaries(self.folder)
            remove_temporaries(self.cases_dir)
        parts, legacy = self._part_files()
        table, through = self._read_table()
        tables = [] if table is None else [table]
        # a part the table covers is not read, but it must be whole: it is the record if the
        # table is lost; a part the table lacks is read, its checksums checked
        covered = [_Damaged(p, problem) for seq, p in parts if table is not None and seq <= through
                   if (problem := _footer_problem(p)) is not None]
        lost = []
        for path in ([] if table is not None else legacy) + [p for seq, p in parts if seq > through]:
            try:
                tables.append(_read(path))
            except _Damaged as damage:
                lost.append(damage)
        self._through = max([through, *(seq for seq, _ in parts)])
        self._next_seq = self._through + 1
        self._unconsolidated = sum(seq > through for seq, _ in parts) + (len(legacy) if table is None else 0)
        self._pending = []
        self._merged = _latest(_concat(tables)) if tables else None
        self._set_aside(covered, lost, clean)
        for name in (self._merged.column_names if self._merged is not None else ()):
            self.types.setdefault(name, self._merged.schema.field(name).type)
        self.status = {}
        if self._merged is not None:
            ids = self._merged.column(ID).to_pylist()
            statuses = (self._merged.column("status").to_pylist() if "status" in self._merged.column_names
                        else [None] * len(ids))
            self.status = dict(zip(ids, statuses))
        return self.status

    def _set_aside(self, covered: Sequence[_Damaged], lost: Sequence[_Damaged], clean: bool) -> None:
        """Say what the damaged parts mean and, for the sweep that owns the folder (``clean``),
        move them to ``cases/damaged/``; the rows of covered ones are written again as a new part."""
        for damage, what in [(d, "its cases are in the table") for d in covered] + \
                            [(d, "its cases are missing from the record and run again") for d in lost]:
            moved = ""
            if clean:
                target = self.cases_dir / DAMAGED_DIR / damage.path.name
                target.parent.mkdir(exist_ok=True)
                os.replace(damage.path, target)
                moved = f"; moved to {target}"
            warnings.warn(f"{damage}: {what}{moved}", DamagedStoreWarning, stacklevel=4)
        if clean and covered and self._merged is not None:
            self._write_part(self._merged)  # the record of the parts is whole again
            self._unconsolidated += 1

    def table(self, *, order: Sequence[str] = (), column_order: Sequence[str] = ()) -> pa.Table:
        """Every finished case once: the cases of ``order`` (case ids) first, in that order, then
        the others in the order they were written; columns ``case_id``, ``column_order``, then
        the others in the order they appeared."""
        if self._pending:
            self._merged = _latest(_concat([t for t in (self._merged, *self._pending) if t is not None]))
            self._pending = []
        if self._merged is None:
            return schema_for([ID], self.types).empty_table()
        table = self._merged
        if order:
            position = {case_id: k for k, case_id in enumerate(table.column(ID).to_pylist())}
            ranked = [position[i] for i in dict.fromkeys(order) if i in position]
            chosen = set(ranked)
            ranked += [k for k in range(table.num_rows) if k not in chosen]
            if ranked != list(range(table.num_rows)):
                table = table.take(ranked)
        first = [ID, *(c for c in column_order if c != ID and c in table.column_names)]
        columns = first + [c for c in table.column_names if c not in first]
        return table.select(columns)

    def rows(self, order: Sequence[str] = (), column_order: Sequence[str] = ()) -> list[dict[str, Any]]:
        return self.table(order=order, column_order=column_order).to_pylist()

    # -- writing ------------------------------------------------------------------------

    def append(self, table: pa.Table, *, order: Sequence[str] = (), column_order: Sequence[str] = ()) -> Path | None:
        """Record the rows of ``table`` (one batch of finished cases) as a new part, durable when
        this returns; consolidate the table when due (see the module doc)."""
        if table.num_rows == 0:
            return None
        for field in table.schema:
            self.types.setdefault(field.name, field.type)
        path = self._write_part(table)
        self._pending.append(table)
        statuses = table.column("status").to_pylist() if "status" in table.column_names else [None] * table.num_rows
        self.status.update(zip(table.column(ID).to_pylist(), statuses))
        self._unconsolidated += 1
        if (self._unconsolidated >= CONSOLIDATE_AFTER_PARTS
                and time.monotonic() - self._last_rewrite >= self._rewrite_cost / _REWRITE_SHARE):
            self.write_table(order=order, column_order=column_order)
        return path

    def _write_part(self, table: pa.Table) -> Path:
        """``table`` as the next part, durable when this returns."""
        seq = self._next_seq
        self._next_seq += 1
        path = self.cases_dir / f"part-{seq:08d}-{secrets.token_hex(4)}.parquet"
        with atomic_path(path) as temporary:
            pq.write_table(table, temporary, **_WRITE_OPTIONS)
        self._through = seq  # only now: a table written from memory must not claim a part it lacks
        return path

    def add_rows(self, rows: Sequence[Mapping[str, Any]], *, order: Sequence[str] = (),
                 column_order: Sequence[str] = ()) -> Path | None:
        """Record ``rows`` (dicts) as one part (columns typed by :attr:`types` or inferred)."""
        names = list(dict.fromkeys([ID, *column_order, *(k for r in rows for k in r)]))
        names = [n for n in names if any(n in r for r in rows)]
        return self.append(rows_table(rows, schema_for(names, self.types, rows)), order=order,
                           column_order=column_order)

    def write_table(self, *, order: Sequence[str] = (), column_order: Sequence[str] = ()) -> Path:
        """Rewrite ``cases.parquet`` atomically from every finished case (see :meth:`table`)."""
        started = time.monotonic()
        table = self.table(order=order, column_order=column_order)
        metadata = {_THROUGH: str(self._through).encode()}
        with atomic_path(self.table_path) as temporary:
            pq.write_table(table.replace_schema_metadata(metadata), temporary, **_WRITE_OPTIONS)
        self._unconsolidated = 0
        self._last_rewrite = time.monotonic()
        self._rewrite_cost = self._last_rewrite - started
        return self.table_path


def read_table(folder: Path | str) -> pa.Table:
    """The table of a sweep folder's finished cases, complete even if the sweep was
    interrupted (the consolidated table and any parts written after it); writes nothing."""
    store = CaseStore(Path(folder))
    store.load(clean=False)
    return store.table()


def read_cases(folder: Path | str) -> list[dict[str, Any]]:
    """The rows of a sweep folder's finished cases as dicts (see :func:`read_table`)."""
    return read_table(folder).to_pylist()

"""The case store of a sweep: append-only parts, consolidation, retries, damage, 10^4 cases."""

from __future__ import annotations

import random

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cosim.studies import store as store_module
from cosim.studies.store import (CASES_DIR, TABLE, CaseStore, DamagedStoreWarning, read_cases, read_table, rows_table,
                                 schema_for)
from cosim.studies.sweep import column_types, metric_columns, table_columns

NAMES = ["reference.radius"]
TYPES = column_types(NAMES, {"reference.radius": "Real"})
SCHEMA = schema_for(table_columns(NAMES), TYPES)


def rows(first: int, count: int, status: str = "ok") -> list[dict]:
    """Rows as a worker makes them: every column of a sweep's table."""
    rng = random.Random(first)
    out = []
    for i in range(first, first + count):
        row = dict.fromkeys(SCHEMA.names)
        row.update({c: rng.random() for c in metric_columns() if TYPES[c] == pa.float64()})
        row.update(case_id=f"{i:016x}", status=status, error=None if status == "ok" else "boom",
                   algorithm="gauss-seidel", steps=20, elapsed_s=0.004, worker="tcp://127.0.0.1:1")
        row["reference.radius"] = 20.0 + i
        out.append(row)
    return out


def batch(first: int, count: int, status: str = "ok") -> pa.Table:
    return rows_table(rows(first, count, status), SCHEMA)


def parts(folder) -> list:
    return sorted((folder / CASES_DIR).glob("part-*.parquet"))


def test_each_batch_is_one_part_and_the_table_holds_every_case_once_in_the_sweeps_order(tmp_path):
    store = CaseStore(tmp_path, TYPES)
    assert store.load() == {}
    for k in range(3):
        store.append(batch(10 * k, 10))
    assert len(parts(tmp_path)) == 3 and not (tmp_path / TABLE).exists()
    assert len(store) == 30 and store.status[f"{5:016x}"] == "ok"
    order = [f"{i:016x}" for i in reversed(range(30))]
    store.write_table(order=order, column_order=NAMES)
    table = pq.read_table(tmp_path / TABLE)
    assert table.column("case_id").to_pylist() == order
    assert table.column_names[:2] == ["case_id", "reference.radius"]
    assert table.schema.field("steps").type == pa.int64() and table.schema.field("final_error_m").type == pa.float64()
    # a reader sees the same cases, also without the consolidated table
    assert sorted(r["case_id"] for r in read_cases(tmp_path)) == sorted(order)
    (tmp_path / TABLE).unlink()
    assert read_table(tmp_path).num_rows == 30


def test_a_case_run_again_is_the_row_written_last_also_after_the_table_was_written(tmp_path):
    store = CaseStore(tmp_path, TYPES)
    store.append(batch(0, 3, status="failed"))
    store.write_table()
    store.append(batch(1, 1, status="ok"))  # --retry-failed ran case 1 again; the table is older
    assert pq.read_table(tmp_path / TABLE).num_rows == 3
    again = CaseStore(tmp_path, TYPES)
    status = again.load()
    assert status == {f"{0:016x}": "failed", f"{1:016x}": "ok", f"{2:016x}": "failed"}
    table = again.table()
    assert table.num_rows == 3 and table.column("status").to_pylist().count("ok") == 1
    again.write_table()
    assert sorted(pq.read_table(tmp_path / TABLE).column("status").to_pylist()) == ["failed", "failed", "ok"]


def test_a_damaged_table_is_rebuilt_from_the_parts(tmp_path):
    store = CaseStore(tmp_path, TYPES)
    store.append(batch(0, 5))
    store.write_table()
    store.append(batch(5, 5))
    (tmp_path / TABLE).write_bytes(b"PAR1 not a parquet file")
    again = CaseStore(tmp_path, TYPES)
    with pytest.warns(DamagedStoreWarning, match=f"{tmp_path / TABLE}: cut short or overwritten: no Parquet magic "
                                                 f"at its end; the record is rebuilt from the parts"):
        assert len(again.load()) == 10
    assert again.table().num_rows == 10


def _cut(path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _three_parts_consolidated_and_the_second_cut(folder):
    """A record of three parts of 10 cases, consolidated, then the second part cut in half."""
    store = CaseStore(folder, TYPES)
    for k in range(3):
        store.append(batch(10 * k, 10))
    store.write_table()
    second = parts(folder)[1]
    _cut(second)
    return second


def test_a_cut_part_whose_rows_are_in_the_table_is_set_aside_and_its_rows_recorded_again(tmp_path):
    second = _three_parts_consolidated_and_the_second_cut(tmp_path)
    again = CaseStore(tmp_path, TYPES)
    with pytest.warns(DamagedStoreWarning) as caught:
        assert len(again.load()) == 30
    [message] = [str(w.message) for w in caught]
    assert message.startswith(f"{second}: cut short") and "its cases are in the table; moved to " \
        f"{tmp_path / CASES_DIR / 'damaged' / second.name}" in message
    assert (tmp_path / CASES_DIR / "damaged" / second.name).exists() and second not in parts(tmp_path)
    # the parts hold every case again: the table can be lost
    (tmp_path / TABLE).unlink()
    assert sorted(r["case_id"] for r in read_cases(tmp_path)) == [f"{i:016x}" for i in range(30)]


def test_a_damaged_part_without_the_table_loses_only_its_cases_and_says_so(tmp_path):
    second = _three_parts_consolidated_and_the_second_cut(tmp_path)
    (tmp_path / TABLE).write_bytes(b"garbage")
    kept = [f"{i:016x}" for i in (*range(10), *range(20, 30))]
    for attempt in range(2):  # a rerun neither fails nor needs the part deleted by hand
        with pytest.warns(DamagedStoreWarning) as caught:
            assert sorted(CaseStore(tmp_path, TYPES).load()) == kept
        messages = [str(w.message) for w in caught]
        assert any(m.startswith(f"{tmp_path / TABLE}: ") and "rebuilt from the parts" in m for m in messages)
        assert any(m.startswith(f"{second}: cut short") and "its cases are missing from the record and run again"
                   in m for m in messages) == (attempt == 0), messages
    again = CaseStore(tmp_path, TYPES)
    with pytest.warns(DamagedStoreWarning):
        again.load()
    again.append(batch(10, 10))  # the sweep runs them again, and writes the table when it ends
    again.write_table()
    assert len(CaseStore(tmp_path, TYPES).load()) == 30


@pytest.mark.parametrize("where", [0.5, 0.97])
def test_garbage_inside_a_part_is_found_by_its_checksums_and_named(tmp_path, where):
    store = CaseStore(tmp_path, TYPES)
    store.append(batch(0, 10))
    store.append(batch(10, 10))
    first = parts(tmp_path)[0]
    data = bytearray(first.read_bytes())
    for k in range(int(len(data) * where) - 8, int(len(data) * where) + 8):
        data[k] ^= 0x5A
    first.write_bytes(bytes(data))
    with pytest.warns(DamagedStoreWarning, match=f"^{first}: (unreadable \\(.*\\)|cut short.*): its cases are missing "
                                                 f"from the record and run again$"):
        table = read_table(tmp_path)  # a reader moves nothing
    assert table.num_rows == 10 and first.exists()
    with pytest.warns(DamagedStoreWarning, match=f"moved to {tmp_path / CASES_DIR / 'damaged' / first.name}"):
        assert sorted(CaseStore(tmp_path, TYPES).load()) == [f"{i:016x}" for i in range(10, 20)]


def test_temporaries_of_a_killed_writer_are_removed_by_the_sweep_not_by_a_reader(tmp_path):
    store = CaseStore(tmp_path, TYPES)
    store.append(batch(0, 2))
    left = [tmp_path / CASES_DIR / ".part-00000002-0a0b0c0d.parquet.1234abcd.tmp", tmp_path / ".cases.parquet.ffff0000.tmp"]
    for path in left:
        path.write_bytes(b"half a file")
    assert read_table(tmp_path).num_rows == 2 and all(p.exists() for p in left)
    assert len(CaseStore(tmp_path, TYPES).load()) == 2
    assert not any(p.exists() for p in left)


def test_a_folder_of_an_earlier_version_one_file_per_case_is_read(tmp_path):
    (tmp_path / CASES_DIR).mkdir()
    for row in rows(0, 4):
        table = rows_table([row], SCHEMA)
        pq.write_table(table, tmp_path / CASES_DIR / f"{row['case_id']}.parquet")
    pq.write_table(rows_table(rows(0, 2), SCHEMA), tmp_path / TABLE)  # its table, older than two of the cases
    store = CaseStore(tmp_path, TYPES)
    assert len(store.load()) == 4
    store.append(batch(4, 1))
    store.write_table()
    again = CaseStore(tmp_path, TYPES)
    assert len(again.load()) == 5 and again.table().num_rows == 5


@pytest.mark.slow
def test_ten_thousand_cases_in_batches_keep_a_bounded_record_to_read(tmp_path, monkeypatch):
    """10^4 cases, 200 batches of 50: the table is consolidated during the sweep whenever
    CONSOLIDATE_AFTER_PARTS parts have piled up, so a rerun reads the table and fewer than that
    many parts; every case is there once, after a kill at any point too."""
    monkeypatch.setattr(store_module, "_REWRITE_SHARE", 1e9)  # consolidate at the part count alone
    store = CaseStore(tmp_path, TYPES)
    store.load()
    reads = []
    for k in range(200):
        store.append(batch(50 * k, 50))
        if k in (9, 150):  # a sweep killed here: what would the next run read?
            probe = CaseStore(tmp_path, TYPES)
            original = pq.read_table
            monkeypatch.setattr(store_module.pq, "read_table", lambda p, *a, **kw: reads.append(p) or original(p, *a, **kw))
            assert len(probe.load()) == 50 * (k + 1)
            monkeypatch.setattr(store_module.pq, "read_table", original)
    assert len(parts(tmp_path)) == 200
    assert len(reads) <= 1 + store_module.CONSOLIDATE_AFTER_PARTS
    through = int(pq.read_metadata(tmp_path / TABLE).metadata[b"auv_cosim.parts_through"])
    assert through == 192  # three consolidations: after parts 64, 128 and 192
    store.write_table()
    table = read_table(tmp_path)
    assert table.num_rows == 10_000 and len(set(table.column("case_id").to_pylist())) == 10_000
    assert table.column("reference.radius").to_pylist()[-1] == 20.0 + 9_999


@pytest.mark.parametrize("count, workers, want", [
    (48, 2, [1] * 48),  # 6000 steps each: one case a batch
    (400, 2, [100, 75, 57, 42, 32, 24, 18, 13, 10, 8, 6, 4, 3, 2, 2, 1, 1, 1, 1]),
])
def test_batches_hold_a_target_of_steps_and_shrink_towards_the_end(count, workers, want):
    from cosim.studies.sweep import batches

    ids = [f"c{i}" for i in range(count)]
    steps = dict.fromkeys(ids, 6000 if count == 48 else 20)
    got = batches(ids, steps, workers)
    assert [len(b) for b in got] == want
    assert [i for b in got for i in b] == ids
    assert all(sum(steps[i] for i in b) <= 5000 or len(b) == 1 for b in got)


def test_a_sweep_rerun_over_a_damaged_record_runs_the_lost_cases_again(spiral_ssp, tmp_path, capsys):
    from cosim.cli import main

    out = tmp_path / "sweep"
    args = ["sweep", "--system", str(spiral_ssp), "--vary", "reference.radius=18,20,22", "--stop-time", "1",
            "--workers", "1", "--no-progress", "--no-plot", "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    part = parts(out)[0]
    _cut(part)
    (out / TABLE).write_bytes(b"PAR1 garbage")
    assert main(args) == 0
    _, err = capsys.readouterr()
    assert f"auv-cosim: warning: {out / TABLE}: cut short or overwritten" in err
    assert f"auv-cosim: warning: {part}: cut short" in err and "its cases are missing from the record and run " \
        "again; moved to" in err
    assert "Traceback" not in err and "thrift" not in err
    table = read_table(out)
    assert sorted(table.column("reference.radius").to_pylist()) == [18.0, 20.0, 22.0]
    assert set(table.column("status").to_pylist()) == {"ok"}

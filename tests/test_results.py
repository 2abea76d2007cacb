"""Recorder, CSV and Parquet results: growth, streaming with bounded memory, exact round trips."""

from __future__ import annotations

import math
import sys

import fmpy.util
import numpy as np
import pytest

from cosim.errors import CosimError
from cosim.engine.results import (
    MissingColumnsError,
    Recorder,
    ResultsError,
    column,
    from_arrays,
    read_csv,
    read_parquet,
    result_dtype,
    write_csv,
    write_parquet,
)
from fmu_src.interface import ETA, TAU

COLUMNS = tuple(column("plant", n) for n in ETA[:3]) + tuple(column("controller", n) for n in TAU)


def awkward_rows(n: int, width: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Times k*h and values that stress a text format: tiny, huge, negative zero, thirds."""
    rng = np.random.default_rng(seed)
    time = np.arange(n) * 0.05
    values = rng.standard_normal((n, width)) * 10.0 ** rng.integers(-12, 12, size=(n, width))
    special = [0.1 + 0.2, 1.0 / 3.0, -0.0, 5e-324, np.finfo(float).max, -np.finfo(float).tiny, 4.4e-7]
    values.flat[: len(special)] = special
    return time, values


def record_all(recorder: Recorder, time: np.ndarray, values: np.ndarray) -> None:
    for t, row in zip(time, values):
        recorder.record(float(t), row)


def as_rows(result: np.ndarray) -> np.ndarray:
    """The result as a 2-D float64 array (time first), for bitwise comparison."""
    return np.column_stack([result[name] for name in result.dtype.names])


def bitwise_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == b.tobytes()


# -- in memory -------------------------------------------------------------------------------


def test_recorder_grows_by_doubling_and_keeps_every_row():
    time, values = awkward_rows(37, len(COLUMNS))
    recorder = Recorder(COLUMNS, capacity_hint=4)
    assert recorder.capacity == 4
    record_all(recorder, time, values)
    assert len(recorder) == 37
    assert recorder.capacity == 64  # 4 -> 8 -> 16 -> 32 -> 64
    result = recorder.result()
    assert result.dtype.names == ("time",) + COLUMNS
    assert result.dtype == result_dtype(COLUMNS)
    assert bitwise_equal(as_rows(result), np.column_stack([time, values]))


def test_recorder_with_exact_hint_never_reallocates():
    recorder = Recorder(COLUMNS, capacity_hint=6001)
    buffer = recorder._buffer
    for k in range(6001):
        recorder.record(k * 0.05, np.full(len(COLUMNS), float(k)))
    assert recorder._buffer is buffer
    result = recorder.result()
    assert result["time"][-1] == 300.0
    assert result["controller.tau.N"][4000] == 4000.0


def test_result_is_a_copy_and_recording_goes_on():
    recorder = Recorder(("a.x",), capacity_hint=2)
    recorder.record(0.0, np.array([1.0]))
    first = recorder.result()
    first["a.x"][0] = -99.0
    recorder.record(0.5, np.array([2.0]))
    second = recorder.result()
    assert second["a.x"].tolist() == [1.0, 2.0]
    assert second["time"].tolist() == [0.0, 0.5]


def test_result_column_subset():
    recorder = Recorder(COLUMNS, capacity_hint=3)
    recorder.record(0.0, np.arange(6.0))
    recorder.record(0.1, np.arange(6.0) + 10)
    subset = recorder.result(columns=["controller.tau.M", "plant.eta.x"])
    assert subset.dtype.names == ("time", "controller.tau.M", "plant.eta.x")
    assert subset["controller.tau.M"].tolist() == [4.0, 14.0]
    assert subset["plant.eta.x"].tolist() == [0.0, 10.0]
    with pytest.raises(MissingColumnsError, match="plant.nu.u"):
        recorder.result(columns=["plant.nu.u"])


def test_record_checks_the_number_of_values_and_closing():
    recorder = Recorder(COLUMNS, capacity_hint=10)
    with pytest.raises(ResultsError, match="got 5 values, expected 6"):
        recorder.record(0.0, np.zeros(5))
    assert len(recorder) == 0
    recorder.record(0.0, np.zeros(6))
    recorder.finish()
    with pytest.raises(ResultsError, match="after finish"):
        recorder.record(0.05, np.zeros(6))
    assert len(recorder.result()) == 1


@pytest.mark.parametrize(
    ("columns", "message"),
    [
        (("time", "a.x"), "'time' is added"),
        (("a.x", "a.x"), "duplicate names a.x"),
        (("a,x",), "comma"),
        (("",), "non-empty"),
        ("plant.eta.x", "sequence of names"),
    ],
)
def test_bad_column_names_are_rejected(columns, message):
    with pytest.raises(ResultsError, match=message) as info:
        Recorder(columns, capacity_hint=1)
    assert isinstance(info.value, CosimError) and isinstance(info.value, ValueError)


# -- streaming -------------------------------------------------------------------------------


def test_streaming_keeps_memory_at_one_chunk_and_file_equals_recording(tmp_path):
    path = tmp_path / "results.csv"
    time, values = awkward_rows(1000, len(COLUMNS), seed=2)
    recorder = Recorder(COLUMNS, capacity_hint=1000, stream_to=path, chunk_rows=16)
    assert recorder.streaming and recorder.capacity == 16
    largest = 0
    for t, row in zip(time, values):
        recorder.record(float(t), row)
        largest = max(largest, recorder.capacity, recorder.buffered_rows)
    assert largest == 16
    assert len(recorder) == 1000
    assert recorder.buffered_rows == 1000 - 62 * 16  # 62 full chunks on disk, 8 rows pending
    assert recorder.finish() == path
    assert recorder.buffered_rows == 0
    back = read_csv(path)
    assert back.dtype.names == ("time",) + COLUMNS
    assert bitwise_equal(as_rows(back), np.column_stack([time, values]))


def test_streamed_chunks_are_on_disk_before_finish(tmp_path):
    path = tmp_path / "partial.csv"
    recorder = Recorder(("a.x", "a.y"), capacity_hint=3, stream_to=path, chunk_rows=16)
    for k in range(40):
        recorder.record(k * 0.1, np.array([k, -k], dtype=float))
        assert recorder.capacity <= 16  # grows 3 -> 6 -> 12 -> 16, then flushes
    # the rows go to a temporary file beside the path, which keeps its old content until finish()
    assert recorder.stream_file.parent == tmp_path and recorder.stream_file != path and not path.exists()
    on_disk = read_csv(recorder.stream_file)
    assert len(on_disk) == 32
    assert on_disk["a.y"].tolist() == [-float(k) for k in range(32)]
    # result() in streaming mode flushes the pending rows and reads the file back
    so_far = recorder.result(columns=["a.x"])
    assert so_far.dtype.names == ("time", "a.x")
    assert so_far["a.x"].tolist() == [float(k) for k in range(40)]
    recorder.finish()
    assert len(read_csv(path)) == 40 and recorder.stream_file == path
    assert [p.name for p in tmp_path.iterdir()] == ["partial.csv"]


def test_failed_run_keeps_what_was_recorded(tmp_path):
    path = tmp_path / "failed.csv"
    with pytest.raises(RuntimeError, match="plant diverged"):
        with Recorder(("plant.eta.x",), capacity_hint=100, stream_to=path, chunk_rows=8) as recorder:
            for k in range(21):
                recorder.record(k * 0.05, np.array([math.exp(k)]))
            raise RuntimeError("plant diverged at t = 1.05 s")
    back = read_csv(path)
    assert len(back) == 21
    assert back["plant.eta.x"][-1] == math.exp(20)
    assert back["time"][-1] == 20 * 0.05


def test_streaming_an_empty_run_gives_a_header_only_file(tmp_path):
    path = tmp_path / "empty.csv"
    Recorder(COLUMNS, capacity_hint=10, stream_to=path).finish()
    assert path.read_text() == ",".join(f'"{n}"' for n in ("time",) + COLUMNS) + "\n"
    back = read_csv(path)
    assert len(back) == 0 and back.dtype.names == ("time",) + COLUMNS


# -- CSV files -------------------------------------------------------------------------------


def test_csv_layout_is_the_fmi_cross_check_one(tmp_path):
    result = from_arrays(
        np.array([0.0, 0.05, 0.1]),
        {"plant.eta.x": [-3.0, 1.0 / 3.0, 4.4e-7], "controller.tau.X": [680.25, -0.0, 66.2]},
    )
    path = write_csv(result, tmp_path / "results.csv")
    lines = path.read_text().splitlines()
    assert lines == [
        '"time","plant.eta.x","controller.tau.X"',
        "0.0,-3.0,680.25",
        "0.05,0.3333333333333333,-0.0",
        "0.1,4.4e-07,66.2",
    ]
    # fmpy's reader of cross-check CSV files reads it to the same numbers
    theirs = fmpy.util.read_csv(path)
    assert theirs.dtype.names == result.dtype.names
    assert bitwise_equal(as_rows(theirs), as_rows(result))


def test_csv_round_trip_is_bitwise_exact(tmp_path):
    time, values = awkward_rows(500, len(COLUMNS), seed=3)
    values[7, 2], values[8, 3], values[9, 4] = np.nan, np.inf, -np.inf
    result = from_arrays(time, {name: values[:, i] for i, name in enumerate(COLUMNS)})
    back = read_csv(write_csv(result, tmp_path / "r.csv"))
    assert back.dtype == result.dtype
    assert bitwise_equal(as_rows(back), as_rows(result))


def test_csv_written_by_fmpy_reads_back(tmp_path):
    result = from_arrays(np.linspace(0.0, 1.0, 11), {"reference.p_d.x": np.sin(np.linspace(0.0, 1.0, 11))})
    fmpy.util.write_csv(tmp_path / "fmpy.csv", result)
    back = read_csv(tmp_path / "fmpy.csv")
    assert back.dtype.names == ("time", "reference.p_d.x")
    np.testing.assert_allclose(back["reference.p_d.x"], result["reference.p_d.x"], rtol=1e-15, atol=0)


def test_read_csv_selects_columns_and_names_missing_ones(tmp_path):
    result = from_arrays(np.arange(4.0), {"a.x": [1.0, 2, 3, 4], "a.y": [5.0, 6, 7, 8], "b.z": [0.0, 0, 0, 1]})
    path = write_csv(result, tmp_path / "r.csv")
    subset = read_csv(path, columns=["b.z", "a.x"])
    assert subset.dtype.names == ("time", "b.z", "a.x")
    assert subset["a.x"].tolist() == [1.0, 2.0, 3.0, 4.0]
    assert subset["b.z"].tolist() == [0.0, 0.0, 0.0, 1.0]
    with pytest.raises(MissingColumnsError) as info:
        read_csv(path, columns=["a.x", "plant.eta.z", "controller.tau.N"])
    assert info.value.missing == ("plant.eta.z", "controller.tau.N")
    assert "plant.eta.z, controller.tau.N" in str(info.value)


def test_read_csv_rejects_files_that_are_not_results(tmp_path):
    no_time = tmp_path / "no_time.csv"
    no_time.write_text('"t","a.x"\n0.0,1.0\n')
    with pytest.raises(ResultsError, match="first column is 't', expected 'time'"):
        read_csv(no_time)
    text = tmp_path / "text.csv"
    text.write_text('"time","a.x"\n0.0,fast\n')
    with pytest.raises(ResultsError, match="not a numeric CSV"):
        read_csv(text)


def test_write_csv_rejects_a_result_without_time_first(tmp_path):
    bad = np.zeros(3, dtype=[("a.x", float), ("time", float)])
    with pytest.raises(ResultsError, match="first field must be 'time'"):
        write_csv(bad, tmp_path / "bad.csv")
    with pytest.raises(ResultsError, match="structured array"):
        write_csv(np.zeros((3, 2)), tmp_path / "bad.csv")


def test_from_arrays_checks_lengths():
    with pytest.raises(ResultsError, match="column 'a.x' has shape \\(2,\\), expected \\(3,\\)"):
        from_arrays(np.arange(3.0), {"a.x": [1.0, 2.0]})


# -- Parquet ---------------------------------------------------------------------------------


def test_parquet_round_trip_is_exact(tmp_path):
    pytest.importorskip("pyarrow")
    time, values = awkward_rows(300, len(COLUMNS), seed=4)
    result = from_arrays(time, {name: values[:, i] for i, name in enumerate(COLUMNS)})
    path = write_parquet(result, tmp_path / "r.parquet")
    back = read_parquet(path)
    assert back.dtype == result.dtype
    assert bitwise_equal(as_rows(back), as_rows(result))
    subset = read_parquet(path, columns=["controller.tau.X"])
    assert subset.dtype.names == ("time", "controller.tau.X")
    assert bitwise_equal(subset["controller.tau.X"], result["controller.tau.X"])


def test_parquet_without_pyarrow_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    result = from_arrays(np.arange(3.0), {"a.x": np.ones(3)})
    with pytest.raises(ImportError, match="write_parquet needs the optional package pyarrow"):
        write_parquet(result, tmp_path / "r.parquet")
    assert not (tmp_path / "r.parquet").exists()

"""Requests that would take more than the machine has: each is refused before it is made, in one
line giving the estimate, the limit and how to set another (``AUV_COSIM_MAX_MEMORY_MB``), and
files that are not files are named for what they are.

The commands that grew without bound run in a child process whose address space is capped at
3 GB, so that a regression fails the test instead of taking the machine's memory.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.engine.master import Master, RunSettings, SimulationError
from cosim.errors import CosimError
from cosim.limits import DEFAULT_MEMORY_LIMIT_MB, memory_limit, streaming_threshold
from cosim.ssp.archive import read_system

CLI = [sys.executable, "-c", "import sys; from cosim.cli import main; sys.exit(main())"]

#: The address space of a child command (bytes): room for Python, numpy, pyarrow and the FMUs.
ADDRESS_SPACE = 3 * 2**30


def _capped() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def cli(args, tmp_path, *, timeout=120, **env):
    """The command in a child process with a capped address space: (status, stdout, stderr)."""
    environment = {**os.environ, "AUV_COSIM_CACHE": str(tmp_path / "cache"), **env}
    proc = subprocess.run([*CLI, *(str(a) for a in args)], capture_output=True, text=True, timeout=timeout,
                          preexec_fn=_capped, env=environment, cwd=tmp_path, stdin=subprocess.DEVNULL)
    return proc.returncode, proc.stdout, proc.stderr


def one_error_line(err: str, command: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"auv-cosim {command}: error: ") and "Traceback" not in err, err
    return lines[0]


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------- the limit itself


def test_the_memory_limit_is_half_the_memory_available_and_results_stream_beyond_1000_mb(monkeypatch):
    monkeypatch.delenv("AUV_COSIM_MAX_MEMORY_MB", raising=False)
    monkeypatch.setattr("cosim.limits.available_memory", lambda: 64 * 10**9)
    assert memory_limit().bytes == 32 * 10**9
    assert str(memory_limit()) == ("the memory limit of 32 GB (half the 64 GB of memory available; "
                                   "AUV_COSIM_MAX_MEMORY_MB sets another)")
    assert streaming_threshold().bytes == DEFAULT_MEMORY_LIMIT_MB * 10**6
    monkeypatch.setattr("cosim.limits.available_memory", lambda: 600 * 10**6)
    assert memory_limit().bytes == streaming_threshold().bytes == 300 * 10**6
    monkeypatch.setattr("cosim.limits.available_memory", lambda: None)
    assert memory_limit().bytes == DEFAULT_MEMORY_LIMIT_MB * 10**6
    monkeypatch.setenv("AUV_COSIM_MAX_MEMORY_MB", "2500")
    assert memory_limit().bytes == streaming_threshold().bytes == 2500 * 10**6
    assert "set by AUV_COSIM_MAX_MEMORY_MB" in str(memory_limit())
    monkeypatch.setenv("AUV_COSIM_MAX_MEMORY_MB", "lots")
    with pytest.raises(CosimError, match="AUV_COSIM_MAX_MEMORY_MB='lots': expected a number of megabytes > 0"):
        memory_limit()


# ----------------------------------------------------------------------------- files that are not files


@pytest.mark.parametrize("command", ["run", "validate"])
def test_a_character_device_as_the_system_is_refused_at_once(tmp_path, command):
    args = ["run", "--system", "/dev/zero", "--out", tmp_path / "o"] if command == "run" else ["validate", "/dev/zero"]
    started = time.monotonic()
    code, out, err = cli(args, tmp_path, timeout=60)
    assert code == 1 and time.monotonic() - started < 30
    if command == "run":
        line = one_error_line(err, "run")
    else:
        assert "Traceback" not in err and err == "", err
        line = out.strip()
    assert "/dev/zero: a character device, not a file; expected an .ssp archive, an .ssd file or a folder " \
           "holding SystemStructure.ssd" in line


@pytest.mark.parametrize("name", ["pipe.ssp", "pipe"])
def test_a_fifo_as_the_system_is_named_as_such_and_never_opened(tmp_path, name):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    code, _, err = cli(["run", "--system", fifo, "--out", tmp_path / "o"], tmp_path, timeout=60)
    assert code == 1
    line = one_error_line(err, "run")
    assert f"{fifo}: a FIFO, not a file; expected an .ssp archive" in line and "no such file" not in line


def test_an_ssd_whose_tree_would_not_fit_in_memory_is_refused_before_it_is_parsed(spiral_ssp, tmp_path, monkeypatch):
    import zipfile

    folder = tmp_path / "unpacked"
    with zipfile.ZipFile(spiral_ssp) as archive:
        archive.extractall(folder)
    ssd = folder / "SystemStructure.ssd"
    text = ssd.read_text()
    ssd.write_text(text.replace("</ssd:System>", "<!--" + "x" * 2_000_000 + "--></ssd:System>"))
    monkeypatch.setenv("AUV_COSIM_MAX_XML_MB", "1")
    with pytest.raises(CosimError) as error:
        read_system(ssd)
    size = ssd.stat().st_size
    assert str(error.value) == (f"{ssd}: an XML document of {size / 1e6:.3g} MB (about {20 * size / 1e6:.3g} MB "
                                f"once parsed), above the limit on XML documents of 1 MB (set by "
                                f"AUV_COSIM_MAX_XML_MB)")
    monkeypatch.delenv("AUV_COSIM_MAX_XML_MB")
    monkeypatch.setattr("cosim.limits.available_memory", lambda: 20 * size)  # a tree of 20 x its size: too big
    with pytest.raises(CosimError, match=r"its tree, 20 times the text, may take half the .* of memory available; "
                                         r"AUV_COSIM_MAX_XML_MB sets another limit"):
        read_system(ssd)
    monkeypatch.setattr("cosim.limits.available_memory", lambda: 40 * size)
    assert read_system(ssd).name == read_system(spiral_ssp).name


def test_a_model_description_above_the_xml_limit_is_refused(fmu_dir, tmp_path, monkeypatch, capsys):
    import zipfile

    big = tmp_path / "Big.fmu"
    with zipfile.ZipFile(fmu_dir / "AUVPlant.fmu") as source, zipfile.ZipFile(big, "w", zipfile.ZIP_DEFLATED) as out:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(b"</fmiModelDescription>", b"<!--" + b"y" * 3_000_000 + b"--></fmiModelDescription>")
            out.writestr(info, data)
    with zipfile.ZipFile(big) as archive:
        size = archive.getinfo("modelDescription.xml").file_size
    monkeypatch.setenv("AUV_COSIM_MAX_XML_MB", "2")
    code, out, _ = run_cli(["validate", big], capsys)
    assert code == 1
    assert out.splitlines() == [f"{big}: 1 problem(s)",
                                f"  - modelDescription.xml: an XML document of {size / 1e6:.3g} MB (about "
                                f"{20 * size / 1e6:.3g} MB once parsed), above the limit on XML documents of 2 MB "
                                f"(set by AUV_COSIM_MAX_XML_MB)"]


# ----------------------------------------------------------------------------- results in memory


def test_reference_refuses_a_run_whose_rows_would_not_fit_in_memory(tmp_path):
    code, _, err = cli(["reference", "--stop-time", "1e9", "--out", tmp_path / "o"], tmp_path)
    assert code == 1
    line = one_error_line(err, "reference")
    assert ("the continuous-time run would hold 20000000001 rows of output every 0.05 s to 1e+09 s in memory "
            "(about 20.5 TB at 1.02 kB a row), above the memory limit of") in line
    assert "above the memory limit of" in line and "AUV_COSIM_MAX_MEMORY_MB sets another" in line
    assert "choose a larger --step or a shorter --stop-time" in line


def test_reference_with_an_astronomical_stop_time_says_so_in_one_line(tmp_path, capsys):
    code, _, err = run_cli(["reference", "--stop-time", "1e300", "--out", tmp_path / "o"], capsys)
    assert code == 1
    line = one_error_line(err, "reference")
    assert "would hold 2e+301 rows of output every 0.05 s to 1e+300 s in memory (about 2.05e+292 TB" in line


def test_a_run_kept_in_memory_is_refused_beyond_the_limit_before_it_starts(spiral_ssp, monkeypatch):
    monkeypatch.setenv("AUV_COSIM_MAX_MEMORY_MB", "1")
    master = Master(read_system(spiral_ssp), RunSettings(step=0.05, stop_time=300.0))
    width = len(master.columns) + 1
    with pytest.raises(SimulationError) as error:
        master.run()
    assert str(error.value) == (f"the run would hold 6001 rows of {width} columns in memory (about "
                                f"{6001 * width * 8 / 1e6:.3g} MB), above the memory limit of 1 MB (set by "
                                f"AUV_COSIM_MAX_MEMORY_MB); stream them to a file (RunSettings(stream_to=...))")
    assert error.value.partial.steps == 0


# ----------------------------------------------------------------------------- sweeps


def test_a_sweep_of_a_billion_samples_is_refused_at_once(tmp_path, spiral_ssp):
    started = time.monotonic()
    code, _, err = cli(["sweep", "--system", spiral_ssp, "--samples", "1000000000", "--uniform", "plant.m=180,220",
                        "--stop-time", "1",
                        "--out", tmp_path / "s"], tmp_path)
    assert code == 1 and time.monotonic() - started < 60
    line = one_error_line(err, "sweep")
    assert "--samples 1000000000: a sweep of 1000000000 cases would hold about 8 TB in memory (8 kB a case)" in line
    assert "above the memory limit of" in line and "at most" in line and "cases fit" in line
    assert not (tmp_path / "s").exists()


def test_a_grid_too_large_for_memory_is_refused_naming_its_axes(tmp_path, capsys, spiral_ssp, monkeypatch):
    monkeypatch.setenv("AUV_COSIM_MAX_MEMORY_MB", "1")
    values = ",".join(str(180 + i) for i in range(400))
    code, _, err = run_cli(["sweep", "--system", spiral_ssp, "--vary", f"plant.m={values}",
                            "--vary", "plant.Y_rdot=1,2", "--stop-time", "1", "--out", tmp_path / "s"], capsys)
    assert code == 1
    line = one_error_line(err, "sweep")
    assert "--vary plant.m (400 values) x --vary plant.Y_rdot (2 values): a sweep of 800 cases would hold " \
           "about 6.4 MB in memory (8 kB a case), above the memory limit of 1 MB (set by " \
           "AUV_COSIM_MAX_MEMORY_MB); at most 125 cases fit" in line
    assert not (tmp_path / "s").exists()


def test_a_sweep_step_whose_cases_would_not_fit_in_memory_is_refused_before_any_case(tmp_path, capsys, spiral_ssp):
    code, _, err = run_cli(["sweep", "--system", spiral_ssp, "--step", "1e-300", "--vary", "plant.m=180,200",
                            "--stop-time", "1", "--out", tmp_path / "s"], capsys)
    assert code == 1
    line = one_error_line(err, "sweep")
    width = len(Master(read_system(spiral_ssp), RunSettings(step=0.05, stop_time=1.0)).columns) + 1
    assert f"--step: step 1e-300 s: each case (to 1 s) would hold 1e+300 rows of {width} columns in memory" in line
    assert "above the memory limit of" in line
    assert not (tmp_path / "s").exists()


def test_an_archive_that_would_not_fit_in_the_free_space_is_refused_before_it_is_unpacked(spiral_ssp, tmp_path,
                                                                                         monkeypatch):
    import shutil
    import zipfile
    from collections import namedtuple

    real = shutil.disk_usage
    usage = namedtuple("usage", "total used free")

    def little_room(path):  # the disk of the unpacked archive has 1 MB free
        return usage(real(path).total, real(path).used, 10**6) if Path(path).is_relative_to(tmp_path) else real(path)

    monkeypatch.setattr("cosim.archives.shutil.disk_usage", little_room)
    with zipfile.ZipFile(spiral_ssp) as archive:
        size = sum(i.file_size for i in archive.infolist())
    with pytest.raises(CosimError) as error:
        from cosim.ssp.archive import read_ssp

        read_ssp(spiral_ssp, tmp_path / "unpacked")
    assert str(error.value) == (f"{spiral_ssp}: expands to {size / 1e6:.4g} MB, more than the 1 MB free in "
                                f"{tmp_path / 'unpacked'}")
    assert not list((tmp_path / "unpacked").rglob("*.fmu"))

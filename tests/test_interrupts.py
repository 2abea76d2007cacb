"""Rude stops: a run killed at any instant leaves the previous results whole; Ctrl-C and SIGTERM
stop a run at the next communication point with a valid partial result and a summary saying so.

Each run is a real ``auv-cosim run`` process on the project's FMUs.
"""

from __future__ import annotations

import json
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.engine.results import read_csv
from cosim.files import LOCK_FILE, SCRATCH_ENV

REPO = Path(__file__).resolve().parent.parent
OUTPUTS = ("results.csv", "summary.json", "trajectory.png", "errors.png", "controls.png")
PNG_END = b"IEND\xaeB`\x82"
CLI = [sys.executable, "-c", "import sys; from cosim.cli import main; sys.exit(main())"]


def env(tmp_path: Path) -> dict[str, str]:
    """This environment with the repository first on PYTHONPATH and a private temporary folder
    (for the command's scratch folder)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    paths = [str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    environment = dict(os.environ, PYTHONPATH=os.pathsep.join(paths), TMPDIR=str(tmp))
    environment.pop(SCRATCH_ENV, None)  # else the command nests its scratch in this process's
    return environment


def folder_state(folder: Path) -> tuple:
    entries = []
    for entry in os.scandir(folder):
        try:
            info = entry.stat(follow_symlinks=False)
        except FileNotFoundError:
            continue
        entries.append((entry.name, info.st_size, info.st_mtime_ns, info.st_ino))
    return tuple(sorted(entries))


def complete(name: str, data: bytes, stop_time: float) -> bool:
    """True if ``data`` is a whole output file of a completed run to ``stop_time``."""
    if name.endswith(".png"):
        return data.startswith(b"\x89PNG") and data.endswith(PNG_END)
    if name == "summary.json":
        summary = json.loads(data)
        return summary["status"] == "completed" and summary["time_reached_s"] == stop_time
    lines = data.decode().splitlines()
    return data.endswith(b"\n") and float(lines[-1].split(",")[0]) == stop_time


@pytest.fixture(scope="module")
def system(fmu_dir):
    return fmu_dir / "spiral.ssp"


@pytest.mark.slow
def test_a_run_killed_while_it_writes_leaves_the_previous_results_whole(system, tmp_path):
    out = tmp_path / "out"
    first = subprocess.run([*CLI, "run", "--system", str(system), "--stop-time", "2", "--out", str(out)],
                           env=env(tmp_path), capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    previous = {name: (out / name).read_bytes() for name in OUTPUTS}
    assert all(complete(name, data, 2.0) for name, data in previous.items())
    kills = []
    for change in (1, 2, 3, 5, 8, 13):  # kill at the n-th change of the folder seen
        state = folder_state(out)
        proc = subprocess.Popen([*CLI, "run", "--system", str(system), "--stop-time", "300", "--out", str(out)],
                                env=env(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        seen = 0
        try:
            while proc.poll() is None:
                now = folder_state(out)
                if now != state:
                    seen, state = seen + 1, now
                    if seen == change:
                        proc.send_signal(signal.SIGKILL)
                        break
        finally:
            proc.wait()
        kills.append((change, proc.returncode, [e[0] for e in state]))
        for name in OUTPUTS:
            data = (out / name).read_bytes()
            assert data == previous[name] or complete(name, data, 300.0), (change, name, len(data))
        # a file that is new is complete, and the files still old are exactly the old ones
        previous = {name: (out / name).read_bytes() for name in OUTPUTS}
    assert any(code == -signal.SIGKILL for _, code, _ in kills), kills
    leftovers = [p.name for p in out.iterdir() if p.name not in OUTPUTS]
    # a killed run leaves its temporaries and its lock file (which the next command takes over)
    assert all(name.endswith(".tmp") or name == LOCK_FILE for name in leftovers), leftovers


def start_on_a_terminal(args, tmp_path):
    """``auv-cosim`` with stderr on a pseudo-terminal (so it shows its progress)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([*CLI, *args], env=env(tmp_path), stdout=subprocess.PIPE, stderr=slave,
                            stdin=subprocess.DEVNULL)
    os.close(slave)
    return proc, master


def read_terminal(master: int, until, limit_s: float = 600.0) -> str:
    """Terminal output up to the first point where ``until(text)`` holds (or the end)."""
    text = ""
    deadline = time.monotonic() + limit_s
    while not until(text) and time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # the other end closed
                break
            if not chunk:
                break
            text += chunk.decode(errors="replace")
    return text


PROGRESS = re.compile(r"t = ([0-9.]+) s of 100000 s")


@pytest.mark.slow
@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_and_sigterm_stop_the_run_at_a_communication_point(system, tmp_path, signum, status):
    out = tmp_path / "out"
    proc, master = start_on_a_terminal(["run", "--system", str(system), "--stop-time", "100000",
                                        "--out", str(out)], tmp_path)
    try:
        shown = read_terminal(master, lambda text: any(float(t) > 0 for t in PROGRESS.findall(text)))
        assert PROGRESS.search(shown), shown  # a long run on a terminal shows its progress
        proc.send_signal(signum)
        stdout, _ = proc.communicate(timeout=600)
        shown += read_terminal(master, lambda text: False, limit_s=5)
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == status, shown
    message = re.search(r"auv-cosim run: interrupted at t = ([0-9.]+) s", shown)
    assert message, shown
    reached = float(message.group(1))
    assert 0 < reached < 100000
    assert "Traceback" not in shown and "fmi2Fatal" not in shown
    result = read_csv(out / "results.csv")
    assert result["time"][-1] == pytest.approx(reached, abs=1e-9)  # the message rounds to 12 digits
    np.testing.assert_allclose(np.diff(result["time"]), 0.05, rtol=1e-9)
    assert np.all(np.isfinite(result["plant.eta.x"]))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert summary["time_reached_s"] == result["time"][-1] and summary["stop_time_s"] == 100000.0
    assert summary["steps"] == len(result) - 1
    assert f"signal {signal.Signals(signum).name}" in summary["error"]
    if reached < 100:
        assert summary["max_error_after_100s_m"] is None
    assert not list((tmp_path / "tmp").glob("auv_cosim_*"))  # temporary FMU folders removed
    assert not list(out.glob(".*.tmp"))


def catches(pid: int, signum: int) -> bool:
    """True if process ``pid`` has a handler for ``signum`` (its SigCgt mask in /proc)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = int(re.search(r"^SigCgt:\s*([0-9a-f]+)$", status, re.M).group(1), 16)
    return bool(mask >> (signum - 1) & 1)


@pytest.mark.slow
def test_a_run_interrupted_before_it_simulates_exits_cleanly(system, tmp_path):
    """SIGTERM as soon as the command handles it (while it reads the system and checks it, a run
    far too long to have finished) ends with status 143 and one line, no traceback."""
    proc = subprocess.Popen([*CLI, "run", "--system", str(system), "--stop-time", "100000", "--out",
                             str(tmp_path / "out")], env=env(tmp_path), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    while proc.poll() is None and not catches(proc.pid, signal.SIGTERM):
        time.sleep(0.01)  # until the command has its handler (its modules are loaded)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "auv-cosim run: interrupted" in err


def test_a_signal_requests_a_stop_and_a_second_one_raises():
    from cosim.engine.interrupts import STOP, exit_status, stop_on_signals

    before = signal.getsignal(signal.SIGTERM)
    with stop_on_signals() as stop:
        assert stop is STOP and not stop.requested
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested and stop.signum == signal.SIGTERM
        assert stop.flag.value == signal.SIGTERM  # what the compiled loop reads
        with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
            os.kill(os.getpid(), signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is before
    assert exit_status(signal.SIGINT) == 130 and exit_status(signal.SIGTERM) == 143
    STOP.clear()


@pytest.mark.parametrize("native", [False, True], ids=["python loop", "compiled loop"])
def test_the_master_stops_at_the_next_communication_point(system, native):
    """A stop requested during the run (here by the progress callback, as a signal handler would
    during an FMU call) ends it after the next recorded point, with the rows of a full run."""
    from cosim.engine.interrupts import StopRequest
    from cosim.engine.master import PROGRESS_POINTS, Master, RunInterrupted, RunSettings
    from cosim.ssp.archive import read_system

    spiral = read_system(system)
    settings = RunSettings(step=0.05, stop_time=300.0)
    full = Master(spiral, settings, compiled_loop=native).run().result
    stop = StopRequest()
    with pytest.raises(RunInterrupted) as info:
        Master(spiral, settings, compiled_loop=native, stop=stop,
               progress=lambda t: stop.request(signal.SIGINT)).run()
    # Python loop: asked at the first point, stops at the second; compiled loop: asked after the
    # first block, stops at the first point of the next one
    point = PROGRESS_POINTS if native else 1
    partial = info.value.partial
    assert info.value.time == pytest.approx(point * 0.05, abs=1e-12) and info.value.signum == signal.SIGINT
    assert len(partial.result) == point + 1 and partial.steps == point and not partial.completed
    assert partial.error == f"interrupted at t = {point * 0.05:.12g} s by signal SIGINT"
    np.testing.assert_array_equal(partial.result.view(np.float64), full[: point + 1].view(np.float64))


@pytest.mark.slow
@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_sweep_removes_the_unpacked_fmus_of_its_workers(system, tmp_path, signum, status):
    out = tmp_path / "sweep"
    radii = ",".join(str(r) for r in range(20, 36))
    proc = subprocess.Popen([*CLI, "sweep", "--vary", f"reference.radius={radii}", "--stop-time", "3000",
                             "--workers", "2", "--no-progress", "--system", str(system), "--out", str(out)],
                            env=env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    scratch = tmp_path / "tmp"
    deadline = time.monotonic() + 600
    while len(list(scratch.rglob("modelDescription.xml"))) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)  # until the workers have unpacked their FMUs
    unpacked = list(scratch.rglob("modelDescription.xml"))
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=600)
    assert len(unpacked) >= 3, err
    assert proc.returncode == status, err
    assert "interrupted: rerun the same command" in err
    assert not list(scratch.glob("auv_cosim_*")), list(scratch.rglob("*"))[:20]


@pytest.mark.slow
def test_an_interrupted_reference_run_exits_143_and_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_text("previous\n")
    proc = subprocess.Popen([*CLI, "reference", "--stop-time", "100000", "--out", str(out)], env=env(tmp_path),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while proc.poll() is None and not catches(proc.pid, signal.SIGTERM):
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 143, err
    assert err.splitlines()[-1] == ("auv-cosim reference: interrupted by signal SIGTERM; the outputs already "
                                    "written are complete, the others were not written")
    assert "Traceback" not in err
    assert [p.name for p in out.iterdir()] == ["results.csv"] and (out / "results.csv").read_text() == "previous\n"


#: The installed program, whose modules are imported after Python starts (as a user runs it).
PROGRAM = Path(sys.executable).parent / "auv-cosim"


#: A sitecustomize module that sends the process SIGINT a set time after Python has started (its
#: own start, which no program can guard, is over once sitecustomize runs).
SIGINT_AFTER_START = """
import os, signal, threading, time

def _interrupt():
    time.sleep(float(os.environ["AUV_COSIM_TEST_SIGINT_AFTER"]))
    os.kill(os.getpid(), signal.SIGINT)

threading.Thread(target=_interrupt, daemon=True).start()
"""


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.01, 0.03, 0.06, 0.1, 0.15, 0.25, 0.4])
def test_ctrl_c_while_the_program_starts_ends_it_in_one_line(system, tmp_path, delay):
    """SIGINT at any instant of the start (the imports of numpy, fmpy and the command's modules,
    the reading of the system, the run): status 130 and at most one line, never a traceback."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(SIGINT_AFTER_START)
    environment = env(tmp_path)
    environment["PYTHONPATH"] = os.pathsep.join([str(hook), environment["PYTHONPATH"]])
    environment["AUV_COSIM_TEST_SIGINT_AFTER"] = str(delay)
    proc = subprocess.run([str(PROGRAM), "run", "--system", str(system), "--stop-time", "300", "--no-plot",
                           "--out", str(tmp_path / "out")], env=environment, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr and len(proc.stderr.splitlines()) == 1, proc.stderr


@pytest.mark.slow
def test_a_second_ctrl_c_during_a_long_fmu_step_ends_in_one_line(system, tmp_path):
    """The plant's step of 10^5 s (2 million substeps, allowed by raising max_substeps) takes tens
    of seconds; the second Ctrl-C breaks into it. The command says so in one line; the FMU's
    traceback goes to summary.json only."""
    out = tmp_path / "out"
    proc = subprocess.Popen([*CLI, "run", "--system", str(system), "--step", "100000", "--stop-time", "200000",
                             "--param", "plant.max_substeps=1e7", "--out", str(out)], env=env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    while proc.poll() is None and not catches(proc.pid, signal.SIGINT):
        time.sleep(0.01)
    time.sleep(3.0)  # well inside the first step
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, err
    [line] = err.splitlines()
    assert line.startswith("auv-cosim run: interrupted by signal SIGINT during an FMU call: component 'plant' "
                           "(AUVPlant.fmu): fmi2DoStep returned fmi2Error at t = 0.0 s"), line
    assert "Traceback" not in line and line.endswith("the FMU's whole log in summary.json")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "Traceback (most recent call last)" in summary["error"]


def _signal_once_the_results_are_written(proc, out: Path, signum: int) -> None:
    """Send ``signum`` to ``proc`` as soon as ``out/results.csv`` appears: the figures, drawn
    beside the writing of the results, are not all drawn yet, summary.json comes next."""
    while proc.poll() is None and not (out / "results.csv").exists():
        time.sleep(0.002)
    proc.send_signal(signum)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["run", "reference"])
@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stop_requested_while_the_figures_are_drawn_is_not_ignored(system, tmp_path, command, signum, status):
    out = tmp_path / "out"
    args = ["run", "--system", str(system)] if command == "run" else ["reference"]
    proc = subprocess.Popen([*CLI, *args, "--stop-time", "300", "--out", str(out)], env=env(tmp_path),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _signal_once_the_results_are_written(proc, out, signum)
    _, err = proc.communicate(timeout=600)
    name = signal.Signals(signum).name
    assert proc.returncode == status, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    [line] = lines
    assert line.startswith(f"auv-cosim {command}: interrupted by signal {name} after the last communication "
                           f"point, while the outputs were written: results.csv and the metrics are complete"), line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["error"] in line
    assert summary["time_reached_s"] == 300.0 and summary["final_error_m"] is not None
    drawn = [n for n in ("trajectory.png", "errors.png", "controls.png") if (out / n).exists()]
    undrawn = [n for n in ("trajectory.png", "errors.png", "controls.png") if n not in drawn]
    assert undrawn, drawn  # the signal came before the last figure
    assert summary["error"].endswith(f"; not drawn: {', '.join(undrawn)}")
    assert read_csv(out / "results.csv")["time"][-1] == 300.0

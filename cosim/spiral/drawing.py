"""A run's figures drawn beside the command: in a process forked before the run, which imports
matplotlib while the co-simulation runs and draws while the command writes the results.

:class:`FigureDrawer` is made before the run, given the result once
the run has ended (:meth:`FigureDrawer.draw`) and waited for (:meth:`FigureDrawer.wait`), which
returns the paths written, as :func:`cosim.spiral.figures.plot_all` does. Where a child process
cannot be forked safely (no ``fork``, or the process runs other threads, which a forked child
would inherit half-way through what they do), or cannot be forked at all, it draws them in the
command's own process when waited for: the figures are the same either way.

A stop asked while the figures are drawn (``stop()`` true, or ``KeyboardInterrupt`` in the
command) ends the child at once: the figure being drawn is not written (its temporary file is
removed), those written stay, and :attr:`FigureDrawer.drawn` lists them.

This module does not import matplotlib: the command imports it only if it draws in its own
process.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from cosim.engine.interrupts import start_child
from cosim.errors import CosimError
from cosim.spiral.summary import (CURRENT_COLUMNS, ESTIMATE_COLUMNS, FIGURE_FILES, ROLL_COLUMN, SEGMENT_COLUMN,
                                  TRACKING_COLUMNS)


#: Every column the figures read besides time: all a child process is sent of a result.
DRAWN_COLUMNS = (*TRACKING_COLUMNS, ROLL_COLUMN, *CURRENT_COLUMNS, *ESTIMATE_COLUMNS, SEGMENT_COLUMN)

_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class _Stopped(BaseException):
    """Raised in the child by SIGTERM: the command asked it to stop."""


def drawn_columns(result: np.ndarray) -> np.ndarray:
    """``result`` with only its time and the :data:`DRAWN_COLUMNS` it has (a copy)."""
    names = result.dtype.names or ()
    keep = [names[0], *(name for name in DRAWN_COLUMNS if name in names)]
    return np.ascontiguousarray(result[keep]) if len(keep) < len(names) else result


def can_fork() -> bool:
    """Whether a child forked now would be sound: Linux, and no thread but this one."""
    return sys.platform.startswith("linux") and threading.active_count() == 1


class FigureDrawer:
    """Draws one run's figures (see the module doc). ``fork=False`` draws in this process."""

    def __init__(self, fork: bool = True) -> None:
        self._process = None
        self._conn = None
        self._job: tuple | None = None
        self._sent = False
        self.drawn: list[Path] = []
        if fork and can_fork():
            try:
                self._start()
            except OSError:  # no memory or too many processes: drawn here
                self._process = self._conn = None

    @property
    def forked(self) -> bool:
        return self._process is not None

    def _start(self) -> None:
        context = multiprocessing.get_context("fork")
        ours, theirs = context.Pipe(duplex=True)
        process = context.Process(target=_serve, args=(theirs, os.getpid()), name="auv-cosim-figures", daemon=True)
        start_child(process, _SIGNALS)  # the command's handlers of SIGINT and SIGTERM never run in it
        theirs.close()
        self._process, self._conn = process, ours

    def draw(self, result: np.ndarray, out: Path | str, *, title: str | None = None,
             waypoints: Sequence[Sequence[float]] | None = None) -> None:
        """Have the figures of ``result`` drawn into ``out`` (at once in the child; here, when waited for)."""
        self._job = (drawn_columns(result), str(out), title,
                     None if waypoints is None else [tuple(float(x) for x in tuple(w)[:3]) for w in waypoints])  # x, y, z
        self._out, self._since = Path(out), time.time_ns()
        if self._process is not None:
            try:
                self._conn.send(self._job)
                self._sent = True
            except OSError:  # the child is gone: drawn here
                self._abandon()

    def wait(self, stop: Callable[[], bool] | None = None) -> list[Path]:
        """The figures, once drawn: the paths written, in the order of ``FIGURE_FILES``; fewer
        when ``stop()`` became true (asked every few milliseconds) or on ``KeyboardInterrupt``."""
        if self._job is None:
            return self.drawn
        if not self._sent:
            from cosim.spiral.figures import plot_all  # matplotlib

            result, out, title, waypoints = self._job
            self._job = None
            for path in plot_all(result, out, title=title, waypoints=waypoints, stop=stop):
                self.drawn.append(path)
            return self.drawn
        stopped = False
        try:
            while True:
                if not stopped and stop is not None and stop():
                    self._terminate()
                    stopped = True
                if not self._conn.poll(0.01):
                    continue
                kind, value = self._conn.recv()
                if kind == "path":
                    self.drawn.append(Path(value))
                elif kind == "error":
                    if stopped:  # what the stop broke into (matplotlib's state, half drawn)
                        self._collect()
                        break
                    raise CosimError(f"drawing the figures failed: {value}")
                elif kind == "stopped":
                    self._collect()
                    break
                else:  # "done"
                    break
        except (EOFError, OSError):
            if not stopped:
                raise CosimError(f"the process drawing the figures ended ({_ending(self._process)})") from None
            self._collect()
        except BaseException:
            self._terminate()
            self._collect()
            raise
        finally:
            self._job = None
        self._sent = False
        return self.drawn

    def abort(self) -> list[Path]:
        """Stop drawing now (after a stop asked outside :meth:`wait`): the paths written so far."""
        if self._sent:
            self._terminate()
            self._collect()
            self._sent = False
        self._job = None
        return self.drawn

    def _terminate(self) -> None:
        if self._process is not None and self._process.is_alive():
            try:
                os.kill(self._process.pid, signal.SIGTERM)
            except OSError:
                pass

    def _collect(self) -> None:
        """After a stop: wait for the child to end, then the figures it put in place. A figure
        renamed into place in the instant before the stop may not have been reported: the
        folder is what counts, every figure file made since :meth:`draw`."""
        deadline = time.monotonic() + 10.0
        try:
            while time.monotonic() < deadline and self._conn.poll(max(0.0, deadline - time.monotonic())):
                kind, _ = self._conn.recv()
                if kind not in ("path", "error"):
                    break
        except (EOFError, OSError):
            pass
        if self._process is not None:
            self._process.join(max(0.0, deadline - time.monotonic()))
        self.drawn = [path for path in (self._out / name for name in FIGURE_FILES) if made_since(path, self._since)]

    def _abandon(self) -> None:
        self._terminate()
        self.close()
        self._sent = False

    def close(self) -> None:
        """End the child (asked if idle, else terminated: its figure is not written) and reap it."""
        process, conn = self._process, self._conn
        if process is None:
            return
        if self._sent:  # drawing, never waited for (the command failed or was stopped)
            self._terminate()
        self._process = self._conn = None
        self._sent = False
        try:
            conn.send(None)
        except OSError:
            pass
        process.join(5.0)
        if process.is_alive():
            process.kill()
            process.join()
        conn.close()

    def __enter__(self) -> FigureDrawer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def made_since(path: Path, since_ns: int) -> bool:
    """Whether ``path`` was put in place at or after ``since_ns`` (``time.time_ns()``)."""
    try:
        return path.stat().st_mtime_ns >= since_ns - 10_000_000  # (the file system's clock, to 10 ms)
    except OSError:
        return False


def _ending(process) -> str:
    code = None if process is None else process.exitcode
    if code is not None and code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


#: Set by SIGTERM in the child: the stop holds also where Python could not raise it (see :func:`_unraisable`).
_stop_asked = False


def _raise_stopped(signum, frame) -> None:
    """SIGTERM in the child: stop once (later ones are ignored: the command kills a child that
    does not end), wherever the drawing is."""
    global _stop_asked
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _stop_asked = True
    raise _Stopped()


def _stop_asked_now() -> bool:
    return _stop_asked


def _unraisable(hook) -> None:
    """``sys.unraisablehook`` of the child: a stop raised where Python cannot raise it (in a
    ``__del__``, a weakref callback, ...) is not printed; :data:`_stop_asked` keeps it, and the
    drawing stops before its next figure."""
    if not isinstance(hook.exc_value, _Stopped):
        sys.__unraisablehook__(hook)


def _check_stop() -> None:
    """Raise the stop that was asked and swallowed where it came (see :func:`_unraisable`)."""
    if _stop_asked:
        raise _Stopped()


class _Helper:
    """``draw()`` in a process forked from the child (:meth:`start`); :meth:`wait` is the path
    it wrote (or None), or raises what it raised; :meth:`stop` ends it."""

    def __init__(self) -> None:
        self.pid: int | None = None
        self._read: int | None = None

    def start(self, draw: Callable[[], list[Path]]) -> None:
        """Fork the helper. SIGTERM is held while it forks, so that a stop that comes then is
        raised once :attr:`pid` is known, and :meth:`stop` ends the helper (else it would go on
        drawing, orphaned, and put its figure in place after the command ended)."""
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
        try:
            self._read, write = os.pipe()
            self.pid = os.fork()
        finally:
            if self.pid != 0:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
        if self.pid == 0:  # the helper: draw, say what came of it, and end without cleaning up
            code = 1
            try:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
                os.close(self._read)
                paths = draw()
                _check_stop()
                os.write(write, ("path\n" + (str(paths[0]) if paths else "")).encode())
                code = 0
            except _Stopped:
                pass
            except BaseException as exc:  # noqa: BLE001 - reported to the child, which raises it
                try:
                    os.write(write, f"error\n{type(exc).__name__}: {exc}".encode()[:4000])
                except OSError:
                    pass
            finally:
                os._exit(code)
        os.close(write)

    def wait(self) -> str | None:
        chunks = []
        while chunk := os.read(self._read, 4096):
            chunks.append(chunk)
        os.close(self._read)
        os.waitpid(self.pid, 0)
        self.pid = None  # reaped: nothing to stop
        kind, _, value = b"".join(chunks).decode().partition("\n")
        if kind == "error":
            raise RuntimeError(value)
        return value or None

    def stop(self) -> None:
        if self.pid is None:
            return
        try:
            os.kill(self.pid, signal.SIGTERM)
            os.waitpid(self.pid, 0)
        except OSError:
            pass
        try:
            os.close(self._read)
        except OSError:  # closed by wait()
            pass


#: The figure a second process draws, beside the other two: the costliest (about 40 % of the drawing).
APART = "controls.png"


def _serve(conn, parent: int) -> None:
    """The child: import matplotlib, then draw the one job the command sends (None: nothing):
    :data:`APART` in a process forked from this one (matplotlib imported), the others here, so
    that the drawing takes both cores once the command has written its results."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the command's to handle
    signal.signal(signal.SIGTERM, _raise_stopped)
    sys.unraisablehook = _unraisable
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
    helper = None
    try:
        from cosim.spiral import figures  # matplotlib, while the command runs its loop

        while True:
            if not conn.poll(1.0):
                if os.getppid() != parent:  # the command is gone
                    return
                continue
            job = conn.recv()
            if job is None:
                return
            result, out, title, waypoints = job
            helper = _Helper()
            helper.start(lambda: figures.plot_all(result, out, title=title, waypoints=waypoints, only=(APART,),
                                                  stop=_stop_asked_now))
            for path in figures.plot_all(result, out, title=title, waypoints=waypoints,
                                         only=[n for n in figures.FIGURE_FILES if n != APART],
                                         written=lambda path: conn.send(("path", str(path))), stop=_stop_asked_now):
                pass
            _check_stop()
            apart = helper.wait()
            helper = None
            if apart:
                conn.send(("path", apart))
            conn.send(("done", None))
    except _Stopped:
        if helper is not None:
            helper.stop()
        try:
            conn.send(("stopped", None))
        except OSError:
            pass
    except (EOFError, OSError, KeyboardInterrupt):
        return
    except Exception as exc:  # noqa: BLE001 - reported to the command, which raises it
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        except OSError:
            pass


__all__ = ["CURRENT_COLUMNS", "DRAWN_COLUMNS", "ESTIMATE_COLUMNS", "FIGURE_FILES", "FigureDrawer", "ROLL_COLUMN", "can_fork", "made_since",
           "drawn_columns"]

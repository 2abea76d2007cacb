"""Stopping a run at the next communication point on Ctrl-C (SIGINT) or SIGTERM.

A signal must not raise inside an FMU: the Python FMUs run in this interpreter, so a
``KeyboardInterrupt`` raised by the default handler lands in the middle of an FMI call and the
FMU reports ``fmi2Fatal``. :func:`stop_on_signals` installs handlers that only set the
process-wide :data:`STOP` request; a master given it (``Master(..., stop=STOP)``, as the
command line does) checks it at every communication point (the compiled loop reads the same
flag through a pointer), stops after recording that point and raises
:class:`~cosim.engine.master.RunInterrupted` with the rows so far. A second signal of
the same kind while a stop is pending raises ``KeyboardInterrupt`` at once, for a run stuck
inside one FMU call.
"""

from __future__ import annotations

import ctypes
import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

__all__ = ["STOP", "StopRequest", "exit_status", "signal_name", "start_child", "stop_on_signals"]

#: The signals that request a stop.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def exit_status(signum: int) -> int:
    """The shell's exit status of a command ended by ``signum``: 128 + its number (130, 143)."""
    return 128 + int(signum)


class StopRequest:
    """A request to stop at the next communication point, and the signal that made it.

    :attr:`flag` is a C ``int`` that the compiled stepping loop reads; it is non-zero (the
    signal number) once a stop is requested.
    """

    def __init__(self) -> None:
        self.flag = ctypes.c_int(0)

    @property
    def requested(self) -> bool:
        return self.flag.value != 0

    @property
    def signum(self) -> int | None:
        return self.flag.value or None

    def request(self, signum: int) -> None:
        self.flag.value = int(signum)

    def clear(self) -> None:
        self.flag.value = 0

    def pointer(self):
        """The flag's address, for the compiled loop."""
        return ctypes.pointer(self.flag)


#: The process-wide stop request the master checks.
STOP = StopRequest()


def start_child(process, signals: Sequence[int] = SIGNALS) -> None:
    """Start a forked ``multiprocessing`` process with ``signals`` blocked for the instant of the
    fork. A forked child inherits the command's handlers of SIGINT and SIGTERM: a signal right
    after the fork, before the child's own code has set its handlers, would run the command's
    handler (or raise KeyboardInterrupt) in the child. So the child starts with them blocked and
    unblocks them (``signal.pthread_sigmask(signal.SIG_UNBLOCK, ...)``) once its handlers are set."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, set(signals))
    try:
        process.start()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextmanager
def stop_on_signals(signals: Sequence[int] = SIGNALS, stop: StopRequest = STOP, *,
                    clear: bool = True) -> Iterator[StopRequest]:
    """Within the block, each of ``signals`` requests a stop instead of its default action.

    The previous handlers come back on leaving the block; the request is cleared on entry unless
    ``clear`` is false (a request already made stands). Outside the main thread (where Python
    allows no signal handlers) the block runs unchanged.
    """
    if clear:
        stop.clear()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.signum == signum:  # the second time: do not wait for the loop
            raise KeyboardInterrupt(signal_name(signum))
        stop.request(signum)

    previous = {}
    try:
        for signum in signals:
            previous[signum] = signal.signal(signum, handler)
        yield stop
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)
        # the flag is kept for the caller to read after the block; the next block clears it

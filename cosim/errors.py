"""Exceptions of the co-simulation layer.

Every error derives from :class:`CosimError` and from the built-in class that fits, so callers
may catch either the project's base class or the usual ``ValueError``/``RuntimeError``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from os import PathLike

#: Names of the FMI status codes, by FMI major version (index = status value).
_FMI_STATUS_NAMES = {
    "fmi2": ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"),
    "fmi3": ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal"),
}


class CosimError(Exception):
    """Base class of every error raised by the ``cosim`` package."""


class SSPError(CosimError, ValueError):
    """A malformed, truncated or unsupported SSP/SSD file.

    ``path`` is the file (for a file inside an archive: ``archive.ssp/member``), ``line`` the
    line of the offending element when known.
    """

    def __init__(self, message: str, *, path: str | PathLike[str] | None = None,
                 line: int | None = None) -> None:
        self.message = message
        self.path = None if path is None else str(path)
        self.line = line
        location = self.path or ""
        if line is not None:
            location = f"{location}, line {line}" if location else f"line {line}"
        super().__init__(f"{location}: {message}" if location else message)


class SystemCheckError(CosimError, ValueError):
    """A system that fails the pre-flight check; ``problems`` lists every problem found."""

    def __init__(self, problems: Iterable[str], system: str | None = None) -> None:
        self.problems = list(problems)
        self.system = system
        subject = f"system '{system}'" if system else "system"
        count = len(self.problems)
        header = f"{subject}: {count} problem{'s' if count != 1 else ''}:"
        super().__init__("\n".join([header, *(f"  - {p}" for p in self.problems)]))


class FMUError(CosimError, RuntimeError):
    """An FMI call that did not return OK.

    ``status`` is the FMI status name (``"fmi2Error"``); an integer status is translated
    using the FMI version prefix of ``function``. The message holds the FMU's whole ``log``
    (a Python FMU's traceback, say); :attr:`brief` is the same message in one line, with the
    first line of each log message (:func:`brief_log`).
    """

    def __init__(self, component: str, function: str, status: str | int,
                 time: float | None = None, log: str | None = None,
                 fmu: str | None = None, messages: Sequence[str] = ()) -> None:
        self.component = component
        self.function = function
        self.status = _status_name(function, status)
        self.time = time
        self.log = log
        self.fmu = fmu
        who = f"component '{component}'" + (f" ({fmu})" if fmu else "")
        message = f"{who}: {function} returned {self.status}"
        if time is not None:
            message += f" at t = {_format_time(time)} s"
        brief = brief_log(messages or ([log] if log else []))
        self.brief = message + (f"; last log message: {brief}" if brief else "")
        if log:
            message += f"; last log message: {log}"
        super().__init__(message)


def brief_log(messages: Sequence[str]) -> str:
    """Log messages in one line: the first line of each, joined by `` | ``; a message that is a
    Python traceback gives its last line (the exception) unless another message says more."""
    lines, tracebacks = [], []
    for text in messages:
        text = text.strip()
        if not text:
            continue
        if text.startswith(_TRACEBACK):
            tracebacks.append(text.splitlines()[-1].strip())
        else:
            lines.append(text.splitlines()[0].strip())
    return " | ".join(lines or tracebacks)


_TRACEBACK = "Traceback (most recent call last):"


def one_line(text: str) -> str:
    """A stored error message in one line: its first line, without the head of a traceback
    that an FMU's log message may end it with (`` | Traceback (most recent call last):``)."""
    lines = text.strip().splitlines()
    first = lines[0] if lines else ""
    return first.removesuffix(_TRACEBACK).rstrip().removesuffix("|").rstrip()


def brief(error: BaseException) -> str:
    """An error in one line: :attr:`FMUError.brief`, else the first line of its message."""
    if isinstance(error, FMUError):
        return error.brief
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


class FMULoadError(CosimError, RuntimeError):
    """An FMU that cannot be loaded for a component (no co-simulation interface, a binary that
    is missing or does not load); the message names the component, the FMU and the cause."""

    def __init__(self, component: str, fmu: str, cause: str) -> None:
        self.component, self.fmu, self.cause = component, fmu, cause
        super().__init__(f"component '{component}' ({fmu}): cannot load the FMU: {cause}")


def _status_name(function: str, status: str | int) -> str:
    if isinstance(status, str):
        return status
    names = _FMI_STATUS_NAMES.get(function[:4], _FMI_STATUS_NAMES["fmi2"])
    return names[status] if 0 <= status < len(names) else f"status {status}"


def _format_time(time: float) -> str:
    text = format(float(time), ".12g")
    return text if any(c in text for c in ".eEn") else text + ".0"

"""How much of the machine a command may take: the memory limit, and what the machine has.

Everything a command holds in memory in proportion to its request -- a run's results kept in
memory, the rows of a continuous-time run, a sweep's cases and their table -- is estimated
before it is made and compared with one limit, :func:`memory_limit`: ``$AUV_COSIM_MAX_MEMORY_MB``
megabytes when set, else half the memory the machine has available when the command asks
(``MemAvailable`` of ``/proc/meminfo``, within the limit of the control group the process runs
in). A request beyond it is refused with a message giving the estimate, the limit, how the limit
was set and how to set another. A run's results stream to disk beyond
:func:`streaming_threshold` (:data:`DEFAULT_MEMORY_LIMIT_MB`, or less on a machine with less).

An XML document (an SSD, a model description) is measured before it is parsed against
:func:`xml_limit`: its tree must fit in half the memory available, unless
``$AUV_COSIM_MAX_XML_MB`` sets the largest document in megabytes.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from cosim.errors import CosimError

__all__ = ["DEFAULT_MEMORY_LIMIT_MB", "DEFAULT_XML_LIMIT_MB", "Limit", "LimitError", "MEMORY_LIMIT_ENV",
           "XML_LIMIT_ENV", "XML_PARSE_FACTOR", "available_memory", "count_text", "memory_limit", "setting",
           "size_text", "streaming_threshold", "xml_limit"]

#: Results up to this size (MB, 10^6 bytes) are kept in memory, larger ones streamed to disk; the
#: memory limit where the machine does not say how much memory it has.
DEFAULT_MEMORY_LIMIT_MB = 1000
#: The environment variable that sets another memory limit (MB).
MEMORY_LIMIT_ENV = "AUV_COSIM_MAX_MEMORY_MB"

#: Bytes of memory an XML document takes once parsed, per byte of its text: lxml's tree, then
#: fmpy's model description of it (15 to 18 measured on model descriptions of 10^4 and 3*10^4
#: variables).
XML_PARSE_FACTOR = 20
#: The environment variable that sets the largest XML document a command reads (MB of text).
XML_LIMIT_ENV = "AUV_COSIM_MAX_XML_MB"
#: That limit where the machine does not say how much memory it has (MB).
DEFAULT_XML_LIMIT_MB = 256


class LimitError(CosimError, ValueError):
    """A request beyond a limit, or a limit set to something that is not one; the message
    gives the figures and how to set another limit."""


def size_text(count: float) -> str:
    """A byte count for a message: ``1.5 GB``, ``820 kB``."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if count >= scale:
            return f"{count / scale:.3g} {unit}"
    return f"{count:.0f} B"


def count_text(count: int | float) -> str:
    """A count for a message: ``1000000`` as is, a count too long to read as ``2e+301``."""
    return f"{count:.3g}" if count >= 1e12 else f"{int(count)}"


def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _cgroup_room() -> int | None:
    """What the control group of this process may still take (cgroup v2), if it is limited."""
    try:
        line = Path("/proc/self/cgroup").read_text().splitlines()[0]
        folder = Path("/sys/fs/cgroup") / line.split("::", 1)[1].lstrip("/")
        limit = (folder / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(0, int(limit) - int((folder / "memory.current").read_text()))
    except (OSError, ValueError, IndexError):
        return None


#: How long a reading of the available memory stands, in s (a sweep's worker asks for every case,
#: and each reading opens three files).
MEMORY_READING_S = 0.5
_reading: tuple[float, int | None] | None = None  # (time.monotonic() of the reading, the bytes)


def available_memory() -> int | None:
    """The bytes of memory the machine has available now (None if it does not say), read at most
    :data:`MEMORY_READING_S` ago."""
    global _reading
    now = time.monotonic()
    if _reading is None or not 0.0 <= now - _reading[0] < MEMORY_READING_S:
        figures = [f for f in (_meminfo_available(), _cgroup_room()) if f is not None]
        _reading = (now, min(figures) if figures else None)
    return _reading[1]


@dataclass(frozen=True)
class Limit:
    """A limit in bytes, how it was set and what it is called (for messages)."""

    bytes: int
    origin: str
    name: str = "the memory limit"

    def __str__(self) -> str:
        return f"{self.name} of {size_text(self.bytes)} ({self.origin})"


def setting(variable: str, unit: str) -> float | None:
    """The number ``$variable`` sets (a limit in ``unit``, "megabytes" or "seconds"), None if it is
    not set; a :class:`LimitError` if it is not a finite number > 0."""
    text = os.environ.get(variable, "").strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < float("inf"):
        raise LimitError(f"{variable}={text!r}: expected a number of {unit} > 0")
    return value


def _megabytes(variable: str) -> int | None:
    """``$variable`` in bytes if it is set (:func:`setting` in megabytes)."""
    megabytes = setting(variable, "megabytes")
    return None if megabytes is None else int(megabytes * 10**6)


def memory_limit() -> Limit:
    """The memory limit of this command (see the module doc); a :class:`LimitError` if
    ``$AUV_COSIM_MAX_MEMORY_MB`` is set to something else than a number of megabytes > 0."""
    given = _megabytes(MEMORY_LIMIT_ENV)
    if given is not None:
        return Limit(given, f"set by {MEMORY_LIMIT_ENV}")
    available = available_memory()
    if available is None:
        return Limit(DEFAULT_MEMORY_LIMIT_MB * 10**6, f"the default where the machine does not say how much memory "
                                                      f"it has; {MEMORY_LIMIT_ENV} sets another")
    return Limit(available // 2, f"half the {size_text(available)} of memory available; {MEMORY_LIMIT_ENV} sets another")


def streaming_threshold() -> Limit:
    """The size beyond which a run's results are streamed to disk rather than kept in memory:
    ``$AUV_COSIM_MAX_MEMORY_MB`` when set, else the smaller of :data:`DEFAULT_MEMORY_LIMIT_MB` and
    :func:`memory_limit`."""
    limit = memory_limit()
    if os.environ.get(MEMORY_LIMIT_ENV, "").strip() or limit.bytes <= DEFAULT_MEMORY_LIMIT_MB * 10**6:
        return limit
    return Limit(DEFAULT_MEMORY_LIMIT_MB * 10**6, f"the default; {MEMORY_LIMIT_ENV} sets another")


def xml_limit() -> Limit:
    """The largest XML document (bytes of text) a command parses: ``$AUV_COSIM_MAX_XML_MB``
    megabytes when set, else the size whose tree (:data:`XML_PARSE_FACTOR` times the text) takes
    half the memory available (:data:`DEFAULT_XML_LIMIT_MB` where the machine does not say)."""
    given = _megabytes(XML_LIMIT_ENV)
    if given is not None:
        return Limit(given, f"set by {XML_LIMIT_ENV}", "the limit on XML documents")
    available = available_memory()
    if available is None:
        return Limit(DEFAULT_XML_LIMIT_MB * 10**6, f"the default; {XML_LIMIT_ENV} sets another",
                     "the limit on XML documents")
    return Limit(available // 2 // XML_PARSE_FACTOR,
                 f"its tree, {XML_PARSE_FACTOR} times the text, may take half the {size_text(available)} of "
                 f"memory available; {XML_LIMIT_ENV} sets another limit", "the limit on XML documents")

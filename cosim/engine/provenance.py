"""How a result was made: the record kept in ``summary.json`` under ``provenance``.

It holds the command line, the system file with its SHA-256 (and the SHA-256 of every FMU
given with ``--replace``), every ``--param``, the algorithm, step and stop time, the versions
of auv-cosim, fmpy, pythonfmu, pythonfmu3, numpy and Python, the platform, and the start and
end times (UTC, ISO 8601), so that a result file can be traced to what produced it.
"""

from __future__ import annotations

import hashlib
import platform
import shlex
import sys
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from importlib import metadata
from os import PathLike
from pathlib import Path
from typing import Any

__all__ = ["DISTRIBUTIONS", "file_sha256", "now", "provenance", "versions"]

#: The distributions whose versions a result depends on.
DISTRIBUTIONS = ("auv-cosim", "fmpy", "pythonfmu", "pythonfmu3", "numpy", "lxml")


def now() -> str:
    """The current time, UTC, ISO 8601 to the millisecond."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def file_sha256(path: str | PathLike[str]) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def versions() -> dict[str, str | None]:
    """Version of each of :data:`DISTRIBUTIONS` (None if not installed) and of Python."""
    found: dict[str, str | None] = {}
    for name in DISTRIBUTIONS:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    found["python"] = platform.python_version()
    return found


def _file(path: str | PathLike[str] | None) -> dict[str, str] | None:
    if path is None:
        return None
    path = Path(path)
    return {"path": str(path.resolve()), "sha256": file_sha256(path)}


def provenance(*, argv: Sequence[str], started: str, ended: str | None = None,
               system: str | PathLike[str] | None = None, system_note: str | None = None,
               parameters: Mapping[str, Any] | None = None,
               replacements: Mapping[str, str | PathLike[str]] | None = None,
               algorithm: str | None = None, step: float | None = None,
               stop_time: float | None = None, model_exchange: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The provenance record of one run.

    ``argv`` is the command's arguments (without the program name); ``system`` the system file
    read (``system_note`` says where it came from when the user gave none, e.g. the build
    cache); ``parameters`` the ``--param`` values as parsed; ``replacements`` component ->
    FMU file of every ``--replace``; ``model_exchange`` the interface of each component and the
    integration's solver and its substep or tolerance, when a component ran as model exchange
    (:meth:`cosim.engine.master.Master.interface_record`; the key is left out otherwise).
    """
    record: dict[str, Any] = {
        "command_line": shlex.join(["auv-cosim", *argv]),
        "argv": ["auv-cosim", *argv],
        "system": _file(system),
    }
    if system_note and record["system"] is not None:
        record["system"]["note"] = system_note
    record["parameters"] = dict(parameters or {})
    record["replacements"] = {component: _file(path)
                              for component, path in (replacements or {}).items()}
    record["algorithm"] = algorithm
    record["step_s"] = step
    record["stop_time_s"] = stop_time
    if model_exchange is not None:
        record["model_exchange"] = dict(model_exchange)
    record["versions"] = versions()
    record["platform"] = {"system": platform.platform(), "machine": platform.machine(),
                          "python_executable": sys.executable}
    record["started"] = started
    record["ended"] = ended
    return record

"""Writing output files so that a folder never holds half a file.

Every output of the package (CSV, JSON, PNG, Parquet, cross-check files, built FMUs and SSP
archives) is written to a temporary file in the folder of its final name, flushed to disk
(``fsync``) and renamed over the final name (``os.replace``). A reader, or the folder left
behind by a run killed at any instant or by a full disk, therefore sees either the previous
complete file or the new complete one, never an empty or cut file.

A final name that is a symbolic link is never written through: the rename replaces the link
itself, so a link planted in an output folder cannot redirect a write to a file outside it.

:func:`check_output_dir` checks an output folder before a long computation (it exists or can
be made, is a folder, and a file can be created in it) and raises :class:`OutputError` with one
line naming the folder and the cause.

:class:`FolderLock` keeps a second command from writing a folder that another one is writing
(two runs into one ``--out`` would leave a folder of mixed results): the second is refused,
naming the folder and the command that holds it.

The temporary names are ``.<name>.<random>.tmp``; :func:`remove_temporaries` deletes the ones a
killed process left behind. :func:`scratch_dir` is the process's own temporary folder for
unpacked FMUs and SSP archives, removed when the process ends.
"""

from __future__ import annotations

import atexit
import errno
import fcntl
import multiprocessing.util
import os
import re
import secrets
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from os import PathLike
from pathlib import Path
from typing import IO, Any

from .errors import CosimError

__all__ = [
    "AtomicFile", "FolderLock", "LOCK_FILE", "OutputError", "TEMPORARY_SUFFIX", "atomic_path", "atomic_write",
    "check_output_dir", "remove_temporaries", "scratch_dir", "staged_files",
]

#: The suffix of every temporary file this module creates.
TEMPORARY_SUFFIX = ".tmp"


class OutputError(CosimError, OSError):
    """An output file or folder that cannot be written; the message names it and the cause.

    ``errno`` is the error number of the failed system call, when there was one.
    """

    def __init__(self, code: int | None, message: str) -> None:
        super().__init__(message)
        self.errno = code
        self.message = message

    def __str__(self) -> str:
        return self.message


def _reason(error: OSError) -> str:
    """``[Errno 28] No space left on device: 'x'`` -> ``no space left on device``."""
    text = error.strerror or str(error)
    return text[:1].lower() + text[1:]


def _temporary_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{secrets.token_hex(4)}{TEMPORARY_SUFFIX}")


def _create_temporary(path: Path) -> tuple[int, Path]:
    """A new temporary file beside ``path``: (descriptor, its path).

    Created exclusively (``O_EXCL``: never an existing file or a link) with mode 0666 less the
    umask, the permissions an ordinary ``open(path, "w")`` gives.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        temporary = _temporary_name(path)
        try:
            return os.open(temporary, flags, 0o666), temporary
        except FileExistsError:
            continue
    raise OutputError(errno.EEXIST, f"cannot create a temporary file beside {path}")


def _prepare(path: Path) -> None:
    """Make ``path``'s folder and refuse a final name that is an existing folder."""
    folder = path.parent
    _make_folder(folder, lambda file: f"cannot write {path}: {file} is a file, expected a folder",
                 lambda reason: f"cannot write {path}: cannot make the folder {folder} ({reason})")
    if path.is_dir() and not path.is_symlink():
        raise OutputError(errno.EISDIR, f"cannot write {path}: it is a folder, expected a file "
                                        f"or no file")


def _make_folder(folder: Path, file_in_the_way: Callable[[Path], str], failed: Callable[[str], str]) -> None:
    """``folder`` and its parents made; else an :class:`OutputError` whose message is
    ``file_in_the_way(the file where a folder should be)`` or ``failed(the reason)``."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputError(errno.ENOTDIR, file_in_the_way(_nearest_file(folder))) from None
    except OSError as error:
        raise OutputError(error.errno, failed(_reason(error))) from None


def _nearest_file(folder: Path) -> Path:
    """The first component of ``folder`` that exists and is not a folder."""
    for candidate in (*reversed(folder.parents), folder):
        if candidate.exists() and not candidate.is_dir():
            return candidate
    return folder


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort: not every file system allows it)."""
    try:
        handle = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(handle)
    except OSError:
        pass
    finally:
        os.close(handle)


def _replace(temporary: Path, path: Path, *, durable: bool) -> None:
    try:
        os.replace(temporary, path)  # replaces a link at ``path``, never its target
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise OutputError(error.errno, f"cannot write {path}: {_reason(error)}") from None
    if durable:
        _fsync_folder(path.parent)


class AtomicFile:
    """A file being written to a temporary name, renamed to ``path`` by :meth:`commit`.

    ``mode`` is ``"w"`` (text, ``encoding`` and ``newline`` as :func:`open`) or ``"wb"``. Write
    through :attr:`file`. :meth:`commit` flushes, syncs to disk and renames the file into
    place; :meth:`discard` deletes it and leaves whatever ``path`` held. As a context manager it
    commits on a normal exit and discards on an exception. A write error (a full disk) is an
    :class:`OutputError` naming ``path``; the previous file stays.
    """

    def __init__(self, path: str | PathLike[str], mode: str = "w", *, encoding: str = "utf-8",
                 newline: str | None = "", durable: bool = True) -> None:
        if mode not in ("w", "wb"):
            raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
        self.path = Path(path)
        self.durable = durable
        _prepare(self.path)
        try:
            handle, self.temporary = _create_temporary(self.path)
        except OutputError:
            raise
        except OSError as error:
            raise OutputError(error.errno, f"cannot write {self.path}: {_reason(error)}") from None
        if mode == "wb":
            self.file: IO[Any] = os.fdopen(handle, "wb")
        else:
            self.file = os.fdopen(handle, "w", encoding=encoding, newline=newline)
        self.closed = False

    def write(self, data: Any) -> int:
        try:
            return self.file.write(data)
        except OSError as error:
            self.discard()
            raise OutputError(error.errno, f"cannot write {self.path}: {_reason(error)} (the "
                                           f"previous file, if any, is kept)") from None

    def flush(self) -> None:
        try:
            self.file.flush()
        except OSError as error:
            self.discard()
            raise OutputError(error.errno, f"cannot write {self.path}: {_reason(error)} (the "
                                           f"previous file, if any, is kept)") from None

    def commit(self) -> Path:
        """Sync the file to disk and rename it to :attr:`path`; returns :attr:`path`."""
        if self.closed:
            return self.path
        self.closed = True
        try:
            self.file.flush()
            if self.durable:
                os.fsync(self.file.fileno())
            self.file.close()
        except OSError as error:
            self._close_quietly()
            self.temporary.unlink(missing_ok=True)
            raise OutputError(error.errno, f"cannot write {self.path}: {_reason(error)} (the "
                                           f"previous file, if any, is kept)") from None
        _replace(self.temporary, self.path, durable=self.durable)
        return self.path

    def discard(self) -> None:
        """Delete the temporary file; :attr:`path` keeps what it held."""
        if self.closed:
            return
        self.closed = True
        self._close_quietly()
        self.temporary.unlink(missing_ok=True)

    def _close_quietly(self) -> None:
        try:
            self.file.close()
        except OSError:
            pass

    def __enter__(self) -> AtomicFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def atomic_write(path: str | PathLike[str], data: bytes | str | Callable[[IO[Any]], None], *,
                 encoding: str = "utf-8", durable: bool = True) -> Path:
    """Write ``data`` (bytes, text, or a function that writes to a binary file) to ``path``
    atomically (see the module doc); returns ``path``."""
    if isinstance(data, str):
        data = data.encode(encoding)
    with AtomicFile(path, "wb", durable=durable) as out:
        if callable(data):
            try:
                data(out.file)
            except OSError as error:
                if isinstance(error, OutputError):
                    raise
                raise OutputError(error.errno, f"cannot write {out.path}: {_reason(error)} (the "
                                               f"previous file, if any, is kept)") from None
        else:
            out.write(data)
    return Path(path)


@contextmanager
def atomic_path(path: str | PathLike[str], *, durable: bool = True) -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer that takes a file name (matplotlib,
    pyarrow, zipfile, an FMU builder); renamed to ``path`` when the block ends normally,
    deleted when it raises.

    The temporary file exists (empty) when the block starts, so the writer must truncate it,
    as writers that take a name do.
    """
    path = Path(path)
    _prepare(path)
    try:
        handle, temporary = _create_temporary(path)
    except OSError as error:
        if isinstance(error, OutputError):
            raise
        raise OutputError(error.errno, f"cannot write {path}: {_reason(error)}") from None
    os.close(handle)
    try:
        yield temporary
        if temporary.is_symlink() or not temporary.is_file():
            raise OutputError(errno.ENOENT, f"cannot write {path}: the writer left no file at "
                                            f"{temporary}")
        if durable:
            _fsync_file(temporary)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        if isinstance(error, OutputError):
            raise
        raise OutputError(error.errno, f"cannot write {path}: {_reason(error)} (the previous "
                                       f"file, if any, is kept)") from None
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    _replace(temporary, path, durable=durable)


@contextmanager
def staged_files(folder: str | PathLike[str], *, durable: bool = True) -> Iterator[Path]:
    """A hidden staging folder inside ``folder`` for a tool that writes files by itself (an FMU
    builder); when the block ends normally, every file written there is moved over the file of
    the same name in ``folder`` (each rename atomic, links replaced), and the staging folder is
    removed, also when the block raises. An ``OSError`` of the block (a full disk) becomes an
    :class:`OutputError` naming the file of ``folder`` it was writing (its ``filename``)."""
    folder = Path(folder)
    check_output_dir(folder, option="")
    staging = Path(tempfile.mkdtemp(prefix=".staging-", suffix=TEMPORARY_SUFFIX, dir=folder))
    try:
        try:
            yield staging
        except OutputError:
            raise
        except OSError as error:  # the tool's own write failed (a full disk): name the file it was writing
            name = Path(error.filename) if error.filename else None
            if name is not None and name.is_relative_to(staging):
                name = folder / name.relative_to(staging)
            what = name if name is not None else f"the files being made in {folder}"
            raise OutputError(error.errno, f"cannot write {what}: {_reason(error)} (the previous file, if any, "
                                           f"is kept)") from None
        for path in sorted(staging.rglob("*")):
            if path.is_file() and not path.is_symlink():
                target = folder / path.relative_to(staging)
                _prepare(target)
                if durable:
                    _fsync_file(path)
                _replace(path, target, durable=durable)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _fsync_file(path: Path) -> None:
    handle = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    try:
        os.fsync(handle)
    finally:
        os.close(handle)


def check_output_dir(path: str | PathLike[str], option: str = "--out", *, create: bool = True) -> Path:
    """Make sure ``path`` is a folder that outputs can be written to, before any work.

    It may exist (a folder, or a link to one) or be creatable; a file of that name, a file in
    the way of its parents, or a folder where no file can be created is an :class:`OutputError`
    with one line naming ``option``, the path and the cause. Returns ``path``. The folder is
    created if it did not exist; with ``create=False`` nothing is made, and the nearest existing
    folder above it is checked instead.
    """
    folder = Path(path)
    label = f"{option} {folder}" if option else str(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError(errno.ENOTDIR, f"{label}: is an existing file, expected a folder "
                                         f"(or a path where one can be made)")
    if not create and not folder.exists():
        blocker = _nearest_file(folder)
        if blocker != folder:
            raise OutputError(errno.ENOTDIR, f"{label}: cannot make the folder: {blocker} is a file")
        existing = next((p for p in folder.parents if p.is_dir()), Path("."))
        _probe(existing, f"{label}: cannot make the folder in {existing}")
        return folder
    _make_folder(folder, lambda file: f"{label}: cannot make the folder: {file} is a file",
                 lambda reason: f"{label}: cannot make the folder ({reason})")
    _probe(folder, f"{label}: the folder is not writable")
    return folder


def _probe(folder: Path, problem: str) -> None:
    """Create and delete a file in ``folder``; an :class:`OutputError` saying ``problem`` if that
    fails."""
    try:
        handle, probe = _create_temporary(folder / "write-check")
    except OSError as error:
        if isinstance(error, OutputError):
            raise
        raise OutputError(error.errno, f"{problem} ({_reason(error)})") from None
    os.close(handle)
    probe.unlink(missing_ok=True)


def remove_temporaries(folder: str | PathLike[str], *, older_than_s: float = 0.0,
                       empty_only: bool = False) -> list[Path]:
    """Delete the temporary files (``.*.tmp``) that killed writers left in ``folder``.

    Only files last modified more than ``older_than_s`` seconds ago are removed (so that a
    writer still at work elsewhere keeps its file); ``empty_only`` restricts it to 0-byte
    files. Returns the removed paths; a folder that does not exist has none.
    """
    folder = Path(folder)
    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except (FileNotFoundError, NotADirectoryError):
        return []
    for entry in entries:
        if not (entry.name.startswith(".") and entry.name.endswith(TEMPORARY_SUFFIX)):
            continue
        try:
            info = entry.stat(follow_symlinks=False)
            if not entry.is_file(follow_symlinks=False):
                continue
            if empty_only and info.st_size:
                continue
            if now - info.st_mtime < older_than_s:
                continue
            os.unlink(entry.path)
        except FileNotFoundError:
            continue
        removed.append(Path(entry.path))
    return removed


# -- one writer per folder -------------------------------------------------------------------

#: The lock file of an output folder while a command writes it (removed when it is done).
LOCK_FILE = ".auv-cosim.lock"


class FolderLock:
    """An exclusive lock on the output folder ``folder`` while the command ``command`` (``"run"``,
    ``"sweep"``, ...) writes it, held on :data:`LOCK_FILE` with ``flock``: a second command that
    asks for it while the first holds it gets an :class:`OutputError` naming ``option``, the folder
    and the command that holds it. The kernel releases the lock when its process ends, however it
    ends; :meth:`release` (also on leaving a ``with`` block) removes the file, and the folder too
    if the lock made it and nothing else was written there (a command refused for its input
    leaves no folder behind). Within one process the lock is reentrant: a sweep's command and the
    sweep it runs take it both.
    """

    #: (process id, folder) -> [descriptor, holders, the highest folder the lock made or None] of
    #: the locks this process holds
    _held: dict[tuple[int, str], list] = {}

    def __init__(self, folder: str | PathLike[str], command: str, option: str = "--out") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self._key = (os.getpid(), os.path.realpath(self.folder))
        self._released = False
        held = self._held.get(self._key)
        if held is not None:
            held[1] += 1
            return
        label = f"{option} {self.folder}" if option else str(self.folder)
        made = None  # the highest folder the lock makes
        if not self.folder.is_dir():
            made = self.folder
            while not made.parent.exists() and made.parent != made:
                made = made.parent
            _make_folder(self.folder, lambda file: f"{label}: cannot make the folder: {file} is a file",
                         lambda reason: f"{label}: cannot make the folder ({reason})")
        try:
            handle = self._acquire(label, option)
        except BaseException:
            self._remove_empty_folders(made)
            raise
        os.ftruncate(handle, 0)
        os.write(handle, f"{command} (pid {os.getpid()})\n".encode())
        self._held[self._key] = [handle, 1, made]

    def _acquire(self, label: str, option: str) -> int:
        for _ in range(100):
            handle = self._open(label)
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as error:
                holder = self._holder(handle)
                os.close(handle)
                if error.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputError(error.errno, f"{label}: cannot lock the folder ({_reason(error)})") from None
                raise OutputError(errno.EBUSY, f"{label}: another auv-cosim {holder} is writing this folder "
                                               f"(it holds {self.path}); wait for it to end or give another "
                                               f"{option or 'folder'}") from None
            try:  # the holder before may have removed the file between its opening here and the lock
                current = os.stat(self.path, follow_symlinks=False).st_ino
            except FileNotFoundError:
                current = None
            if current == os.fstat(handle).st_ino:
                return handle
            os.close(handle)
        raise OutputError(errno.EBUSY, f"{label}: cannot lock the folder ({self.path} keeps being replaced)")

    def _open(self, label: str) -> int:
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
        try:
            try:
                return os.open(self.path, flags, 0o666)
            except OSError as error:
                if error.errno != errno.ELOOP:
                    raise
                self.path.unlink()  # a link planted in the output folder: replaced, never followed
                return os.open(self.path, flags, 0o666)
        except OSError as error:
            raise OutputError(error.errno, f"{label}: the folder is not writable ({_reason(error)})") from None

    @staticmethod
    def _holder(handle: int) -> str:
        try:
            text = os.pread(handle, 200, 0).decode("utf-8", "replace").strip()
        except OSError:
            text = ""
        return text or "command"

    def _remove_empty_folders(self, made: Path | None) -> None:
        """Remove the folder and the parents the lock made, as far as they are empty."""
        if made is None:
            return
        folder = self.folder
        while True:
            try:
                folder.rmdir()  # only if empty
            except OSError:
                return
            if folder == made:
                return
            folder = folder.parent

    def release(self) -> None:
        """Give the lock up (nothing if given up already); the last holder in this process removes
        the lock file, and the folder if the lock made it and it is empty."""
        if self._released:
            return
        self._released = True
        held = self._held.get(self._key)
        if held is None:
            return
        held[1] -= 1
        if held[1] > 0:
            return
        del self._held[self._key]
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass
        finally:
            os.close(held[0])  # closing the descriptor releases the flock
        self._remove_empty_folders(held[2])

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


# -- scratch space ---------------------------------------------------------------------------

_SCRATCH_PREFIX = "auv_cosim_"
#: Set to a process's scratch folder for the processes it starts (worker processes of a sweep),
#: which make theirs inside it: the parent removes them with its own, even when they are killed.
SCRATCH_ENV = "AUV_COSIM_SCRATCH"
_scratch_lock = threading.Lock()
_scratch: dict[int, Path] = {}  # by process id: a forked child makes its own


def scratch_dir() -> Path:
    """This process's temporary folder (FMUs and SSP archives unpacked for a run), created on
    first use in the system's temporary folder (or in the scratch folder of the process that
    started this one, see :data:`SCRATCH_ENV`) and removed when the process exits normally, also
    after Ctrl-C or SIGTERM stopped a run, and in worker processes of :mod:`multiprocessing`
    (which skip ``atexit``). Folders of processes that no longer exist (killed with SIGKILL) are
    removed when the next one is made."""
    pid = os.getpid()
    with _scratch_lock:
        folder = _scratch.get(pid)
        if folder is None or not folder.is_dir():
            inherited = os.environ.get(SCRATCH_ENV)
            parent = Path(inherited) if inherited and Path(inherited).is_dir() else Path(tempfile.gettempdir())
            _remove_orphaned_scratch(parent)
            folder = Path(tempfile.mkdtemp(prefix=f"{_SCRATCH_PREFIX}{pid}_", dir=parent))
            _scratch[pid] = folder
            os.environ[SCRATCH_ENV] = str(folder)
            atexit.register(_remove_scratch, pid)
            multiprocessing.util.Finalize(None, _remove_scratch, args=(pid,), exitpriority=0)
        return folder


def _remove_scratch(pid: int) -> None:
    if os.getpid() != pid:  # a forked child inherits the hooks of its parent
        return
    folder = _scratch.pop(pid, None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


def _remove_orphaned_scratch(root: Path) -> None:
    for folder in root.glob(f"{_SCRATCH_PREFIX}*_*"):
        match = re.fullmatch(rf"{_SCRATCH_PREFIX}(\d+)_\w+", folder.name)
        if not match or not folder.is_dir() or folder.is_symlink():
            continue
        try:
            if folder.stat().st_uid != os.getuid():
                continue
            os.kill(int(match.group(1)), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except (PermissionError, OSError):
            continue

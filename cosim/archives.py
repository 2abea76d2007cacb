"""Zip archives (FMUs and SSP files) and their XML, checked before anything is read or unpacked.

:func:`open_archive` opens an ``.fmu`` or ``.ssp`` and refuses, with one line naming the file
and the cause, a file that is not a zip archive or is truncated or corrupt, a member whose
path is absolute or leaves the archive (``/x``, ``../x``, ``C:x``, a backslash path), and an
archive whose members expand to more than :func:`max_extract_bytes` (default
:data:`DEFAULT_MAX_EXTRACT_MB` MB; the environment variable ``AUV_COSIM_MAX_EXTRACT_MB`` sets
another limit). :func:`extract` unpacks a checked archive, refused first if its members would
not fit in the free space of the folder it unpacks to, and counts the bytes it writes, so an
archive whose members lie about their size is stopped at the limit too.

:func:`parse_xml` parses the XML of an FMU or SSP file with a parser that refuses a document
type declaration (neither FMI nor SSP files have one, and it is the vehicle of entity
expansion attacks), resolves no entity, and reads nothing from the network.
:func:`read_model_description` reads an FMU's model description through these checks and then
with fmpy.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import stat
import zipfile
import zlib
from os import PathLike
from pathlib import Path, PurePosixPath
from typing import IO

from fmpy import read_model_description as _fmpy_read_model_description
from fmpy.model_description import ValidationError
from lxml import etree

from cosim.errors import CosimError
from cosim.limits import XML_PARSE_FACTOR, setting, size_text, xml_limit

__all__ = [
    "ArchiveError", "DEFAULT_MAX_EXTRACT_MB", "MAX_EXTRACT_ENV", "check_fmu",
    "check_xml_size", "extract", "max_extract_bytes", "not_a_file", "open_archive", "parse_xml",
    "read_model_description",
]

#: The default bound on the bytes an archive may expand to (MB, 10^6 bytes).
DEFAULT_MAX_EXTRACT_MB = 512
#: The environment variable that sets another bound (MB).
MAX_EXTRACT_ENV = "AUV_COSIM_MAX_EXTRACT_MB"

_KINDS = {".fmu": "FMU", ".ssp": "SSP archive"}



class ArchiveError(CosimError, ValueError):
    """An FMU or SSP archive that is unsafe or unreadable; the message names file and cause."""


def max_extract_bytes() -> int:
    """The extraction bound in bytes: ``$AUV_COSIM_MAX_EXTRACT_MB`` MB, else the default."""
    megabytes = setting(MAX_EXTRACT_ENV, "megabytes")
    return int((DEFAULT_MAX_EXTRACT_MB if megabytes is None else megabytes) * 10**6)


def not_a_file(path: str | PathLike[str]) -> str | None:
    """What ``path`` is if it exists and is not a regular file (``"a FIFO"``, ``"a character
    device"``, ``"a folder"``, ...), else None. A FIFO or a device is never opened: reading one
    may block for ever or never end."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    for test, kind in ((stat.S_ISREG, None), (stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a regular file"


def check_xml_size(size: int, display: str) -> None:
    """Refuse an XML document of ``size`` bytes above :func:`cosim.limits.xml_limit` (its tree
    takes about :data:`~cosim.limits.XML_PARSE_FACTOR` times the text); the
    :class:`ArchiveError` names ``display``."""
    limit = xml_limit()
    if size > limit.bytes:
        raise ArchiveError(f"{display}: an XML document of {size_text(size)} (about "
                           f"{size_text(size * XML_PARSE_FACTOR)} once parsed), above {limit}")


def _limit_text(limit: int) -> str:
    source = f"set by {MAX_EXTRACT_ENV}" if os.environ.get(MAX_EXTRACT_ENV, "").strip() else \
        f"the default; {MAX_EXTRACT_ENV} sets another"
    return f"the limit of {_megabytes(limit)} MB ({source})"


def _megabytes(count: int) -> str:
    return f"{count / 10**6:.4g}"


def _kind(path: Path) -> str:
    return _KINDS.get(path.suffix.lower(), "archive")


def _unsafe(name: str) -> bool:
    if name.startswith(("/", "\\")) or "\\" in name or re.match(r"^[A-Za-z]:", name):
        return True
    return ".." in PurePosixPath(name).parts


def open_archive(path: str | PathLike[str], kind: str | None = None) -> zipfile.ZipFile:
    """The zip archive ``path``, checked (see the module doc); the caller closes it."""
    path = Path(path)
    kind = kind or _kind(path)
    if not path.is_file():
        what = not_a_file(path)
        raise ArchiveError(f"{path}: no such file" if what is None
                           else f"{path}: {what}, not a file; expected an {kind}")
    try:
        archive = zipfile.ZipFile(path)
    except zipfile.BadZipFile as error:
        with open(path, "rb") as file:
            zip_like = file.read(4) in (b"PK\x03\x04", b"PK\x05\x06")
        detail = ("no central directory at its end, the file is cut short"
                  if str(error) == "File is not a zip file" else str(error))
        cause = f"truncated or corrupt zip archive: {detail}" if zip_like else "not a zip archive"
        raise ArchiveError(f"{path}: not a valid {kind} ({cause})") from None
    except (OSError, EOFError, zlib.error, ValueError) as error:
        raise ArchiveError(f"{path}: not a valid {kind} (truncated or corrupt zip archive: "
                           f"{error})") from None
    try:
        _check_members(archive, path, kind)
    except BaseException:
        archive.close()
        raise
    return archive


def _check_members(archive: zipfile.ZipFile, path: Path, kind: str) -> None:
    total = 0
    for info in archive.infolist():
        if _unsafe(info.filename):
            raise ArchiveError(f"{path}: unsafe member path {info.filename!r} in the {kind} "
                               f"(absolute or leaving the archive); expected relative paths "
                               f"inside it")
        total += info.file_size
    limit = max_extract_bytes()
    if total > limit:
        biggest = max(archive.infolist(), key=lambda i: i.file_size)
        raise ArchiveError(f"{path}: expands to {_megabytes(total)} MB ({biggest.filename}: "
                           f"{_megabytes(biggest.file_size)} MB), above {_limit_text(limit)}")


def unpack(path: str | PathLike[str], destination: str | PathLike[str], kind: str | None = None, *,
           required: str | None = None, replace: bool = False) -> Path:
    """Check the archive ``path`` (:func:`open_archive`) and unpack it into ``destination``
    (:func:`extract`; with ``replace`` what is there is removed first, once the archive passed).
    ``required``: a member the archive must hold at its root, else an :class:`ArchiveError`."""
    path = Path(path)
    with open_archive(path, kind) as archive:
        if required is not None:
            names = archive.namelist()
            if required not in names:
                suffix = PurePosixPath(required).suffix
                found = ", ".join(n for n in names if n.endswith(suffix)) or f"no {suffix} file"
                raise ArchiveError(f"{path}: no {required} at the root of the {kind or _kind(path)} (found: {found})")
        destination = Path(destination)
        if replace and destination.exists():
            shutil.rmtree(destination)
        return extract(archive, destination, path)


def extract(archive: zipfile.ZipFile, destination: str | PathLike[str], path: Path | None = None) -> Path:
    """Unpack a checked ``archive`` into ``destination``, counting the bytes written against
    :func:`max_extract_bytes` (a member that expands beyond its declared size is cut off by
    zipfile's own check, this bounds the total)."""
    destination = Path(destination)
    label = path or Path(archive.filename or "archive")
    limit = max_extract_bytes()
    declared = sum(info.file_size for info in archive.infolist())
    destination.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(destination).free
    if declared > free:
        raise ArchiveError(f"{label}: expands to {_megabytes(declared)} MB, more than the {_megabytes(free)} MB "
                           f"free in {destination}")
    written = 0
    try:
        for info in archive.infolist():
            target = destination / info.filename
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            with archive.open(info) as source, open(target, "wb") as out:
                while block := source.read(1 << 20):
                    written += len(block)
                    if written > limit:
                        raise ArchiveError(f"{label}: expands to more than {_megabytes(limit)} MB, "
                                           f"above {_limit_text(limit)}")
                    out.write(block)
            mode = (info.external_attr >> 16) & 0o777
            if mode & 0o111:
                target.chmod(0o755)
    except (zipfile.BadZipFile, zlib.error, EOFError) as error:
        raise ArchiveError(f"{label}: not a valid {_kind(label)} (truncated or corrupt zip archive: "
                           f"{error})") from None
    return destination


def syntax_error_text(error: etree.XMLSyntaxError) -> str:
    """lxml's message of a syntax error, with an undefined entity said plainly."""
    message = error.msg or str(error)
    entity = re.match(r"Entity '([^']*)' not defined", message)
    if entity:
        message = (f"undefined entity '{entity.group(1)}' (without a DTD only &lt; &gt; &amp; "
                   f"&quot; &apos; exist)")
    return message


def refused_xml(tree: etree._ElementTree, kind: str) -> tuple[str, int | None] | None:
    """(why, line) if a parsed tree has a DOCTYPE or an entity reference, else None."""
    if tree.docinfo.doctype:
        return (f"the DOCTYPE {tree.docinfo.doctype} is refused: {kind} files have no document "
                f"type declaration", None)
    for element in tree.iter(etree.Entity):
        return (f"the entity reference &{element.name}; is refused: {kind} files use only the "
                f"predefined entities", element.sourceline)
    return None


def safe_parser() -> etree.XMLParser:
    """A parser that resolves no entity, loads no DTD and reads nothing from the network."""
    return etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                           dtd_validation=False, huge_tree=False, remove_comments=True)


def parse_xml(source: str | PathLike[str] | IO[bytes], display: str, kind: str = "FMI") -> etree._ElementTree:
    """Parse FMI or SSP XML safely (see the module doc); errors name ``display`` and the line.

    ``kind`` (``"FMI"`` or ``"SSP"``) names the standard in the messages. Raises
    :class:`ArchiveError` for a DOCTYPE, an entity reference and malformed XML.
    """
    try:
        tree = etree.parse(os.fspath(source) if isinstance(source, PathLike) else source, safe_parser())
    except etree.XMLSyntaxError as error:
        message = syntax_error_text(error)
        if "line" not in message and error.lineno:
            message += f" (line {error.lineno})"
        raise ArchiveError(f"{display}: not well-formed XML: {message}") from None
    except OSError as error:
        raise ArchiveError(f"{display}: cannot read the file: {error}") from None
    refused = refused_xml(tree, kind)
    if refused is not None:
        why, line = refused
        raise ArchiveError(f"{display}: {why}" + (f" (line {line})" if line else ""))
    return tree


def check_fmu(path: str | PathLike[str]) -> str | None:
    """Raise :class:`ArchiveError` for an FMU that is not a safe zip archive with a
    well-formed ``modelDescription.xml`` at its root; else its ``fmiVersion`` (None if it
    names none)."""
    path = Path(path)
    with open_archive(path, "FMU") as archive:
        try:
            data = archive.open("modelDescription.xml")
        except KeyError:
            raise ArchiveError(f"{path}: not a valid FMU (no modelDescription.xml at the root of "
                               f"the archive)") from None
        except (zipfile.BadZipFile, zlib.error, EOFError) as error:
            raise ArchiveError(f"{path}: not a valid FMU (truncated or corrupt zip archive: "
                               f"{error})") from None
        check_xml_size(archive.getinfo("modelDescription.xml").file_size, f"{path}: modelDescription.xml")
        with data:
            try:
                text = data.read()  # parsed from memory: lxml would name a file it took the stream for
            except (zipfile.BadZipFile, zlib.error, EOFError) as error:
                raise ArchiveError(f"{path}: not a valid FMU (truncated or corrupt zip archive: "
                                   f"{error})") from None
        tree = parse_xml(io.BytesIO(text), f"{path}: modelDescription.xml")
        return tree.getroot().get("fmiVersion")


def read_model_description(path: str | PathLike[str]):
    """fmpy's model description of the FMU ``path``, after :func:`check_fmu`; any problem
    fmpy finds is an :class:`ArchiveError` naming the FMU."""
    check_fmu(path)
    try:
        return _fmpy_read_model_description(os.fspath(path))
    except ValidationError as error:
        problems = "; ".join(str(p) for p in getattr(error, "problems", [error]))
        raise ArchiveError(f"{path}: invalid modelDescription.xml: {problems}") from None
    except Exception as error:  # fmpy raises bare Exception for an unsupported FMI version
        raise ArchiveError(f"{path}: cannot read modelDescription.xml: {error}") from None

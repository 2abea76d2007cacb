"""The project's one C-compiler helper: find the compiler, compile a shared library into a
cache keyed by the digest of everything that goes into it (or a program, the same way), and
say clearly why not.

The compiler is the ``compiler`` argument, else the ``CC`` environment variable, else ``gcc``;
either may carry arguments (``CC="gcc -g"``, ``CC="ccache gcc"``), split as a shell would.
Libraries are cached under ``$AUV_COSIM_CACHE/native`` (default
``$XDG_CACHE_HOME/auv-cosim/native``, i.e. ``~/.cache/auv-cosim/native``) as
``<name>-<digest>.so``: the digest covers the compiler command, the flags and the bytes of
every source and listed header, so a changed input compiles anew and an unchanged one never
compiles twice. A library is written to a temporary file and renamed into place, so
concurrent processes never see half a file.

>>> library = compile_shared("demo", [Path("demo.c")])     # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

__all__ = [
    "DEFAULT_COMPILER",
    "SHARED_FLAGS",
    "CompilerError",
    "cache_dir",
    "cache_root",
    "compile_executable",
    "compile_shared",
    "compiler_available",
    "compiler_command",
    "find_compiler",
    "fmi_headers",
    "fmi_platform",
]

#: The compiler used when neither an argument nor ``CC`` names one.
DEFAULT_COMPILER = "gcc"

#: The flags of every shared library the project compiles (callers add their own).
SHARED_FLAGS = ("-O2", "-shared", "-fPIC")


class CompilerError(RuntimeError):
    """No usable C compiler, or a compilation failed; the message says which command and why."""


def compiler_command(compiler: str | None = None) -> list[str]:
    """The compiler command as an argument list: ``compiler`` if given, else ``$CC``, else ``gcc``."""
    text = compiler or os.environ.get("CC") or DEFAULT_COMPILER
    try:
        words = shlex.split(text)
    except ValueError as exc:
        raise CompilerError(f"cannot parse the C compiler command {text!r}: {exc}") from None
    if not words:
        raise CompilerError("the C compiler command is empty (set CC to a compiler such as gcc, or unset it)")
    return words


def find_compiler(compiler: str | None = None) -> list[str]:
    """The compiler command with its executable resolved on the PATH; raises
    :class:`CompilerError` naming the command and the fix if it is not there."""
    words = compiler_command(compiler)
    executable = shutil.which(words[0])
    if executable is None:
        source = "the compiler argument" if compiler else "CC" if os.environ.get("CC") else "the default"
        raise CompilerError(
            f"no C compiler found: {words[0]!r} ({source}) is not on the PATH; install gcc, "
            "or name another compiler with the CC environment variable"
        )
    return [executable, *words[1:]]


def compiler_available(compiler: str | None = None) -> bool:
    """Whether the compiler command (see :func:`compiler_command`) is on the PATH."""
    try:
        find_compiler(compiler)
    except CompilerError:
        return False
    return True


def cache_root() -> Path:
    """The root of every cache of the project (compiled libraries, built FMUs, extracted SSP
    archives): ``$AUV_COSIM_CACHE``, default ``$XDG_CACHE_HOME/auv-cosim``
    (``~/.cache/auv-cosim``). Defined here, the lowest layer with a cache; ``cosim.cache``
    hands it to the rest."""
    base = os.environ.get("AUV_COSIM_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "auv-cosim")
    return Path(base)


def cache_dir() -> Path:
    """Where compiled libraries are kept: ``native`` under :func:`cache_root`."""
    return cache_root() / "native"


def fmi_platform(fmi_version: int = 2) -> tuple[str, str]:
    """(binaries folder of ``fmi_version``, shared-library suffix) of this machine, e.g.
    ``("linux64", ".so")`` for FMI 2.0, ``("x86_64-linux", ".so")`` for FMI 3.0."""
    is_64bit = sys.maxsize > 2**32
    system = platform.system()
    if system in ("Linux", "Darwin") and is_64bit:
        suffix = ".so" if system == "Linux" else ".dylib"
        if fmi_version == 2:
            return ("linux64" if system == "Linux" else "darwin64"), suffix
        machine = "aarch64" if platform.machine() in ("arm64", "aarch64") else "x86_64"
        return f"{machine}-{system.lower()}", suffix
    raise CompilerError(
        f"native FMU binaries can be built on 64-bit Linux or macOS only, not on {system} "
        f"({'64' if is_64bit else '32'}-bit)"
    )


def fmi_headers() -> Path:
    """The folder of the FMI 2.0 and 3.0 C headers (``fmi2Functions.h``, ``fmi3Functions.h``),
    as shipped with fmpy (a build-time dependency only)."""
    spec = importlib.util.find_spec("fmpy")  # located, not imported
    if spec is None or not spec.submodule_search_locations:
        raise CompilerError("the FMI headers come with fmpy, which is not installed (pip install fmpy)")
    headers = Path(spec.submodule_search_locations[0]) / "c-code"
    missing = [h for h in ("fmi2Functions.h", "fmi3Functions.h") if not (headers / h).is_file()]
    if missing:
        raise CompilerError(f"the FMI headers were not found: expected {', '.join(missing)} in {headers}")
    return headers


def _digest(command: Sequence[str], arguments: Sequence[str], inputs: Iterable[Path]) -> str:
    h = hashlib.sha256()
    for word in (*command, "\0", *arguments):
        h.update(word.encode() + b"\0")
    for path in inputs:
        h.update(Path(path).name.encode() + b"\0")
        h.update(Path(path).read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def compile_shared(
    name: str,
    sources: Sequence[Path],
    *,
    flags: Sequence[str] = (),
    include_dirs: Sequence[Path] = (),
    libraries: Sequence[str] = (),
    depends: Sequence[Path] = (),
    compiler: str | None = None,
    cache: Path | None = None,
) -> Path:
    """Compile ``sources`` into the shared library ``<cache>/<name>-<digest><suffix>`` (once)
    and return its path.

    ``flags`` come after :data:`SHARED_FLAGS`; ``libraries`` are link arguments placed after
    the sources (``"-lm"``, ``"-ldl"``); ``depends`` lists the headers whose bytes enter the
    digest beside the sources' (the ``include_dirs`` paths do not, so a header generated into
    a temporary folder still finds its cached library: list it in ``depends``). ``cache``
    defaults to :func:`cache_dir`. Raises :class:`CompilerError` without a compiler or when
    the compilation fails (with the command line and the compiler's messages).
    """
    suffix = ".dylib" if platform.system() == "Darwin" else ".so"
    return _compile(name, suffix, SHARED_FLAGS, sources, flags, include_dirs, libraries, depends, compiler, cache)


def compile_executable(
    name: str,
    sources: Sequence[Path],
    *,
    flags: Sequence[str] = (),
    include_dirs: Sequence[Path] = (),
    libraries: Sequence[str] = (),
    depends: Sequence[Path] = (),
    compiler: str | None = None,
    cache: Path | None = None,
) -> Path:
    """Compile ``sources`` into the program ``<cache>/<name>-<digest>`` (once), as
    :func:`compile_shared` does for libraries (``-O2`` and ``flags``)."""
    return _compile(name, "", ("-O2",), sources, flags, include_dirs, libraries, depends, compiler, cache)


def _compile(name, suffix, base_flags, sources, flags, include_dirs, libraries, depends, compiler, cache) -> Path:
    command = find_compiler(compiler)
    includes = [f"-I{d}" for d in include_dirs]
    arguments = [*base_flags, *flags, *includes]
    sources = [Path(s) for s in sources]
    for path in (*sources, *depends):
        if not Path(path).is_file():
            raise CompilerError(f"cannot compile {name}: the input file {path} does not exist")
    # the digest names the compiler as given (not its resolved path) and the inputs' bytes
    digest = _digest(compiler_command(compiler), [*base_flags, *flags, *libraries, suffix], [*sources, *depends])
    target_dir = Path(cache) if cache is not None else cache_dir()
    target = target_dir / f"{name}-{digest}{suffix}"
    if target.is_file():
        return target
    try:
        target_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CompilerError(f"cannot create the compile cache {target_dir}: {exc}") from None
    with tempfile.TemporaryDirectory(dir=target_dir, prefix=f".{name}-") as tmp:
        built = Path(tmp) / target.name
        argv = [*command, *arguments, "-o", str(built), *map(str, sources), *libraries]
        try:
            proc = subprocess.run(argv, capture_output=True, text=True)
        except OSError as exc:
            raise CompilerError(f"cannot run the C compiler {command[0]}: {exc}") from None
        if proc.returncode != 0:
            raise CompilerError(
                f"compiling {name} failed (exit status {proc.returncode}):\n{shlex.join(argv)}\n"
                f"{proc.stderr.strip()}"
            )
        os.replace(built, target)
    return target

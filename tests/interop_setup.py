"""Set-up for the interoperability tests: the third-party masters, test FMUs and an SSP file.

The third-party masters need more than ``pip install -e ".[test]"`` gives:

* ``libcosimpy`` (OSP's libcosim, self-contained wheel), pinned;
* ``ecospy`` (Vico/ecos), pinned; its native library needs Debian's ``libtbb12``, and its
  bundled ``ecos`` and ``proxyfmu`` programs are shipped without the execute bit.

Bringing a machine there is an explicit step, run by ``.ci/run`` before the tests::

    .ci/setup        # Debian's packages (apt-get), then python tests/interop_setup.py

It installs what is missing (Debian's packages with ``apt-get``, in the shell script itself,
only as root; the pinned wheels and ecospy's execute bits here), prints every action it took
and every step it could not take with the command to take it by hand. The tests
never install anything: their fixtures call :func:`ensure_libcosim_runtime` and
:func:`ensure_ecos_runtime` with ``install=False`` and :func:`require` turns a missing piece
(:class:`MissingSetup`) into a skip whose reason is the command to run; anything else that is
wrong with a runtime is a :class:`RuntimeSetupError` and fails the test.

:func:`build_test_fmus` builds three tiny pythonfmu FMUs (a source ``y = b + a*t``, a gain
``y = k*u`` with direct feedthrough, an integrator without feedthrough) whose results can be
computed by hand, and :func:`write_chain_ssp` connects them in an SSP 1.0 file written with
lxml.
"""

from __future__ import annotations

import ctypes
import importlib
import importlib.metadata
import importlib.util
import os
import stat
import subprocess
import sys
import textwrap
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import pytest
from lxml import etree

from cosim.ssp.archive import SSC_NAMESPACE, SSD_NAMESPACE, SSV_NAMESPACE

LIBCOSIMPY_VERSION = "0.0.6"  # bundles libcosim/libcosimc 0.11.2
ECOSPY_VERSION = "0.7.2"  # bundles ecos 0.7.2
TBB_LIBRARY = "libtbb.so.12"
TBB_PACKAGE = "libtbb12"
ECOS_PROGRAMS = ("ecos", "proxyfmu")
#: The set-up step, as the user types it from the repository root.
SETUP_COMMAND = ".ci/setup"

SSD_NS, SSC_NS, SSV_NS = SSD_NAMESPACE, SSC_NAMESPACE, SSV_NAMESPACE  # the project's SSP namespaces


class RuntimeSetupError(RuntimeError):
    """A third-party master could not be installed or does not work; the message says the fix."""


class MissingSetup(RuntimeSetupError):
    """A piece the set-up step installs is missing; ``command`` installs it by hand."""

    def __init__(self, what: str, command: str) -> None:
        self.what = what
        self.command = command
        super().__init__(f"{what}: run {SETUP_COMMAND} (or by hand: {command})")


@dataclass(frozen=True)
class LibcosimRuntime:
    version: str
    actions: tuple[str, ...]


@dataclass(frozen=True)
class EcosRuntime:
    version: str
    binaries: Path  # ecospy's folder of native programs and libraries
    actions: tuple[str, ...]

    @property
    def ecos(self) -> Path:
        return self.binaries / "ecos"

    @property
    def proxyfmu(self) -> Path:
        return self.binaries / "proxyfmu"


def _run(command: Sequence[str], step: str, env: Mapping[str, str] | None = None,
         timeout: float = 900) -> subprocess.CompletedProcess:
    try:
        proc = subprocess.run(list(command), capture_output=True, text=True, env=env,
                              timeout=timeout, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise RuntimeSetupError(f"{step}: '{' '.join(command)}' could not run: {exc}") from None
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-8:])
        raise RuntimeSetupError(f"{step}: '{' '.join(command)}' exited with status "
                                f"{proc.returncode}:\n{tail}")
    return proc


def _installed_version(distribution: str) -> str | None:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return None


def ensure_pip_package(distribution: str, version: str, install: bool = True) -> tuple[str, ...]:
    """``distribution==version`` in this interpreter; with ``install``, pip-installed if not."""
    found = _installed_version(distribution)
    if found == version:
        return ()
    requirement = f"{distribution}=={version}"
    command = f"{sys.executable} -m pip install {requirement}"
    if not install:
        have = "not installed" if found is None else f"{found} is installed"
        raise MissingSetup(f"{distribution} {version} is needed, {have}", command)
    _run([sys.executable, "-m", "pip", "install", "--disable-pip-version-check", requirement],
         f"installing {requirement} from PyPI")
    importlib.invalidate_caches()
    found = _installed_version(distribution)
    if found != version:
        raise RuntimeSetupError(f"pip reported success but {distribution} {found} is installed, "
                                f"expected {version}")
    return (f"pip install {requirement}",)


def _loads(library: str | os.PathLike[str]) -> OSError | None:
    try:
        ctypes.CDLL(os.fspath(library))
    except OSError as exc:
        return exc
    return None


#: The Debian packages the third-party masters need, by the shared library each provides.
DEBIAN_LIBRARIES = {TBB_LIBRARY: TBB_PACKAGE}


def check_debian_library(library: str, package: str) -> tuple[str, ...]:
    """The shared ``library`` loads; else :class:`MissingSetup` naming Debian's ``package``.
    Nothing is installed here: :data:`SETUP_COMMAND` installs the packages (as root, with
    apt-get) before it runs :func:`main`."""
    if _loads(library) is None:
        return ()
    raise MissingSetup(f"{library} (Debian package {package}) is not installed",
                       f"install Debian's package {package} as root")


def missing_debian_packages() -> list[str]:
    """The packages of :data:`DEBIAN_LIBRARIES` whose library does not load."""
    return [package for library, package in DEBIAN_LIBRARIES.items() if _loads(library) is not None]


def ensure_executable(paths: Sequence[Path], install: bool = True) -> tuple[str, ...]:
    """Each file is executable; with ``install``, add the execute bits where they lack
    (ecospy's wheel drops them)."""
    actions = []
    for path in paths:
        if not path.is_file():
            raise RuntimeSetupError(f"{path} is missing")
        if not os.access(path, os.X_OK):
            if not install:
                raise MissingSetup(f"{path} is not executable", f"chmod +x {path}")
            try:
                path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
            except OSError as exc:
                raise RuntimeSetupError(f"cannot make {path} executable ({exc}): "
                                        f"chmod +x {path}") from None
            actions.append(f"chmod +x {path}")
    return tuple(actions)


def ensure_libcosim_runtime(install: bool = True) -> LibcosimRuntime:
    """libcosimpy, pinned, importable with its native library."""
    actions = ensure_pip_package("libcosimpy", LIBCOSIMPY_VERSION, install)
    try:
        from libcosimpy.CosimExecution import CosimExecution  # noqa: F401  (loads libcosimc.so)
    except (ImportError, OSError) as exc:
        raise RuntimeSetupError(f"libcosimpy {LIBCOSIMPY_VERSION} is installed but does not "
                                f"import: {exc}") from None
    return LibcosimRuntime(LIBCOSIMPY_VERSION, actions)


def ensure_ecos_runtime(install: bool = True) -> EcosRuntime:
    """ecospy, pinned, with libtbb12 and executable ``ecos``/``proxyfmu`` programs."""
    actions = list(ensure_pip_package("ecospy", ECOSPY_VERSION, install))
    spec = importlib.util.find_spec("ecospy")  # no import yet: it loads the native library
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeSetupError("ecospy is installed but its package folder is not found")
    binaries = Path(next(iter(spec.submodule_search_locations))) / "binaries"
    actions += check_debian_library(TBB_LIBRARY, TBB_PACKAGE)
    error = _loads(binaries / "libecosc.so")
    if error is not None:
        raise RuntimeSetupError(f"ecos's native library does not load: {error}")
    actions += ensure_executable([binaries / name for name in ECOS_PROGRAMS], install)
    for name in ECOS_PROGRAMS:
        proc = _run([str(binaries / name), "--version" if name == "ecos" else "-v"],
                    f"running {name}")
        if ECOSPY_VERSION not in proc.stdout:
            raise RuntimeSetupError(f"{binaries / name} reports {proc.stdout.strip()!r}, "
                                    f"expected version {ECOSPY_VERSION}")
    try:
        importlib.import_module("ecospy")
    except (ImportError, OSError) as exc:
        raise RuntimeSetupError(f"ecospy {ECOSPY_VERSION} does not import: {exc}") from None
    return EcosRuntime(ECOSPY_VERSION, binaries, tuple(actions))


_Runtime = TypeVar("_Runtime")


def require(check: Callable[..., _Runtime]) -> _Runtime:
    """``check(install=False)`` for a test fixture: a :class:`MissingSetup` skips the test with
    the command that sets the machine up; any other problem fails it."""
    try:
        return check(install=False)
    except MissingSetup as missing:
        pytest.skip(str(missing))


def main(argv: Sequence[str] | None = None) -> int:
    """The set-up step: install what the interoperability tests need, saying what was done.

    ``--check`` installs nothing and says what is missing. Exit status 1 if a runtime is broken
    (not merely missing) or, with ``--check``, if anything is missing.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if args == ["--missing-debian-packages"]:  # for SETUP_COMMAND, which installs them
        print(" ".join(missing_debian_packages()))
        return 0
    check_only = args == ["--check"]
    if args and not check_only:
        print(f"usage: {SETUP_COMMAND} [--check]", file=sys.stderr)
        return 2
    print("auv-cosim test set-up: the third-party masters (libcosimpy, ecospy) and what they "
          "need beyond pip" + (" (checking only)" if check_only else ""))
    status = 0
    for label, ensure in (("libcosim", ensure_libcosim_runtime), ("ecos", ensure_ecos_runtime)):
        try:
            runtime = ensure(install=not check_only)
        except MissingSetup as missing:
            print(f"  {label}: NOT SET UP: {missing.what}; by hand: {missing.command} "
                  f"(the {label} tests skip until then)")
            status = 1 if check_only else status
            continue
        except RuntimeSetupError as exc:
            print(f"  {label}: FAILED: {exc}")
            status = 1
            continue
        for action in runtime.actions:
            print(f"  {label}: did: {action}")
        if not runtime.actions:
            print(f"  {label}: {runtime.version} ready, nothing to do")
    return status


# --------------------------------------------------------------------------------------
# Test FMUs and a connected system

#: Slave scripts, by model identifier. Names are unique to these tests (one sys.modules is
#: shared by every pythonfmu FMU of a process). Outputs are getters, so a value read in
#: initialization mode or after a new input is set is already up to date.
SLAVES = {
    "InteropSource": '''
        """y = b + a*t, with t the time the FMU was last stepped to."""
        from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


        class InteropSource(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.a = 1.0
                self.b = 0.0
                self.t = 0.0
                self.register_variable(Real("a", causality=Fmi2Causality.parameter,
                                            variability=Fmi2Variability.tunable))
                self.register_variable(Real("b", causality=Fmi2Causality.parameter,
                                            variability=Fmi2Variability.tunable))
                self.register_variable(Real("y", causality=Fmi2Causality.output,
                                            getter=lambda: self.b + self.a * self.t))

            def setup_experiment(self, start_time, stop_time, tolerance):
                self.t = start_time

            def do_step(self, current_time, step_size):
                self.t = current_time + step_size
                return True
    ''',
    "InteropGain": '''
        """y = k*u with direct feedthrough: y follows u as soon as u is set."""
        from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


        class InteropGain(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.k = 1.0
                self.u = 0.0
                self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                            variability=Fmi2Variability.tunable))
                self.register_variable(Real("u", causality=Fmi2Causality.input))
                self.register_variable(Real("y", causality=Fmi2Causality.output,
                                            getter=lambda: self.k * self.u))

            def do_step(self, current_time, step_size):
                return True
    ''',
    "InteropIntegrator": '''
        """x' = u with u held over the step (exact for a zero-order hold); no feedthrough."""
        from pythonfmu import Fmi2Causality, Fmi2Slave, Real


        class InteropIntegrator(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.u = 0.0
                self.x = 0.0
                self.register_variable(Real("u", causality=Fmi2Causality.input))
                self.register_variable(Real("x", causality=Fmi2Causality.output))

            def do_step(self, current_time, step_size):
                self.x += self.u * step_size
                return True
    ''',
    "InteropProbe": '''
        """Imports numpy and scipy; y = sqrt(a). Writes its interpreter's facts to a file.

        The file is $INTEROP_PROBE_OUT, if set.
        """
        import json
        import os
        import sys

        import numpy as np
        import scipy.linalg
        from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


        class InteropProbe(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.a = 4.0
                self.register_variable(Real("a", causality=Fmi2Causality.parameter,
                                            variability=Fmi2Variability.tunable))
                self.register_variable(Real("y", causality=Fmi2Causality.output,
                                            getter=lambda: float(np.sqrt(self.a))))
                out = os.environ.get("INTEROP_PROBE_OUT")
                if out:
                    with open(out, "w") as f:
                        json.dump({"executable": sys.executable, "prefix": sys.prefix,
                                   "numpy": np.__file__, "scipy": scipy.linalg.__file__}, f)

            def do_step(self, current_time, step_size):
                return True
    ''',
}


def build_test_fmus(directory: Path) -> dict[str, Path]:
    """Build every FMU of :data:`SLAVES` into ``directory`` (with the project's native FMI layer);
    returns paths by model identifier."""
    from pythonfmu.builder import FmuBuilder

    from cosim.build.native_layer import install_layer

    directory.mkdir(parents=True, exist_ok=True)
    scripts = directory / "scripts"
    scripts.mkdir(exist_ok=True)
    fmus = {}
    for name, source in SLAVES.items():
        script = scripts / f"{name}.py"
        script.write_text(textwrap.dedent(source).lstrip())
        fmus[name] = Path(FmuBuilder.build_FMU(script, dest=directory))
        install_layer(fmus[name])
    return fmus


@dataclass(frozen=True)
class Component:
    name: str
    model: str  # model identifier, i.e. the FMU file stem
    connectors: tuple[tuple[str, str], ...]  # (name, kind)
    parameters: Mapping[str, float] | None = None
    parameter_set: str | None = None  # name of its ParameterSet; default: write_ssp's


def _q(namespace: str, tag: str) -> etree.QName:
    return etree.QName(namespace, tag)


def _parameter_set(name: str, parameters: Mapping[str, float]) -> etree._Element:
    pset = etree.Element(_q(SSV_NS, "ParameterSet"), nsmap={"ssv": SSV_NS}, version="1.0",
                         name=name)
    holder = etree.SubElement(pset, _q(SSV_NS, "Parameters"))
    for pname, value in parameters.items():
        parameter = etree.SubElement(holder, _q(SSV_NS, "Parameter"), name=pname)
        etree.SubElement(parameter, _q(SSV_NS, "Real"), value=repr(float(value)))
    return pset


def write_ssp(path: Path, components: Sequence[Component],
              connections: Sequence[tuple[str, str, str, str]], fmus: Mapping[str, Path], *,
              binding: str = "inline", parameter_set: str = "parameters",
              proxy: bool = False) -> Path:
    """An SSP 1.0 archive: SystemStructure.ssd plus the FMUs (and .ssv files) in resources/.

    ``binding`` is ``"inline"`` (``ssd:ParameterValues`` holding an ``ssv:ParameterSet``) or
    ``"external"`` (a ``ParameterBinding`` whose ``source`` is ``resources/<component>.ssv``).
    ``proxy`` makes every source ``proxyfmu://localhost?file=...`` (ecos only).
    """
    if binding not in ("inline", "external"):
        raise ValueError(f"binding must be 'inline' or 'external', got {binding!r}")
    nsmap = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS}
    root = etree.Element(_q(SSD_NS, "SystemStructureDescription"), nsmap=nsmap, version="1.0",
                         name=path.stem)
    system = etree.SubElement(root, _q(SSD_NS, "System"), name=path.stem)
    elements = etree.SubElement(system, _q(SSD_NS, "Elements"))
    ssv_files: dict[str, bytes] = {}
    for comp in components:
        member = f"resources/{comp.model}.fmu"
        source = f"proxyfmu://localhost?file={member}" if proxy else member
        element = etree.SubElement(elements, _q(SSD_NS, "Component"), name=comp.name,
                                   source=source, type="application/x-fmu-sharedlibrary")
        connectors = etree.SubElement(element, _q(SSD_NS, "Connectors"))
        for cname, kind in comp.connectors:
            connector = etree.SubElement(connectors, _q(SSD_NS, "Connector"), name=cname,
                                         kind=kind)
            etree.SubElement(connector, _q(SSC_NS, "Real"))
        if comp.parameters:
            bindings = etree.SubElement(element, _q(SSD_NS, "ParameterBindings"))
            pset = _parameter_set(comp.parameter_set or parameter_set, comp.parameters)
            if binding == "inline":
                holder = etree.SubElement(bindings, _q(SSD_NS, "ParameterBinding"))
                etree.SubElement(holder, _q(SSD_NS, "ParameterValues")).append(pset)
            else:
                ssv = f"resources/{comp.name}.ssv"
                etree.SubElement(bindings, _q(SSD_NS, "ParameterBinding"), source=ssv,
                                 type="application/x-ssp-parameter-set")
                ssv_files[ssv] = etree.tostring(pset, xml_declaration=True, encoding="UTF-8",
                                                pretty_print=True)
    holder = etree.SubElement(system, _q(SSD_NS, "Connections")) if connections else None
    for start_element, start_connector, end_element, end_connector in connections:
        etree.SubElement(holder, _q(SSD_NS, "Connection"), startElement=start_element,
                         startConnector=start_connector, endElement=end_element,
                         endConnector=end_connector)
    etree.SubElement(root, _q(SSD_NS, "DefaultExperiment"), startTime="0")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("SystemStructure.ssd", etree.tostring(
            root, xml_declaration=True, encoding="UTF-8", pretty_print=True))
        for model in dict.fromkeys(c.model for c in components):
            archive.write(fmus[model], f"resources/{model}.fmu")
        for member, data in ssv_files.items():
            archive.writestr(member, data)
    return path


#: The test system: source -> gain -> integ (a feedthrough block inside a chain) and
#: source -> integ2 (a plain connection), with a = 2, b = 1, k = 3 bound in the SSP.
CHAIN_PARAMETERS = {"source": {"a": 2.0, "b": 1.0}, "gain": {"k": 3.0}}
CHAIN_COMPONENTS = (
    Component("source", "InteropSource", (("a", "parameter"), ("b", "parameter"), ("y", "output")),
              CHAIN_PARAMETERS["source"]),
    Component("gain", "InteropGain", (("k", "parameter"), ("u", "input"), ("y", "output")),
              CHAIN_PARAMETERS["gain"]),
    Component("integ", "InteropIntegrator", (("u", "input"), ("x", "output"))),
    Component("integ2", "InteropIntegrator", (("u", "input"), ("x", "output"))),
)
CHAIN_CONNECTIONS = (
    ("source", "y", "gain", "u"),
    ("gain", "y", "integ", "u"),
    ("source", "y", "integ2", "u"),
)


def write_chain_ssp(path: Path, fmus: Mapping[str, Path], **options) -> Path:
    """The chain system of :data:`CHAIN_COMPONENTS` (``options`` as :func:`write_ssp`)."""
    return write_ssp(path, CHAIN_COMPONENTS, CHAIN_CONNECTIONS, fmus, **options)


if __name__ == "__main__":
    sys.exit(main())

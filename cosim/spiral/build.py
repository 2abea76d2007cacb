"""``auv-cosim build``: the project's FMUs and the spiral system, and the on-demand build cache.

Layout of a build folder ``DIR``::

    DIR/AUVPlant.fmu, BacksteppingController.fmu, SpiralReference.fmu   FMI 2.0 (pythonfmu)
    DIR/WaypointReference.fmu             the reference of a mission (FMI 2.0; run --waypoints)
    DIR/spiral.ssp                        the spiral system over the FMI 2.0 FMUs
    DIR/AUVPlantC.fmu                     the native C plant (FMI 2.0), where a compiler exists
    DIR/fmi3/<the same four FMUs>         FMI 3.0 (pythonfmu3), with ``--fmi 3``
    DIR/fmi3/spiral.ssp                   the spiral system over the FMI 3.0 FMUs
    DIR/cross-check/<ModelName>/          FMI cross-check folders of the FMI 2.0 FMUs, with
    DIR/fmi3/cross-check/<ModelName>/     ``--cross-check`` (and of the FMI 3.0 ones with ``--fmi 3``)

The FMI 3.0 folder has the layout of the FMI 2.0 one (same file and model names), so every
tool that takes a build folder (``spiral_system``, ``write_cross_check``) takes either.
"""

from __future__ import annotations

import hashlib
import shutil
import tempfile
from dataclasses import dataclass
from collections.abc import Mapping
from pathlib import Path

import auv_model
import controller
import fmu_src
import cosim.build
from cosim.build.python_fmus import FMI_VERSIONS, SPIRAL_MODELS, BuildError, build_all, checked_start_values
from cosim.build.native_plant import NativeBuildError, build_native_plant_set

from cosim.cache import cache_dir
from cosim.errors import CosimError
from cosim.spiral.crosscheck import write_cross_check
from cosim.files import check_output_dir, staged_files
from cosim.spiral.mission import MISSION_MODEL
from cosim.spiral.scenario import FMU_NAMES, spiral_system
from cosim.ssp.archive import write_ssp
from cosim.version import package_version

SPIRAL_SSP = "spiral.ssp"

#: The FMUs of a build: the spiral system's, and the reference of a mission.
BUILT_MODELS = (*SPIRAL_MODELS, MISSION_MODEL)

#: Subfolder of a build folder that holds the FMI 3.0 FMUs and their spiral.ssp.
FMI3_DIR = "fmi3"


@dataclass(frozen=True)
class FmuSet:
    """The FMUs of one FMI version (:data:`BUILT_MODELS`) and the spiral system over them."""

    fmi_version: int
    folder: Path
    fmus: dict[str, Path]  # model name -> FMU
    ssp: Path
    cross_check: dict[str, Path] | None = None  # model name -> cross-check folder


@dataclass(frozen=True)
class BuildReport:
    out_dir: Path
    fmus: dict[str, Path]  # model name -> FMU (FMI 2.0)
    ssp: Path
    native: Path | None  # AUVPlantC.fmu, if it was built
    native_note: str | None  # why the native plant was not built
    #: every FMU set built, by FMI version (2 always; 3 with fmi_versions=(2, 3))
    sets: dict[int, FmuSet] | None = None

    @property
    def paths(self) -> list[Path]:
        """Every file and cross-check folder written, FMI 2.0 first."""
        out: list[Path] = []
        for fmu_set in (self.sets or {}).values():
            out += [*fmu_set.fmus.values(), fmu_set.ssp, *(fmu_set.cross_check or {}).values()]
            if fmu_set.fmi_version == 2 and self.native:
                out.append(self.native)
        return out


def build_fmu_set(folder: Path, *, fmi_version: int = 2,
                  start_values: Mapping[str, Mapping[str, object]] | None = None,
                  cross_check: bool = False) -> FmuSet:
    """The FMUs of one FMI version (:data:`BUILT_MODELS`) and ``spiral.ssp`` in ``folder``; with
    ``cross_check`` also ``folder/cross-check/`` (:func:`cosim.spiral.crosscheck.write_cross_check`).

    ``start_values`` maps model names to the parameter defaults to build that FMU with.
    """
    folder = Path(folder)
    try:
        with staged_files(folder) as staging:  # each FMU appears whole, or not at all
            built = build_all(staging, start_values, fmi_version=fmi_version, models=BUILT_MODELS)
    except BuildError as exc:
        raise CosimError(str(exc)) from exc
    fmus = {model: folder / path.name for model, path in built.items()}
    ssp = write_ssp(_spiral_system_of_build(folder, start_values or {}), folder / SPIRAL_SSP)
    folders = None
    if cross_check:
        folders = {model: written.folder for model, written in write_cross_check(folder).items()}
    return FmuSet(fmi_version, folder, fmus, ssp, folders)


def _spiral_system_of_build(folder: Path, start_values: Mapping[str, Mapping[str, object]]):
    """The spiral system over a build; a parameter the FMUs were built with wins over the
    scenario's binding of it (``build --param plant.eta0.x=5`` starts the plant at x = 5)."""
    system = spiral_system(folder)
    component = {model: name for name, model in FMU_NAMES.items()}
    bound = system.parameters()
    rebound = {f"{component[model]}.{var}": value for model, values in start_values.items()
               for var, value in values.items() if f"{component[model]}.{var}" in bound}
    return system.with_parameters(rebound) if rebound else system


def build_project(out_dir: Path, *, native: bool = True,
                  start_values: Mapping[str, object] | None = None,
                  fmi_versions: tuple[int, ...] = (2,), cross_check: bool = False) -> BuildReport:
    """Build AUVPlant, BacksteppingController, SpiralReference, WaypointReference, spiral.ssp and
    (where a C compiler is present) the native plant AUVPlantC.fmu into ``out_dir``.

    ``start_values`` ({"plant.m": 250.0, ...}, component names of the spiral system) builds
    the pythonfmu FMUs with other parameter defaults. The FMI 2.0 FMUs are always built;
    ``fmi_versions=(2, 3)`` adds the FMI 3.0 FMUs and their spiral.ssp in ``out_dir/fmi3``.
    ``cross_check`` adds the FMI cross-check folders of every FMU set (see the module doc).
    """
    out_dir = check_output_dir(out_dir)
    unknown = sorted(set(fmi_versions) - set(FMI_VERSIONS))
    if unknown:
        raise CosimError(f"FMI version(s) {unknown} are not supported; choose from {list(FMI_VERSIONS)}")
    per_fmu: dict[str, dict[str, object]] = {}
    for key, value in (start_values or {}).items():
        component, _, name = key.partition(".")
        if component not in FMU_NAMES:
            raise CosimError(f"--param {key}: unknown component {component!r}; components are {', '.join(FMU_NAMES)}")
        per_fmu.setdefault(FMU_NAMES[component], {})[name] = value
    try:  # every value as its FMU would check it, before anything is built
        for model, values in per_fmu.items():
            checked_start_values(model, values)
    except BuildError as exc:
        raise CosimError(str(exc)) from None
    sets = {2: build_fmu_set(out_dir, fmi_version=2, start_values=per_fmu, cross_check=cross_check)}
    if 3 in fmi_versions:
        sets[3] = build_fmu_set(out_dir / FMI3_DIR, fmi_version=3, start_values=per_fmu, cross_check=cross_check)
    fmus, ssp = sets[2].fmus, sets[2].ssp
    native_fmu, note = None, None
    if native:
        try:
            with staged_files(out_dir) as staging:
                native_fmu = out_dir / build_native_plant_set(staging, tuple(sets), fmi3_folder=FMI3_DIR,
                                                              start_values=per_fmu.get("AUVPlant")).name
        except NativeBuildError as exc:
            note = str(exc)
    return BuildReport(out_dir, fmus, ssp, native_fmu, note, sets)


def source_digest() -> str:
    """A digest of every source file the FMUs are built from, so a changed checkout rebuilds."""
    h = hashlib.sha256()
    for pkg in (auv_model, controller, fmu_src, cosim.build):
        root = Path(pkg.__file__).parent
        for f in sorted(root.rglob("*")):
            if f.is_file() and f.suffix in (".py", ".c", ".h"):
                h.update(str(f.relative_to(root.parent)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


def build_cache_dir() -> Path:
    """The on-demand build of this version and these sources: ``fmus/<version>-<digest>`` in the cache."""
    return cache_dir("fmus") / f"{package_version()}-{source_digest()}"


def cached_build() -> Path:
    """The FMU folder of this version of the project, built on first use (atomically)."""
    target = build_cache_dir()
    if (target / SPIRAL_SSP).is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".build-", dir=target.parent))
    try:
        build_project(staging, native=False)
        try:
            staging.rename(target)
        except OSError:  # another process finished first
            if not (target / SPIRAL_SSP).is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target

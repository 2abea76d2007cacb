"""Shared fixtures: the project's FMUs, built once per test session with pythonfmu (FMI 2.0)
and pythonfmu3 (FMI 3.0), and their FMI cross-check folders."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# the test FMUs' sources and their builder (tests/fmus/fmu_factory.py) are importable by name
sys.path.insert(0, str(Path(__file__).parent / "fmus"))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """AUVPlant.fmu, BacksteppingController.fmu, SpiralReference.fmu and spiral.ssp."""
    from cosim.spiral.build import build_project

    out = tmp_path_factory.mktemp("fmus")
    build_project(out, native=False)
    return out


@pytest.fixture(scope="session")
def spiral_ssp(fmu_dir) -> Path:
    return fmu_dir / "spiral.ssp"


@pytest.fixture(scope="session")
def fmi3_dir(tmp_path_factory) -> Path:
    """The three FMUs as FMI 3.0 (pythonfmu3) and their spiral.ssp, as ``build --fmi 3`` writes
    them into ``OUT/fmi3``."""
    from cosim.spiral.build import build_fmu_set

    out = tmp_path_factory.mktemp("fmi3")
    build_fmu_set(out, fmi_version=3)
    return out


@pytest.fixture(scope="session")
def cross_check_dirs(tmp_path_factory, fmu_dir, fmi3_dir) -> dict[int, Path]:
    """FMI version -> the cross-check folder (``<ModelName>/`` subfolders) of that FMU set."""
    from cosim.spiral.crosscheck import write_cross_check

    out = {}
    for version, folder in ((2, fmu_dir), (3, fmi3_dir)):
        target = tmp_path_factory.mktemp(f"cross_check_fmi{version}")
        write_cross_check(folder, target)
        out[version] = target
    return out


@pytest.fixture(scope="session")
def faulty_plant(tmp_path_factory) -> Path:
    """FaultyPlant.fmu: the AUVPlant interface, refusing every step from t = fail_at = 1 s."""
    import shutil

    from pythonfmu.builder import FmuBuilder

    import fmu_src.interface
    from cosim.build.python_fmus import FMU_SRC_RUNTIME, AdapterSpec, complete_fmu
    from cosim.build.native_layer import install_layer

    src = Path(__file__).parent / "fmus" / "faulty_plant.py"
    work = tmp_path_factory.mktemp("faulty_src")
    pkg = work / "fmu_src"
    pkg.mkdir()
    for f in sorted(FMU_SRC_RUNTIME):  # the same fmu_src as the project's FMUs (one interpreter per process)
        shutil.copy2(Path(fmu_src.__file__).parent / f, pkg / f)
    script = work / "script" / src.name
    script.parent.mkdir()
    shutil.copy2(src, script)
    out = tmp_path_factory.mktemp("faulty")
    fmu = Path(FmuBuilder.build_FMU(script, dest=out, project_files=[pkg]))
    outputs = fmu_src.interface.PLANT_OUTPUTS
    initial = fmu_src.interface.ETA0 + fmu_src.interface.NU0 + fmu_src.interface.NU0[:3]  # nu_r = nu_1
    spec = AdapterSpec("FaultyPlant", src, {n: () for n in outputs}, {n: (n0,) for n, n0 in zip(outputs, initial)})
    complete_fmu(fmu, spec)
    install_layer(fmu)
    return fmu

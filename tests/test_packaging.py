"""The installed package carries every file of its packages that it reads at run time: the C
sources and headers the FMU builds and the compiled loop compile, besides the modules. A
file left out of ``[tool.setuptools.package-data]`` works in the editable install of the tests
and fails after ``pip install .``, the README's first command."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("auv_model", "controller", "fmu_src", "cosim")


def package_files() -> set[str]:
    """Every file below the packages, as a wheel names it, byte code and caches left out."""
    return {p.relative_to(ROOT).as_posix() for name in PACKAGES for p in (ROOT / name).rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".so", ".o")}


@pytest.mark.slow
def test_the_wheel_holds_every_file_of_the_packages(tmp_path):
    # built from a clean copy: a checkout's build/ folder keeps the files of earlier builds
    source = tmp_path / "source"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "*.o")
    for name in PACKAGES:
        shutil.copytree(ROOT / name, source / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "wheel"),
                           str(source)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    [wheel] = (tmp_path / "wheel").glob("*.whl")
    with zipfile.ZipFile(wheel) as archive:
        held = set(archive.namelist())
    files = package_files()
    assert {"fmu_src/native/fmu_core.h", "cosim/engine/master_loop.c"} <= files
    assert sorted(files - held) == []

"""The README section "Using the FMUs in other tools" runs as written.

Every ```sh and ```python block of the section runs, in the order of the page, in one folder:
the first block (``auv-cosim build --out fmus``) writes the FMUs the others use. Shell blocks
run in bash (``set -euo pipefail``) with this checkout's ``python`` and ``auv-cosim`` first on
the PATH; Python blocks run in a fresh interpreter each, and a block's ``# ...`` comment lines
right after a ``print`` are the output it must print (``...`` matches anything, as in
doctests). The OMSimulator subsection is marked as not verified and holds ```text blocks only.
"""

from __future__ import annotations

import csv
import doctest
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import interop_setup as setup

REPO = Path(__file__).resolve().parent.parent
SECTION_TITLE = "## Using the FMUs in other tools"
UNVERIFIED = "(not verified here)"


def section() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    start = text.index(SECTION_TITLE)
    end = text.find("\n## ", start + len(SECTION_TITLE))
    return text[start:end if end >= 0 else None]


def subsections() -> dict[str, list[tuple[str, str]]]:
    """Subsection title ("" for the introduction) -> its fenced blocks as (language, code)."""
    out: dict[str, list[tuple[str, str]]] = {}
    for part in re.split(r"\n(?=### )", section()):
        title = part.splitlines()[0][4:].strip() if part.startswith("### ") else ""
        out[title] = re.findall(r"```(\w+)\n(.*?)```", part, re.S)
    return out


def env() -> dict[str, str]:
    path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    return dict(os.environ, PATH=path, PYTHONPATH=str(REPO))


def run_block(language: str, code: str, folder: Path) -> None:
    if language == "sh":
        proc = subprocess.run(["bash", "-c", "set -euo pipefail\n" + code], cwd=folder, env=env(),
                              capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, f"{code}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
        return
    assert language == "python", f"a ```{language} block: only sh and python blocks are run"
    proc = subprocess.run([sys.executable, "-c", code], cwd=folder, env=env(), capture_output=True, text=True,
                          timeout=1800)
    assert proc.returncode == 0, f"{code}\n{proc.stderr[-4000:]}"
    want = printed(code)
    if want:
        checker = doctest.OutputChecker()
        assert checker.check_output(want, proc.stdout, doctest.ELLIPSIS), (want, proc.stdout)


def printed(code: str) -> str:
    """The ``# ...`` lines that follow print calls: the output the block shows."""
    lines, out, after_print = code.splitlines(), [], False
    for line in lines:
        if line.startswith("print("):
            after_print = True
        elif after_print and line.startswith("# "):
            out.append(line[2:])
        else:
            after_print = False
    return "\n".join(out) + "\n" if out else ""


def test_the_section_has_the_blocks_this_test_runs():
    blocks = subsections()
    assert [lang for lang, _ in blocks[""]] == ["sh"] and "auv-cosim build --out fmus" in blocks[""][0][1]
    runnable = {title for title, found in blocks.items() if any(lang != "text" for lang, _ in found)}
    assert runnable == {"", "FMPy", "libcosim (Open Simulation Platform)", "ecos (Vico)"}
    unverified = [title for title in blocks if UNVERIFIED in title]
    assert unverified == ["OMSimulator (not verified here)"]
    assert {lang for lang, _ in blocks[unverified[0]]} == {"text"}


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("readme_other_tools")
    for language, code in subsections()[""]:
        run_block(language, code, out)
    return out


@pytest.mark.slow
def test_introduction_builds_and_shows_the_recorded_python(folder):
    record = (folder / "fmus" / "AUVPlant.fmu").is_file()
    assert record
    proc = subprocess.run(["unzip", "-p", "fmus/AUVPlant.fmu", "resources/auv_cosim_python.txt"], cwd=folder,
                          capture_output=True, text=True, check=True)
    assert f"executable={sys.executable}" in proc.stdout and "library=/" in proc.stdout


def _last_row(path: Path) -> dict[str, float]:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return {k.strip('"'): float(v) for k, v in rows[-1].items()}


@pytest.mark.slow
def test_fmpy_commands(folder):
    for language, code in subsections()["FMPy"]:
        run_block(language, code, folder)
    c, py = _last_row(folder / "c.csv"), _last_row(folder / "py.csv")
    assert c == py  # as the README says: the same last rows
    assert c["time"] == 300.0
    assert round(c["eta.x"], 3) == 301.709 and round(c["nu.u"], 5) == 1.01477


@pytest.mark.slow
def test_libcosim_snippets(folder):
    setup.require(setup.ensure_libcosim_runtime)
    for language, code in subsections()["libcosim (Open Simulation Platform)"]:
        run_block(language, code, folder)


@pytest.mark.slow
def test_ecos_snippets_and_command_line(folder):
    setup.require(setup.ensure_ecos_runtime)
    for language, code in subsections()["ecos (Vico)"]:
        run_block(language, code, folder)
    with (folder / "spiral.csv").open() as f:
        assert sum(1 for _ in f) == 1 + 6001  # a header, then t = 0 ... 300 s

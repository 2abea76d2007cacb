"""Hostile and careless inputs: each is refused with one clear line, and nothing outside the
output folder changes.

The inputs: SSD component sources that are absolute, escape the archive (or the folder of an
``.ssd``) or are ``file:`` URIs; ParameterBinding sources pointing at ``/etc/hostname``; a
DOCTYPE in the SSD; an archive member that expands far beyond its compressed size; corrupt,
non-zip and zip-slip FMUs for ``run --replace`` and ``validate``; a modelDescription with an
undefined entity; output files in ``--out`` that are links to files outside it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
from pathlib import Path

import pytest

from cosim.archives import DEFAULT_MAX_EXTRACT_MB
from cosim.cli import main

STOP = ["--stop-time", "1"]


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (links as their target) with its SHA-256."""
    state = {}
    for path in sorted(folder.rglob("*")):
        if path.is_symlink():
            state[str(path)] = "-> " + os.readlink(path)
        elif path.is_file():
            state[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            state[str(path)] = "dir"
    return state


@pytest.fixture
def world(tmp_path, monkeypatch):
    """A working folder (the current directory) and a folder of precious files beside it; the
    test asserts at the end that only the output folder changed."""
    work = tmp_path / "work"
    work.mkdir()
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep me\n")
    (precious / "plot.png").write_bytes(b"not a plot")
    monkeypatch.chdir(work)
    monkeypatch.setenv("AUV_COSIM_CACHE", str(tmp_path / "cache"))
    before = snapshot(precious), Path("/etc/hostname").read_bytes()
    yield work, precious
    assert (snapshot(precious), Path("/etc/hostname").read_bytes()) == before


def rewrite_ssp(source: Path, target: Path, edit=lambda ssd: ssd, extra=None, drop=()) -> Path:
    """A copy of the archive ``source`` with its SSD edited (bytes -> bytes), members added
    (name -> bytes) and members left out."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if info.filename in drop:
                continue
            data = zin.read(info)
            if info.filename == "SystemStructure.ssd":
                data = edit(data)
            zout.writestr(info.filename, data)
        for name, data in (extra or {}).items():
            zout.writestr(name, data)
    return target


def set_source(component: str, value: str):
    """An SSD edit: the ``source`` attribute of ``component`` becomes ``value``."""
    def edit(ssd: bytes) -> bytes:
        pattern = rb'(<ssd:Component name="' + component.encode() + rb'"[^>]*?source=")[^"]*(")'
        out, n = re.subn(pattern, rb"\g<1>" + value.encode() + rb"\g<2>", ssd)
        assert n == 1, ssd[:400]
        return out
    return edit


def external_binding(component: str, value: str):
    """An SSD edit: ``component``'s inline parameter values become a binding with ``source``."""
    def edit(ssd: bytes) -> bytes:
        text = ssd.decode()
        start = text.index(f'<ssd:Component name="{component}"')
        b0 = text.index("<ssd:ParameterBindings>", start)
        b1 = text.index("</ssd:ParameterBindings>", b0) + len("</ssd:ParameterBindings>")
        replacement = (f'<ssd:ParameterBindings><ssd:ParameterBinding source="{value}"/>'
                       f"</ssd:ParameterBindings>")
        return (text[:b0] + replacement + text[b1:]).encode()
    return edit


def both_refuse(capsys, system: Path, out: Path, *needles: str) -> None:
    """``run`` and ``validate`` refuse ``system`` with a message holding every needle; the run
    writes nothing."""
    code, _, err = run_cli(["run", "--system", system, *STOP, "--out", out, "--no-plot"], capsys)
    assert code == 1, err
    assert err.startswith("auv-cosim run: error: ") and "Traceback" not in err
    first = err.splitlines()[0]
    for needle in needles:
        assert needle in first, (needle, err)
    assert not (out / "results.csv").exists() and not (out / "summary.json").exists()
    code, stdout, _ = run_cli(["validate", system], capsys)
    assert code == 1 and "valid" not in stdout.replace("invalid", "")
    for needle in needles:
        assert needle in stdout, (needle, stdout)


# ------------------------------------------------------------------ SSP sources outside the file


@pytest.mark.parametrize("source", ["/abs/AUVPlant.fmu", "ABSOLUTE", "../AUVPlant.fmu",
                                    "resources/../../AUVPlant.fmu", "file:///abs/AUVPlant.fmu",
                                    "FILE_URI"])
def test_a_component_source_outside_the_archive_is_refused(spiral_ssp, fmu_dir, world, capsys, source):
    work, _ = world
    real = str(fmu_dir / "AUVPlant.fmu")  # a real FMU outside: must not be loaded either
    source = {"ABSOLUTE": real, "FILE_URI": Path(real).as_uri()}.get(source, source)
    hostile = rewrite_ssp(spiral_ssp, work / "hostile.ssp", set_source("plant", source))
    both_refuse(capsys, hostile, work / "out", "<ssd:Component name='plant'>", "attribute 'source'",
                repr(source), "outside the archive", "expected a path inside it")


def test_a_component_source_outside_the_folder_of_an_ssd_is_refused(spiral_ssp, fmu_dir, world, capsys):
    work, _ = world
    folder = work / "system"
    folder.mkdir()
    with zipfile.ZipFile(spiral_ssp) as archive:
        archive.extractall(folder)
    ssd = folder / "SystemStructure.ssd"
    (work / "AUVPlant.fmu").write_bytes((fmu_dir / "AUVPlant.fmu").read_bytes())  # beside, outside
    ssd.write_bytes(set_source("plant", "../AUVPlant.fmu")(ssd.read_bytes()))
    both_refuse(capsys, ssd, work / "out", "<ssd:Component name='plant'>", "attribute 'source'",
                "'../AUVPlant.fmu'", "outside the folder of the .ssd", str(folder))


@pytest.mark.parametrize("source", ["/etc/hostname", "../../../etc/hostname", "file:///etc/hostname"])
def test_a_parameter_binding_source_outside_the_archive_is_refused(spiral_ssp, world, capsys, source):
    work, _ = world
    hostile = rewrite_ssp(spiral_ssp, work / "hostile.ssp", external_binding("plant", source))
    both_refuse(capsys, hostile, work / "out", "<ssd:ParameterBinding>", "attribute 'source'",
                repr(source), "outside the archive")


def test_a_parameter_binding_inside_the_archive_still_works(spiral_ssp, world, capsys):
    work, _ = world
    ssv = (b'<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet xmlns:ssv='
           b'"http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="p">'
           b'<ssv:Parameters><ssv:Parameter name="eta0.x"><ssv:Real value="4.5"/></ssv:Parameter>'
           b"</ssv:Parameters></ssv:ParameterSet>")
    ok = rewrite_ssp(spiral_ssp, work / "ok.ssp", external_binding("plant", "resources/plant.ssv"),
                     extra={"resources/plant.ssv": ssv})
    code, _, err = run_cli(["run", "--system", ok, *STOP, "--out", work / "out", "--no-plot"], capsys)
    assert code == 0, err
    first = (work / "out" / "results.csv").read_text().splitlines()[1]
    header = (work / "out" / "results.csv").read_text().splitlines()[0].split(",")
    assert float(first.split(",")[header.index('"plant.eta.x"')]) == 4.5


# ------------------------------------------------------------------ XML and archive bombs


def test_a_doctype_in_the_ssd_is_refused(spiral_ssp, world, capsys):
    work, _ = world

    def doctype(ssd: bytes) -> bytes:
        text = ssd.decode()
        head, rest = text.split("\n", 1)
        entity = '<!DOCTYPE ssd:SystemStructureDescription [<!ENTITY n "spiral">]>\n'
        return (head + "\n" + entity + rest.replace('name="spiral"', 'name="&n;"', 1)).encode()

    hostile = rewrite_ssp(spiral_ssp, work / "doctype.ssp", doctype)
    both_refuse(capsys, hostile, work / "out", "SystemStructure.ssd", "DOCTYPE",
                "SSP files have no document type declaration")


def zeros_member(size_mb: int) -> bytes:
    """A deflated archive member of ``size_mb`` MB of zeros, as raw archive bytes."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z, z.open("resources/padding.bin", "w") as f:
        block = bytes(1 << 20)
        for _ in range(size_mb):
            f.write(block)
    return buffer.getvalue()


def with_member(spiral_ssp: Path, target: Path, member_zip: bytes) -> Path:
    with zipfile.ZipFile(io.BytesIO(member_zip)) as src, zipfile.ZipFile(spiral_ssp) as base, \
            zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as out:
        for info in base.infolist():
            out.writestr(info, base.read(info))
        info = src.infolist()[0]
        with src.open(info) as f, out.open(info.filename, "w", force_zip64=True) as g:
            while chunk := f.read(1 << 20):
                g.write(chunk)
    return target


def test_an_archive_that_expands_beyond_the_limit_is_refused(spiral_ssp, world, capsys, monkeypatch):
    work, _ = world
    hostile = with_member(spiral_ssp, work / "bomb.ssp", zeros_member(150))
    # 150 MB of zeros compress to almost nothing: the bomb adds a fraction of a megabyte
    assert hostile.stat().st_size - Path(spiral_ssp).stat().st_size < 500_000
    monkeypatch.setenv("AUV_COSIM_MAX_EXTRACT_MB", "100")
    both_refuse(capsys, hostile, work / "out", "bomb.ssp", "expands to 15", "MB",
                "above the limit of 100 MB", "AUV_COSIM_MAX_EXTRACT_MB")
    cache = Path(os.environ["AUV_COSIM_CACHE"])
    assert not [p for p in cache.rglob("padding.bin")] if cache.exists() else True


@pytest.mark.slow
def test_the_default_extraction_limit_is_a_few_hundred_megabytes(spiral_ssp, world, capsys):
    assert 200 <= DEFAULT_MAX_EXTRACT_MB <= 1000
    work, _ = world
    hostile = with_member(spiral_ssp, work / "bomb.ssp", zeros_member(DEFAULT_MAX_EXTRACT_MB + 10))
    code, stdout, _ = run_cli(["validate", hostile], capsys)
    assert code == 1 and f"above the limit of {DEFAULT_MAX_EXTRACT_MB} MB (the default" in stdout


# ------------------------------------------------------------------ FMUs that are not what they say


def fmu_with(fmu: Path, target: Path, replace=None, extra=None) -> Path:
    """A copy of ``fmu`` with members replaced (name -> bytes) and added."""
    replace = replace or {}
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info, replace.get(info.filename, zin.read(info)))
        for name, data in (extra or {}).items():
            info = zipfile.ZipInfo(name)
            zout.writestr(info, data)
    return target


def bad_fmus(fmu_dir: Path, folder: Path) -> dict[str, tuple[Path, tuple[str, ...]]]:
    """Hostile FMUs and what their refusal must say."""
    plant = fmu_dir / "AUVPlant.fmu"
    truncated = folder / "truncated.fmu"
    truncated.write_bytes(plant.read_bytes()[: plant.stat().st_size // 2])
    text = folder / "text.fmu"
    text.write_text("this is not an FMU\n")
    slip = fmu_with(plant, folder / "slip.fmu", extra={"/tmp/auv-cosim-escaped.txt": b"x"})
    dotdot = fmu_with(plant, folder / "dotdot.fmu", extra={"../../auv-cosim-escaped.txt": b"x"})
    with zipfile.ZipFile(plant) as z:
        md = z.read("modelDescription.xml")
    entity = fmu_with(plant, folder / "entity.fmu",
                      {"modelDescription.xml": md.replace(b'modelName="', b'modelName="&undefined;', 1)})
    return {
        "truncated": (truncated, ("truncated.fmu", "not a valid FMU", "zip")),
        "text": (text, ("text.fmu", "not a valid FMU", "not a zip archive")),
        "absolute member": (slip, ("slip.fmu", "unsafe member path", "'/tmp/auv-cosim-escaped.txt'")),
        "dotdot member": (dotdot, ("dotdot.fmu", "unsafe member path", "'../../auv-cosim-escaped.txt'")),
        "undefined entity": (entity, ("entity.fmu", "modelDescription.xml", "undefined",
                                      "'undefined'")),
    }


@pytest.mark.parametrize("case", ["truncated", "text", "absolute member", "dotdot member",
                                  "undefined entity"])
def test_a_bad_fmu_is_refused_alike_by_run_replace_and_validate(spiral_ssp, fmu_dir, world, capsys, case):
    work, _ = world
    fmu, needles = bad_fmus(fmu_dir, work)[case]
    out = work / "out"
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--replace", f"plant={fmu}", *STOP, "--out", out,
                            "--no-plot"], capsys)
    assert code == 1 and "Traceback" not in err, err
    first = err.splitlines()[0]
    assert first.startswith("auv-cosim run: error: ")
    for needle in needles:
        assert needle in first, (needle, err)
    assert not (out / "results.csv").exists()
    code, stdout, _ = run_cli(["validate", fmu], capsys)
    assert code == 1 and f"{fmu}: valid" not in stdout
    for needle in needles:
        assert needle in stdout, (needle, stdout)
    assert not Path("/tmp/auv-cosim-escaped.txt").exists()
    assert not (work.parent / "auv-cosim-escaped.txt").exists()


# ------------------------------------------------------------------ outputs


def test_links_in_the_output_folder_are_replaced_not_written_through(spiral_ssp, world, capsys):
    work, precious = world
    out = work / "out"
    out.mkdir()
    (out / "summary.json").symlink_to(precious / "notes.txt")
    (out / "errors.png").symlink_to(precious / "plot.png")
    (out / "results.csv").symlink_to(precious / "absent.csv")  # dangling: must not be created
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--stop-time", "2", "--out", out], capsys)
    assert code == 0, err
    for name in ("summary.json", "errors.png", "results.csv"):
        assert not (out / name).is_symlink() and (out / name).stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    assert not (precious / "absent.csv").exists()  # the fixture checks the rest of precious/


def test_an_output_folder_that_is_a_file_is_refused_before_the_run(spiral_ssp, world, capsys):
    code, stdout, err = run_cli(["run", "--system", spiral_ssp, *STOP, "--out", "/etc/hostname"], capsys)
    assert code == 1
    assert err == ("auv-cosim run: error: --out /etc/hostname: is an existing file, expected a folder "
                   "(or a path where one can be made)\n")
    assert stdout == ""
    code, _, err = run_cli(["reference", *STOP, "--out", "/etc/hostname"], capsys)
    assert code == 1 and "--out /etc/hostname: is an existing file" in err
    for command in (["sweep", "--vary", "reference.radius=20,25", "--system", spiral_ssp],
                    ["study", "insensitivity", "--system", spiral_ssp], ["build"]):
        code, _, err = run_cli([*command, "--out", "/etc/hostname"], capsys)
        assert code == 1 and err.startswith(f"auv-cosim {command[0]}: error: --out /etc/hostname: is an existing "
                                            f"file, expected a folder"), err


def test_an_ssd_with_an_empty_system_name_is_refused(spiral_ssp, world, capsys):
    work, _ = world
    hostile = rewrite_ssp(spiral_ssp, work / "noname.ssp",
                          lambda ssd: ssd.replace(b'<ssd:System name="spiral"', b'<ssd:System name=""', 1))
    both_refuse(capsys, hostile, work / "out", "<ssd:System name=''>", "attribute 'name'", "empty")

"""Inputs that used to end in a traceback or a poor message: each gives one clear line naming
the cause and what is expected (corrupt FMUs, escaping sources and ``--out`` files are in
tests/test_hostile.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.engine.results import read_csv


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str, command: str = "run") -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"auv-cosim {command}: error: ") and "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("step, rows, size", [("1e-9", "300000000001 rows", "TB"), ("1e-6", "300000001 rows", "")])
def test_a_step_too_small_for_the_disk_is_refused_with_the_figures(spiral_ssp, tmp_path, capsys, monkeypatch,
                                                                    step, rows, size):
    if step == "1e-6":  # make the 1e-6 run too large for any disk, whatever this machine's free space
        monkeypatch.setattr("cosim.engine.results.CSV_BYTES_PER_VALUE", 10**9)
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--step", step, "--out", tmp_path / "o"], capsys)
    assert code == 1
    line = one_error_line(err)
    assert f"--step {float(step):g} s to 300 s would record {rows} of " in line
    assert size in line and "in memory" in line and "of CSV" in line and "free in" in line
    assert "choose a larger --step or a shorter --stop-time" in line
    assert not (tmp_path / "o" / "results.csv").exists()


def test_a_run_too_large_for_memory_streams_to_disk_with_the_same_results(spiral_ssp, tmp_path, capsys,
                                                                          monkeypatch):
    args = ["run", "--system", spiral_ssp, "--stop-time", "120", "--no-plot"]
    assert run_cli([*args, "--out", tmp_path / "memory"], capsys)[0] == 0
    monkeypatch.setenv("AUV_COSIM_MAX_MEMORY_MB", "0.5")  # 2401 rows of 41 values: 0.79 MB
    code, out, err = run_cli([*args, "--out", tmp_path / "streamed"], capsys)
    assert code == 0, err
    assert f"streaming the results to {tmp_path / 'streamed' / 'results.csv'} as the run goes: 2401 rows" in err
    a, b = read_csv(tmp_path / "memory" / "results.csv"), read_csv(tmp_path / "streamed" / "results.csv")
    assert a.dtype == b.dtype and np.array_equal(a.view(np.float64), b.view(np.float64))
    s_a = json.loads((tmp_path / "memory" / "summary.json").read_text())
    s_b = json.loads((tmp_path / "streamed" / "summary.json").read_text())
    for key in ("final_error_m", "max_error_after_100s_m", "settle_time_10cm_s", "time_reached_s", "steps"):
        assert s_a[key] == s_b[key], key
    assert s_b["rms_error_after_100s_m"] == pytest.approx(s_a["rms_error_after_100s_m"], rel=1e-12)
    assert "\r" not in err  # no progress display when stderr is not a terminal


def test_a_step_longer_than_the_run_proposes_only_valid_stop_times(spiral_ssp, tmp_path, capsys):
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--step", "400", "--out", tmp_path], capsys)
    line = one_error_line(err)
    assert code == 1 and "choose a stop time of 400 s or a step of at most 300 s" in line
    assert "stop time of 0 " not in line


@pytest.mark.parametrize("value", ["inf", "nan", "-5", "0"])
def test_reference_refuses_a_stop_time_that_is_not_a_finite_positive_number(tmp_path, capsys, value):
    code, _, err = run_cli(["reference", "--stop-time", value, "--out", tmp_path], capsys)
    line = one_error_line(err, "reference")
    assert code == 1 and f"--stop-time {float(value)!r}: the stop time must be a finite number > 0 s" in line
    assert "t = nan" not in line


def failed_run_line(spiral_ssp, out, capsys, param: str, stop_time: str) -> str:
    """The one line of a run with ``--param param`` that fails (exit status 1)."""
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--stop-time", stop_time, "--param", param,
                            "--out", out], capsys)
    assert code == 1
    return one_error_line(err)


def test_a_diverging_gain_fails_in_one_line_with_the_log_in_the_summary(spiral_ssp, tmp_path, capsys):
    out = tmp_path / "o"
    line = failed_run_line(spiral_ssp, out, capsys, "controller.K.x=1e12", "5")
    assert "component '" in line and "returned fmi2" in line and "at t = " in line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"].splitlines()[0] in line
    assert summary["final_error_m"] is None and summary["time_reached_s"] < 5.0  # no number from a partial run
    assert read_csv(out / "results.csv")["time"][-1] == summary["time_reached_s"]


def test_a_run_shorter_than_100_s_says_the_steady_state_does_not_apply(spiral_ssp, tmp_path, capsys):
    code, out, err = run_cli(["run", "--system", spiral_ssp, "--stop-time", "20", "--out", tmp_path, "--no-plot"],
                             capsys)
    assert code == 0, err
    assert "max error after 100 s        n/a: the run is shorter than 100 s" in out
    assert "never" not in out.split("max error after 100 s")[1].splitlines()[0]


def test_the_summary_records_how_the_run_was_made(spiral_ssp, fmu_dir, tmp_path, capsys):
    import hashlib

    out = tmp_path / "o"
    args = ["run", "--system", spiral_ssp, "--stop-time", "2", "--step", "0.1", "--algorithm", "jacobi",
            "--param", "reference.radius=25", "--param", "plant.m=183", "--replace",
            f"controller={fmu_dir / 'BacksteppingController.fmu'}", "--out", out]
    code, _, err = run_cli(args, capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    p = summary["provenance"]
    assert summary["status"] == "completed" and summary["time_reached_s"] == 2.0
    assert p["argv"] == ["auv-cosim", *map(str, args)]
    assert p["system"]["sha256"] == hashlib.sha256(spiral_ssp.read_bytes()).hexdigest()
    assert p["parameters"] == {"reference.radius": 25.0, "plant.m": 183.0}
    controller = fmu_dir / "BacksteppingController.fmu"
    assert p["replacements"]["controller"]["sha256"] == hashlib.sha256(controller.read_bytes()).hexdigest()
    assert (p["algorithm"], p["step_s"], p["stop_time_s"]) == ("jacobi", 0.1, 2.0)
    assert set(p["versions"]) >= {"auv-cosim", "fmpy", "pythonfmu", "pythonfmu3", "python"}
    assert p["versions"]["fmpy"] and p["platform"]["system"]
    assert p["started"] <= p["ended"]


def test_figure_titles_name_the_parameters_that_differ_from_the_defaults():
    from cosim.cli.commands import _changed, _title

    changed = _changed({"reference.radius": 25.0, "plant.m": 183.0}, {"reference.radius": 20.0, "plant.m": 183})
    assert changed == {"reference.radius": 25.0}  # plant.m = 183 is the default
    assert _title("co-simulation, h = 0.05 s, jacobi", changed, {"plant": "/x/AUVPlantC.fmu"}) == \
        "co-simulation, h = 0.05 s, jacobi; reference.radius = 25, plant = AUVPlantC.fmu"
    assert _title("continuous-time reference", {}) == "continuous-time reference"


# ----------------------------------------------------------------------------- FMUs that cannot run here


def altered_fmu(source, target, change=None, *, raw=None):
    """A copy of the FMU ``source`` at ``target`` with its modelDescription.xml text passed
    through ``change`` (or replaced by the bytes ``raw``)."""
    import zipfile

    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as new:
        for info in old.infolist():
            data = old.read(info)
            if info.filename == "modelDescription.xml":
                data = raw if raw is not None else change(data.decode()).encode()
            new.writestr(info, data)
    return target


def _no_interface(text: str) -> str:
    import re

    return re.sub(r"<(CoSimulation|ModelExchange)[^>]*/>", "", text)


FMU_PROBLEMS = {
    "no binary": (lambda t: t.replace('modelIdentifier="AUVPlant"', 'modelIdentifier="Missing"'),
                  "no binary for this platform: binaries/linux64/Missing.so is not in the FMU (co-simulation and "
                  "model exchange, modelIdentifier "
                  "'Missing'; its binaries: binaries/win64/AUVPlant.dll, binaries/linux64/AUVPlant.so)"),
    "no interface": (_no_interface,
                     "an FMU with neither a co-simulation nor a model-exchange interface (no <CoSimulation> or "
                     "<ModelExchange> element in modelDescription.xml); this master runs one of those"),
    "FMI 1.0": (lambda t: t.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'),
                "FMI 1.0 FMUs are not supported (FMI 2.0 and 3.0 are)"),
}


@pytest.mark.parametrize("case", list(FMU_PROBLEMS))
def test_an_fmu_that_cannot_run_here_is_refused_alike_by_run_and_validate(spiral_ssp, fmu_dir, tmp_path, capsys,
                                                                         case):
    change, problem = FMU_PROBLEMS[case]
    fmu = altered_fmu(fmu_dir / "AUVPlant.fmu", tmp_path / "Plant.fmu", change)
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--replace", f"plant={fmu}", "--stop-time", "1",
                            "--out", tmp_path / "o"], capsys)
    assert code == 1 and "Traceback" not in err
    assert f"Plant.fmu (component 'plant'): {problem}" in err or f"component 'plant' (Plant.fmu): {problem}" in err, err
    code, out, err = run_cli(["validate", fmu], capsys)
    assert code == 1 and err == ""
    assert f"  - {problem}" in out.splitlines(), out


def test_a_model_description_that_is_not_utf8_is_named_inside_its_fmu(fmu_dir, tmp_path, capsys):
    import zipfile

    with zipfile.ZipFile(fmu_dir / "AUVPlant.fmu") as archive:
        text = archive.read("modelDescription.xml")
    fmu = altered_fmu(fmu_dir / "AUVPlant.fmu", tmp_path / "Latin.fmu",
                      raw=text.replace(b'description="', b'description="\xe9\xff', 1))
    code, out, _ = run_cli(["validate", fmu], capsys)
    assert code == 1
    assert out.splitlines()[1].startswith("  - modelDescription.xml: not well-formed XML: Invalid bytes in "
                                          "character encoding, line 2")
    assert "Error reading file" not in out and str(tmp_path / "modelDescription.xml") not in out


def test_a_zip_member_with_a_wrong_checksum_is_refused_by_validate_as_by_run(spiral_ssp, fmu_dir, tmp_path, capsys):
    import zipfile

    bad = tmp_path / "Bad.fmu"
    with zipfile.ZipFile(fmu_dir / "AUVPlant.fmu") as old, zipfile.ZipFile(bad, "w", zipfile.ZIP_STORED) as new:
        for info in old.infolist():
            data = old.read(info)
            info.compress_type = zipfile.ZIP_STORED
            new.writestr(info, data)
    with zipfile.ZipFile(bad) as archive:
        member = archive.getinfo("resources/fmu_src/interface.py")
    data = bytearray(bad.read_bytes())
    start = member.header_offset + 30 + len(member.filename.encode()) + len(member.extra)
    data[start + member.file_size // 2] ^= 0x20  # one bit of the stored text: its CRC-32 no longer matches
    bad.write_bytes(bytes(data))
    code, _, err = run_cli(["run", "--system", spiral_ssp, "--replace", f"plant={bad}", "--stop-time", "1",
                            "--out", tmp_path / "o"], capsys)
    assert code == 1 and "Traceback" not in err and "Bad CRC-32" in err, err
    code, out, _ = run_cli(["validate", bad], capsys)
    assert code == 1
    assert out.splitlines() == [f"{bad}: 1 problem(s)", "  - not a valid FMU: the member "
                                "resources/fmu_src/interface.py does not match its checksum (a corrupt archive)"]


@pytest.mark.parametrize("value", ["NaN", "INF", "-INF"])
def test_a_binding_that_is_not_finite_is_refused_by_validate_as_by_run(spiral_ssp, tmp_path, capsys, value):
    import zipfile

    with zipfile.ZipFile(spiral_ssp) as archive:
        archive.extractall(tmp_path / "s")
    ssd = tmp_path / "s" / "SystemStructure.ssd"
    text = ssd.read_text()
    head, _, tail = text.partition('name="eta0.x"')
    tail = tail.replace('value="', f'value="{value}" data-old="', 1)
    ssd.write_text(head + 'name="eta0.x"' + tail)
    problem = f"parameter binding plant.eta0.x = {float(value)!r}: expected a finite number"
    code, out, _ = run_cli(["validate", ssd], capsys)
    assert code == 1 and f"  - {problem}" in out.splitlines(), out
    code, _, err = run_cli(["run", "--system", ssd, "--stop-time", "1", "--out", tmp_path / "o"], capsys)
    assert code == 1 and problem in err and "Traceback" not in err


def test_the_structured_name_check_agrees_with_fmpys_parser():
    from lark import Lark

    from cosim.engine.preflight import STRUCTURED_NAME

    import fmpy.validation
    import inspect

    source = inspect.getsource(fmpy.validation._validate_variable_names)
    grammar = source.split('grammar = r"""')[1].split('"""')[0]
    parser = Lark(grammar, start="name")

    def fmpy_accepts(name: str) -> bool:
        try:
            parser.parse(name)
            return True
        except Exception:
            return False

    names = ["eta.x", "nu0.u", "tau.X", "a_1.b2[3]", "x[1,2].y", "der(x)", "der(a.b, 2)", "'q name'", "'a+b'.c",
             "_x", "k_i.u", "p_d_ddot.z", "1x", "a..b", "a.", ".a", "x[]", "x[1,]", "der(x", "a b", "a-b", "",
             "x[-1]", "der(1x)", "é", "a.'b c'[2]"]
    for name in names:
        assert bool(STRUCTURED_NAME.fullmatch(name)) == fmpy_accepts(name), name


def test_validate_reports_an_illegal_structured_name(fmu_dir, tmp_path, capsys):
    fmu = altered_fmu(fmu_dir / "AUVPlant.fmu", tmp_path / "Named.fmu",
                      lambda t: t.replace('name="five_dof"', 'name="1five_dof"', 1))
    code, out, _ = run_cli(["validate", fmu], capsys)
    assert code == 1
    assert any(line.startswith('  - "1five_dof" (line ') and line.endswith('is not a legal variable name for naming '
                                                                     'convention "structured"')
               for line in out.splitlines()), out


def test_an_fmu_refusal_ends_in_the_fmus_own_words_not_a_traceback(spiral_ssp, tmp_path, capsys):
    out = tmp_path / "o"
    line = failed_run_line(spiral_ssp, out, capsys, "plant.m=-1", "1")
    assert line.endswith("vehicle parameter m must be > 0, got -1.0 (rows up to the failure in results.csv; "
                         "the full message in summary.json)"), line
    assert "Traceback" not in line and " | " not in line
    assert "Traceback (most recent call last)" in json.loads((out / "summary.json").read_text())["error"]


# ----------------------------------------------------------------------------- one writer per folder


@pytest.mark.slow
def test_a_second_run_into_a_folder_in_use_is_refused_naming_it(spiral_ssp, tmp_path):
    import subprocess
    import sys
    import time

    from cosim.files import LOCK_FILE

    out = tmp_path / "o"
    cli = [sys.executable, "-c", "import sys; from cosim.cli import main; sys.exit(main())"]
    first = subprocess.Popen([*cli, "run", "--system", str(spiral_ssp), "--stop-time", "300", "--out", str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while first.poll() is None and not (out / LOCK_FILE).exists():
        time.sleep(0.005)
    second = subprocess.run([*cli, "run", "--system", str(spiral_ssp), "--stop-time", "2", "--step", "0.1",
                             "--out", str(out)], capture_output=True, text=True)
    _, err = first.communicate(timeout=600)
    assert first.returncode == 0, err
    assert second.returncode == 1
    line = one_error_line(second.stderr)
    assert line == (f"auv-cosim run: error: --out {out}: another auv-cosim run (pid {first.pid}) is writing this "
                    f"folder (it holds {out / LOCK_FILE}); wait for it to end or give another --out")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_time_s"] == 300.0 and summary["step_s"] == 0.05  # the first run's, whole
    assert read_csv(out / "results.csv")["time"][-1] == 300.0
    assert not (out / LOCK_FILE).exists()


@pytest.mark.parametrize("scales, bad", [("nan", "nan"), ("abc", "abc"), ("0.5,inf", "inf")])
def test_bad_coupling_scales_are_refused_naming_the_option_and_leave_no_folder(tmp_path, capsys, scales, bad):
    out = tmp_path / "study"
    code, _, err = run_cli(["study", "insensitivity", f"--scales={scales}", "--out", out], capsys)
    assert code == 1
    line = one_error_line(err, "study")
    assert line == (f"auv-cosim study: error: --scales {scales!r}: expected comma-separated numbers (finite), "
                    f"got {bad!r}")
    assert not out.exists()


def test_a_negative_seed_is_refused_naming_the_option(spiral_ssp, tmp_path, capsys):
    out = tmp_path / "s"
    code, _, err = run_cli(["sweep", "--system", spiral_ssp, "--seed", "-1", "--samples", "2", "--uniform",
                            "plant.m=180,200", "--stop-time", "1", "--out", out], capsys)
    assert code == 1
    assert one_error_line(err, "sweep") == "auv-cosim sweep: error: --seed -1: expected a whole number >= 0"
    code, _, err = run_cli(["study", "montecarlo", "--system", spiral_ssp, "--samples", "2", "--seed", "-3",
                            "--stop-time", "1", "--out", out], capsys)
    assert code == 1 and "--seed -3: expected a whole number >= 0" in err
    assert not out.exists()


def test_validate_reports_what_only_the_master_refuses(fmi3_dir, tmp_path, capsys):
    """A pythonfmu3 FMU receives no start time: a system that starts later is refused by run, and
    validate says the same."""
    from dataclasses import replace

    from cosim.ssp.archive import read_system, write_ssp

    later = write_ssp(replace(read_system(fmi3_dir / "spiral.ssp"), start_time=1.0), tmp_path / "later.ssp")
    code, out, _ = run_cli(["validate", later], capsys)
    assert code == 1
    problems = [line for line in out.splitlines() if line.startswith("  - ")]
    assert problems and all("start time 1.0 s, but PythonFMU3" in p for p in problems), out
    code, _, err = run_cli(["run", "--system", later, "--stop-time", "2", "--out", tmp_path / "o"], capsys)
    assert code == 1 and problems[0][4:] in err

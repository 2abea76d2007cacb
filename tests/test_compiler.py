"""The project's C-compiler helper (cosim.build.compiler): CC with arguments, the digest cache,
clear errors."""

from __future__ import annotations

import ctypes

import pytest

from cosim.build import compiler

pytestmark = pytest.mark.skipif(not compiler.compiler_available(), reason="no C compiler (gcc) on the PATH")

SOURCE = "int answer(void) { return ANSWER; }\n"


def _source(tmp_path, text=SOURCE):
    path = tmp_path / "answer.c"
    path.write_text(text)
    return path


def test_compiles_once_per_digest_and_anew_when_an_input_changes(tmp_path):
    src = _source(tmp_path)
    first = compiler.compile_shared("answer", [src], flags=["-DANSWER=42"], cache=tmp_path / "cache")
    assert ctypes.CDLL(str(first)).answer() == 42
    stamp = first.stat().st_mtime_ns
    again = compiler.compile_shared("answer", [src], flags=["-DANSWER=42"], cache=tmp_path / "cache")
    assert again == first and again.stat().st_mtime_ns == stamp  # taken from the cache
    other = compiler.compile_shared("answer", [src], flags=["-DANSWER=43"], cache=tmp_path / "cache")
    assert other != first and ctypes.CDLL(str(other)).answer() == 43
    _source(tmp_path, SOURCE.replace("ANSWER", "ANSWER + 1"))
    changed = compiler.compile_shared("answer", [src], flags=["-DANSWER=42"], cache=tmp_path / "cache")
    assert changed not in (first, other) and ctypes.CDLL(str(changed)).answer() == 43
    assert not [p for p in (tmp_path / "cache").iterdir() if p.name.startswith(".")]  # no leftovers


def test_cc_with_arguments(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "gcc -g -DANSWER=7")
    assert compiler.compiler_command() == ["gcc", "-g", "-DANSWER=7"]
    lib = compiler.compile_shared("answer", [_source(tmp_path)], cache=tmp_path)
    assert ctypes.CDLL(str(lib)).answer() == 7
    monkeypatch.setenv("CC", "gcc -g -DANSWER=8")  # the command enters the digest
    assert compiler.compile_shared("answer", [_source(tmp_path)], cache=tmp_path) != lib


def test_missing_compiler_names_the_command_and_the_fix(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-cc-xyz -O1")
    assert not compiler.compiler_available()
    with pytest.raises(compiler.CompilerError, match=r"'no-such-cc-xyz' \(CC\) is not on the PATH.*CC environment"):
        compiler.compile_shared("answer", [_source(tmp_path)], cache=tmp_path)


def test_compile_error_shows_the_command_and_the_messages(tmp_path):
    with pytest.raises(compiler.CompilerError, match=r"(?s)compiling answer failed.*answer\.c.*ANSWER"):
        compiler.compile_shared("answer", [_source(tmp_path)], cache=tmp_path)  # ANSWER undefined
    with pytest.raises(compiler.CompilerError, match="does not exist"):
        compiler.compile_shared("answer", [tmp_path / "missing.c"], cache=tmp_path)

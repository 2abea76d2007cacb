"""The documentation cannot rot: its parameter tables are the code's, its examples run.

* Every table of ``docs/*.md`` opened by ``<!-- table: NAME -->`` lists exactly the parameters
  of the code's table NAME, with the code's default values and units.
* Every ```python block of ``docs/api.md``, and every block of another page preceded by
  ``<!-- runnable -->``, runs, in page order with one namespace per page, in a folder whose
  ``fmus/`` holds the project's FMUs and ``spiral.ssp`` (as ``auv-cosim build --out fmus``
  writes them). A block written as an interactive session (``>>>`` prompts) runs as a doctest:
  what it prints must be what the page shows.
* The README's command synopses list exactly the commands and options of the ``--help`` texts,
  and its table of ``summary.json`` keys the keys a run writes.
* Every link between the README and the pages of ``docs/`` points at a file that exists and,
  with ``#anchor``, at a heading of it.
"""

from __future__ import annotations

import doctest
import io
import re
from pathlib import Path

import pytest

import auv_model
import controller
from controller.mission import settings_table as mission_settings_table
from controller.reference import reference_table

DOCS = Path(__file__).resolve().parent.parent / "docs"

#: The code's tables that a page may reproduce, by the name its marker gives.
CODE_TABLES = {
    "auv_model.parameter_table": auv_model.parameter_table,
    "auv_model.settings_table": auv_model.settings_table,
    "auv_model.current_table": auv_model.current_table,
    "controller.parameter_table": controller.parameter_table,
    "controller.reference_table": reference_table,
    "controller.mission.settings_table": mission_settings_table,
}

_TABLE = re.compile(r"<!-- table: (?P<name>[\w.]+) -->\n(?P<body>.*?)\n<!-- end table -->", re.S)
_BLOCK = re.compile(r"(?P<marker><!-- runnable -->\n)?```python\n(?P<code>.*?)\n```", re.S)


def _cells(line: str) -> list[str]:
    # a table row; "\|" inside a cell is an escaped bar, not a separator
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]


def _value(text: str) -> float | bool:
    if text in ("true", "false"):
        return text == "true"
    return float(text.replace("−", "-"))


def _unit(text: str) -> str:
    return text.replace("²", "2").replace("·", " ")


def doc_tables() -> list[tuple[str, str, str]]:
    """(page, table name, table text) of every marked table in docs/."""
    return [(page.name, m["name"], m["body"]) for page in sorted(DOCS.glob("*.md"))
            for m in _TABLE.finditer(page.read_text(encoding="utf-8"))]


def parse_table(body: str) -> dict[str, tuple[float | bool, str]]:
    """{parameter name: (value, unit)} of a marked table; a row may name several parameters
    (```K.x`, `K.y``) that share its value and unit."""
    lines = [line for line in body.splitlines() if line.startswith("|")]
    header = [h.lower() for h in _cells(lines[0])]
    value_col, unit_col = header.index("value"), header.index("unit")
    rows: dict[str, tuple[float | bool, str]] = {}
    for line in lines[2:]:
        cells = _cells(line)
        names = re.findall(r"`([^`]+)`", cells[0])
        assert names, f"row without a `parameter` name: {line}"
        for name in names:
            assert name not in rows, f"parameter {name} listed twice"
            rows[name] = (_value(cells[value_col]), _unit(cells[unit_col]))
    return rows


def test_every_code_table_is_documented_once():
    names = [name for _, name, _ in doc_tables()]
    assert sorted(names) == sorted(CODE_TABLES)


@pytest.mark.parametrize("page, name, body", doc_tables(), ids=lambda x: x if len(str(x)) < 40 else "")
def test_documented_table_matches_the_code(page, name, body):
    documented = parse_table(body)
    code = {row[0]: (row[1], row[2]) for row in CODE_TABLES[name]()}
    assert list(documented) == list(code), f"{page}: the parameters or their order differ from {name}()"
    for parameter, (value, unit) in code.items():
        doc_value, doc_unit = documented[parameter]
        if isinstance(value, bool):
            assert doc_value is value, f"{page}: {parameter} = {doc_value}, the code says {value}"
        else:
            assert isinstance(doc_value, float) and doc_value == value, (
                f"{page}: {parameter} = {doc_value}, the code says {value}")
        assert doc_unit == unit, f"{page}: unit of {parameter} is {doc_unit!r}, the code says {unit!r}"


def test_table_parser_sees_a_wrong_value():
    """The check above can fail: a table with one changed value or unit is told apart."""
    page, name, body = next(t for t in doc_tables() if t[1] == "auv_model.parameter_table")
    wrong = parse_table(body.replace("| `m` | m | 183 | kg |", "| `m` | m | 184 | kg |"))
    assert wrong["m"] == (184.0, "kg") and parse_table(body)["m"] == (183.0, "kg")
    assert parse_table(body)["I_x"] == (3.0, "kg m2")
    assert parse_table(body)["X_uu"] == (-16.0, "kg/m")


def runnable_pages() -> list[tuple[str, list[str]]]:
    """(page, its runnable blocks in order) for every page that has any."""
    pages = []
    for page in sorted(DOCS.glob("*.md")):
        blocks = [m["code"] for m in _BLOCK.finditer(page.read_text(encoding="utf-8"))
                  if page.name == "api.md" or m["marker"]]
        if blocks:
            pages.append((page.name, blocks))
    return pages


def test_api_page_has_examples():
    assert "api.md" in dict(runnable_pages())


def run_block(page: str, number: int, code: str, namespace: dict) -> None:
    """Run one block in ``namespace``: as a doctest if it has prompts, else as a script."""
    name = f"{page}, python block {number}"
    if ">>>" not in code:
        try:
            exec(compile(code, name, "exec"), namespace)
        except Exception as exc:
            raise AssertionError(f"{name} failed: {exc!r}\n{code}") from exc
        return
    test = doctest.DocTestParser().get_doctest(code, namespace, name, page, 0)
    report = io.StringIO()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    runner.run(test, out=report.write, clear_globs=False)
    namespace.update(test.globs)  # a doctest runs on a copy; later blocks see its names
    assert runner.failures == 0, f"{name}:\n{report.getvalue()}"


def test_a_doctest_block_that_prints_something_else_fails():
    run_block("x.md", 1, ">>> 1 + 1\n2\n", {})
    with pytest.raises(AssertionError, match="Expected:"):
        run_block("x.md", 1, ">>> 1 + 1\n3\n", {})


@pytest.mark.parametrize("page, blocks", runnable_pages(), ids=[p for p, _ in runnable_pages()])
def test_documented_examples_run(page, blocks, fmu_dir, tmp_path, monkeypatch):
    (tmp_path / "fmus").symlink_to(fmu_dir, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": f"docs_{page.removesuffix('.md')}"}
    for number, code in enumerate(blocks, start=1):
        run_block(page, number, code, namespace)


# ------------------------------------------------------------- the README's command synopses

README = DOCS.parent / "README.md"


def readme_synopses() -> dict[str, set[str]]:
    """{command: its --options} from the synopsis block of the README's "The command line";
    the command of ``auv-cosim --version`` is ``""``."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## The command line", 1)[1]
    block = section.split("```", 2)[1]
    synopses: dict[str, set[str]] = {}
    command = None
    for line in block.splitlines():
        if line.startswith("auv-cosim "):
            words = line.split()[1:]
            command = " ".join(w for w in words[:2] if re.fullmatch(r"[a-z]+", w))
            synopses.setdefault(command, set())
        if command is not None:
            synopses[command] |= set(re.findall(r"--[a-z][a-z0-9-]*", line))
    return synopses


def cli_help(command: str, capsys) -> str:
    from cosim.cli import main

    with pytest.raises(SystemExit) as exit_:
        main([*command.split(), "--help"])
    assert exit_.value.code == 0
    return capsys.readouterr().out


def help_options(command: str, capsys) -> set[str]:
    return set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", cli_help(command, capsys))) - {"--help"}


def subcommands(command: str, capsys) -> list[str]:
    """The subcommands a ``--help`` lists under its positional arguments."""
    text = cli_help(command, capsys)
    if "positional arguments:" not in text:
        return []
    listing = text.split("positional arguments:", 1)[1].split("options:", 1)[0]
    return re.findall(r"^    (\w+)", listing, re.M)


def test_readme_lists_every_command(capsys):
    commands = {""}  # auv-cosim --version
    for name in subcommands("", capsys):
        commands |= {f"{name} {inner}" for inner in subcommands(name, capsys)} or {name}
    assert "study insensitivity" in commands and "run" in commands
    assert set(readme_synopses()) == commands


@pytest.mark.parametrize("command", sorted(readme_synopses()))
def test_readme_synopsis_matches_the_help(command, capsys):
    assert readme_synopses()[command] == help_options(command, capsys)


# ------------------------------------------------------------------ links between the pages

_LINK = re.compile(r"\]\((?P<target>[^)\s]+)\)")


def slug(heading: str) -> str:
    """The anchor a Markdown renderer (GitHub) gives a heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def prose(page: Path) -> str:
    """The page without its code blocks (no headings or links inside them)."""
    return re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)


def anchors(page: Path) -> set[str]:
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", prose(page), re.M)}


def local_links() -> list[tuple[str, str]]:
    """(page relative to the repository, link target) of every link that is not a URL."""
    root = DOCS.parent
    return [(str(page.relative_to(root)), m["target"]) for page in [README, *sorted(DOCS.glob("*.md"))]
            for m in _LINK.finditer(prose(page)) if not re.match(r"[a-z]+:", m["target"])]


@pytest.mark.parametrize("page, target", local_links())
def test_links_between_pages_resolve(page, target):
    source = DOCS.parent / page
    path, _, anchor = target.partition("#")
    file = (source.parent / path).resolve() if path else source
    assert file.exists(), f"{page}: link to {target}: no file {file}"
    if anchor:
        assert anchor in anchors(file), f"{page}: link to {target}: {file.name} has no heading #{anchor}"


def test_slug_is_what_the_renderer_makes():
    assert slug("The roll angle drifts, and why") == "the-roll-angle-drifts-and-why"
    assert slug("Parameters (Table 1)") == "parameters-table-1"


# ------------------------------------------------------------- the README's summary.json keys


def readme_summary_keys() -> set[str]:
    section = README.read_text(encoding="utf-8").split("### Reading `summary.json`", 1)[1].split("\n#", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    return {key for row in rows for key in re.findall(r"`([a-z0-9_]+)`", _cells(row)[0])}


def test_readme_explains_every_key_of_summary_json(fmu_dir, tmp_path):
    import json

    from cosim.cli import main

    out = tmp_path / "run"
    assert main(["run", "--system", str(fmu_dir / "spiral.ssp"), "--stop-time", "1", "--no-plot",
                 "--out", str(out)]) == 0
    written = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert readme_summary_keys() == set(written)


def test_every_name_of_the_api_table_is_where_the_page_says():
    import importlib

    text = (DOCS / "api.md").read_text(encoding="utf-8").split("## ", 1)[0]
    rows = [_cells(line) for line in text.splitlines() if line.startswith("| `")]
    assert len(rows) >= 10
    for cells in rows:
        module = importlib.import_module(cells[1].strip("`"))
        for name in re.findall(r"`(\w+)", cells[0]):
            assert hasattr(module, name), f"docs/api.md: {module.__name__} has no {name}"


def test_the_docs_index_lists_every_page():
    index = (DOCS / "README.md").read_text(encoding="utf-8")
    pages = sorted(p.name for p in DOCS.glob("*.md") if p.name != "README.md")
    assert [p for p in pages if f"]({p})" not in index] == []

"""`rvz keys` and docs/experiment-keys.md: the reference of every experiment key, from the schema."""

from __future__ import annotations

from typer.testing import CliRunner

from conftest import ROOT
from rvzcli.cli import app
from rvzcli.config.reference import REGENERATE
from rvzcli.config.schema import SCHEMA

DOCS_PAGE = ROOT / "docs" / "experiment-keys.md"


def keys(*args: str) -> str:
    result = CliRunner().invoke(app, ["keys", *args])
    assert result.exit_code == 0, result.output
    return result.output


def test_the_docs_page_is_what_rvz_keys_prints():
    assert DOCS_PAGE.read_text(encoding="utf-8") == keys("--format", "markdown"), \
        f"docs/experiment-keys.md differs from the schema; regenerate it: {REGENERATE}"


def test_every_key_is_in_the_reference_once_per_section_with_its_columns():
    page = keys("--format", "markdown")
    for declared in SCHEMA:
        block = page.split(f"## {declared.heading}\n", 1)[1].split("\n## ", 1)[0]
        rows = [line for line in block.splitlines() if line.startswith("| `")]
        assert [row.split("`")[1] for row in rows] == list(declared.key_names)
        for row, key in zip(rows, declared.keys, strict=True):
            cells = [c.strip() for c in row.replace("\\|", "/").strip("|").split(" | ")]
            assert cells[1:5] == [key.type_text(), key.unit or "-", key.default_text(), key.meaning.replace("|", "/")]
            assert cells[5] == (key.paper or "-")


def test_text_format_and_section_filter():
    text = keys("--section", "uav", "--section", "[consensus]")
    headings = [line.split(":")[0] for line in text.splitlines() if line.startswith("[")]
    assert headings == ["[uav] or [[uav]]", "[consensus]"]
    assert "lands_on" in text and "K_4, eq. (17)" in text and "duration_s" not in text


def test_an_unknown_section_is_one_line_and_exit_2():
    result = CliRunner().invoke(app, ["keys", "--section", "uavs"])
    assert result.exit_code == 2 and "--section uavs: no such section (sections: experiment, sim" in result.output
    assert "Traceback" not in result.output

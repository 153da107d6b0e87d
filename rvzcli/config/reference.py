"""The reference of every experiment key, generated from the schema: `rvz keys` and
docs/experiment-keys.md (a test checks that page is what `rvz keys --format markdown` prints)."""

from __future__ import annotations

from collections.abc import Sequence

from rvzcli.config.reference_format import ReferenceFormat
from rvzcli.config.schema import SCHEMA, Key, Section
from rvzcli.core.errors import RvzError

REGENERATE = ".venv/bin/rvz keys --format markdown > docs/experiment-keys.md"

COLUMNS = ("key", "type", "unit", "default", "meaning", "paper")

INTRO = (
    "Every section and key an experiment file may hold, with its type and checks, unit, default (or",
    "required), meaning and the paper's symbol and equation. rvz refuses unknown and missing keys in",
    "one line naming the file, section and key. Units are SI; positions are in the paper frame",
    "(x east, y north, z up). `experiments/scenario1.toml` sets every key, with where its value",
    "comes from.",
)


def select_sections(names: Sequence[str]) -> tuple[Section, ...]:
    """The declared sections called `names` (all of them when empty), in schema order."""
    known = {s.name for s in SCHEMA}
    for name in names:
        if name.strip("[]") not in known:
            raise RvzError(f"--section {name}: no such section (sections: {', '.join(s.name for s in SCHEMA)})")
    wanted = {name.strip("[]") for name in names}
    return tuple(s for s in SCHEMA if not wanted or s.name in wanted)


def _row(key: Key) -> tuple[str, ...]:
    return (key.name, key.type_text(), key.unit or "-", key.default_text(), key.meaning, key.paper or "-")


def reference_text(sections: Sequence[Section]) -> str:
    """Plain text: per section its heading and doc, then one aligned line per key."""
    lines = [*INTRO, ""]
    for declared in sections:
        lines.append(f"{declared.heading}: {declared.doc}")
        rows = [COLUMNS, *(_row(k) for k in declared.keys)]
        widths = [max(len(row[i]) for row in rows) for i in range(len(COLUMNS) - 2)]
        for row in rows:
            cells = [cell.ljust(width) for cell, width in zip(row, widths, strict=False)]
            paper = f" (paper: {row[-1]})" if row is not rows[0] and row[-1] != "-" else ""
            lines.append(("  " + "  ".join([*cells, row[-2]]) + paper).rstrip())
        lines.append("")
    return "\n".join(lines)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def reference_markdown(sections: Sequence[Section]) -> str:
    """The docs page: an introduction, then per section a table of its keys."""
    lines = ["# Experiment keys", "",
             "Generated from `rvzcli/config/schema.py` by `rvz keys --format markdown`; do not edit by hand",
             f"(regenerate: `{REGENERATE}`).", "", *INTRO, ""]
    for declared in sections:
        lines += [f"## {declared.heading}", "", declared.doc, "",
                  "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
        for key in declared.keys:
            name, *rest = _row(key)
            lines.append("| " + " | ".join([f"`{name}`", *(_cell(c) for c in rest)]) + " |")
        lines.append("")
    return "\n".join(lines)


def render_reference(fmt: ReferenceFormat, section_names: Sequence[str] = ()) -> str:
    sections = select_sections(section_names)
    return reference_markdown(sections) if fmt is ReferenceFormat.MARKDOWN else reference_text(sections)

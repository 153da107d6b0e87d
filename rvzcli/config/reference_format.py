"""`rvz keys --format`'s values, in a module that imports nothing (the CLI reads them for --help
without loading the schema)."""

from __future__ import annotations

from enum import StrEnum


class ReferenceFormat(StrEnum):
    TEXT = "text"
    MARKDOWN = "markdown"

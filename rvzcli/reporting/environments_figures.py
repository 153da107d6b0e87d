"""Figures of `rvz environments` (placeholder until the figures are drawn)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def write_figures(out: Path, settings: Any, rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    return []

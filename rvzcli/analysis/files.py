"""Writing designed gains into an experiment file, keeping its layout and every other comment."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomlkit
from tomlkit.exceptions import TOMLKitError

from rvzcli.config.experiment import Experiment, ExperimentError, load_experiment, parse_experiment


def write_keys(path: Path, updates: Mapping[str, Any], comment: str) -> Experiment:
    """Set `section.key` entries of a valid experiment file to new values, each commented with
    `comment` (where the value now comes from) at the old comment's column; the new text is
    validated before it atomically replaces the file."""
    load_experiment(path)  # refuse to edit a file that is not a valid experiment to begin with
    doc = tomlkit.parse(path.read_text(encoding="utf-8"))
    for dotted, value in updates.items():
        section, key = dotted.split(".")
        table = doc.get(section)
        if table is None or key not in table:
            raise ExperimentError(f"{path}: [{section}] {key}: missing key, nothing written")
        old = table[key]
        column = len(f"{key} = {old.as_string()}") + len(old.trivia.comment_ws)
        item = tomlkit.item(value)
        item.comment(comment)
        item.trivia.comment_ws = " " * max(1, column - len(f"{key} = {item.as_string()}"))
        table[key] = item
    try:
        text = tomlkit.dumps(doc)
    except TOMLKitError as exc:  # pragma: no cover - tomlkit writes what it parsed
        raise ExperimentError(f"{path}: cannot write: {exc}") from None
    exp = parse_experiment(text, str(path))
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return exp

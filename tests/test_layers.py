"""The folders are layers: a module imports (at module level) only from its own folder and the ones
above it in this order, as the README's "How it is built" draws them."""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import ROOT

ORDER = ("core", "config", "models", "onboard", "control", "analysis", "link", "engine", "live",
         "studies", "reporting", "cli")
BESIDE = {frozenset({"studies", "reporting"})}  # run directories and the paper's values; tables and figures


def test_no_layer_imports_a_layer_below_it():
    rank = {name: i for i, name in enumerate(ORDER)}
    wrong = []
    for path in sorted((ROOT / "rvzcli").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if len(parts) < 3 or parts[1] not in rank:
            continue
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rvzcli."):
                target = node.module.split(".")[1]
                if target in rank and rank[target] > rank[parts[1]] and frozenset({target, parts[1]}) not in BESIDE:
                    wrong.append(f"{Path(*parts)} imports {node.module}")
    assert wrong == []

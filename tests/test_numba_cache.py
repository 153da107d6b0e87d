"""numba checks a cached function against its own file only; rvz keys its cache folder by every module
of the compiled layers, so a change in any of them (an autopilot a tick inlines, a layout's columns)
gets freshly compiled code instead of stale code loaded without a word."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import rvzcli
from rvzcli import _source_fingerprint


def _package(tmp_path: Path) -> Path:
    package = tmp_path / "rvzcli"
    for layer in (*rvzcli.COMPILED_LAYERS, "cli"):
        (package / layer).mkdir(parents=True)
        (package / layer / "module.py").write_text("X = 1\n")
    return package


def test_a_change_in_any_compiled_layer_moves_the_cache_folder(tmp_path: Path):
    package = _package(tmp_path)
    seen = {_source_fingerprint(package)}
    for i, layer in enumerate(rvzcli.COMPILED_LAYERS):
        (package / layer / "module.py").write_text(f"X = {i + 2}  # edited\n")
        seen.add(_source_fingerprint(package))
    assert len(seen) == 1 + len(rvzcli.COMPILED_LAYERS)


def test_the_command_line_layer_does_not_force_a_recompile(tmp_path: Path):
    package = _package(tmp_path)
    before = _source_fingerprint(package)
    (package / "cli" / "module.py").write_text("X = 2  # a new option\n")
    assert _source_fingerprint(package) == before


def test_numba_uses_the_keyed_folder_and_a_users_choice_stands(tmp_path: Path):
    code = "import rvzcli, numba.core.config as c; print(c.CACHE_DIR)"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"} | {"XDG_CACHE_HOME": str(tmp_path)}
    keyed = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert keyed.stdout.strip() == str(tmp_path / "rvz" / "numba" / _source_fingerprint(Path(rvzcli.__file__).parent))
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    mine = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert mine.stdout.strip() == str(tmp_path / "mine")

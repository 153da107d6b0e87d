"""Where the paper's experiment files live: `experiments/` in a checkout (editable install), or the
copy packed into the wheel as `rvzcli/_experiments`."""

from __future__ import annotations

from pathlib import Path

from rvzcli.core.errors import RvzError

_PACKAGED = Path(__file__).resolve().parents[1] / "_experiments"
_CHECKOUT = Path(__file__).resolve().parents[2] / "experiments"


def experiments_dir() -> Path:
    for candidate in (_PACKAGED, _CHECKOUT):
        if (candidate / "scenario1.toml").is_file():
            return candidate
    raise RvzError("cannot find the paper's experiment files (experiments/scenario1.toml); "
                   "reinstall rvz as the README says")


def scenario_path(scenario: int) -> Path:
    return experiments_dir() / f"scenario{scenario}.toml"

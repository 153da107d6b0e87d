"""Shared fixtures: the paper's experiments, short variants, and cached full runs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from rvzcli.experiment import Experiment, load_experiment
from rvzcli.sim import ControllerChoice, RunResult, simulate

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"


def scenario(n: int) -> Experiment:
    return load_experiment(EXPERIMENTS / f"scenario{n}.toml")


def shortened(exp: Experiment, duration_s: float) -> Experiment:
    return dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, duration_s=duration_s))


@pytest.fixture(scope="session")
def full_runs() -> dict[tuple[int, str], RunResult]:
    """The four runs of `rvz compare` (no files), computed once per test session."""
    return {(n, c.value): simulate(scenario(n), c) for n in (1, 2) for c in ControllerChoice}


@pytest.fixture()
def short_experiment_file(tmp_path: Path) -> Path:
    """Scenario 1 cut to 12 s of simulated time, as a user's own file."""
    text = (EXPERIMENTS / "scenario1.toml").read_text()
    text = text.replace("duration_s = 400.0", "duration_s = 12.0")
    path = tmp_path / "short.toml"
    path.write_text(text)
    return path

"""Shared fixtures: the paper's experiments, short variants, and cached full runs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from rvzcli.config.experiment import Experiment, load_experiment
from rvzcli.engine.loop import ControllerChoice, RunResult, simulate
from rvzcli.studies.runs import claim_directory, execute_run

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


@pytest.fixture(scope="session")
def written_run(tmp_path_factory: pytest.TempPathFactory):
    """`written_run(scenario, controller, duration_s)`: a run directory on disk (tlog, CSVs,
    experiment.toml), simulated once per session. Tests must not write into it."""
    cache: dict[tuple[int, str, float], Path] = {}

    def make(n: int, controller: str, duration_s: float) -> Path:
        key = (n, controller, duration_s)
        if key not in cache:
            root = tmp_path_factory.mktemp("runs")
            run_dir = claim_directory(root / f"scenario{n}-{controller}", force=False)
            execute_run(shortened(scenario(n), duration_s), ControllerChoice(controller), run_dir)
            cache[key] = run_dir
        return cache[key]

    return make


@pytest.fixture()
def short_experiment_file(tmp_path: Path) -> Path:
    """Scenario 1 cut to 12 s of simulated time, as a user's own file."""
    text = (EXPERIMENTS / "scenario1.toml").read_text()
    text = text.replace("duration_s = 400.0", "duration_s = 12.0")
    path = tmp_path / "short.toml"
    path.write_text(text)
    return path

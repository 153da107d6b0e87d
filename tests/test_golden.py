"""Regression guards, not correctness checks: the paper's four runs as `rvz compare` wrote them.

`tests/golden/compare.csv` is compare.csv of `rvz compare --scenario all` (every row, every digit) and
`tests/golden/sha256.txt` the SHA-256 of each run's run.tlog, metrics.csv and timeseries.csv. Any change
to the numerics, the link or the file formats breaks these, on purpose: a change that is meant must
regenerate them (`rvz compare --scenario all --out DIR`, then copy DIR/compare.csv here and
`cd DIR && sha256sum */run.tlog */metrics.csv */timeseries.csv > tests/golden/sha256.txt`) and say why.

That the values are right is checked elsewhere, against references independent of the simulation:
- tests/test_linear_model.py: the simulated errors follow the closed-loop linear model of eq. (22), and the
  obstacle-free efforts match its Lyapunov integrals;
- tests/test_models.py: the plants and autopilots against their exact models (single integrator, commanded
  acceleration);
- tests/test_design.py: K_jc against the Riccati equation and a brute-force LQR cost comparison;
- tests/test_scenarios.py: landing, clearances and rendezvous point of the four runs from their physics.
"""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rvzcli.cli import app

GOLDEN = Path(__file__).resolve().parent / "golden"


@pytest.fixture(scope="module")
def compare_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`rvz compare --scenario all` once for this module (about 2 s)."""
    out = tmp_path_factory.mktemp("golden") / "cmp"
    result = CliRunner().invoke(app, ["compare", "--scenario", "all", "--out", str(out), "-q"],
                                catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return out


def expected_hashes() -> list[tuple[str, str]]:
    """(relative path, SHA-256) from tests/golden/sha256.txt (sha256sum's format)."""
    lines = (GOLDEN / "sha256.txt").read_text().splitlines()
    return [(name, digest) for digest, name in (line.split() for line in lines if line.strip())]


def test_compare_csv_is_the_golden_one_row_by_row(compare_dir: Path):
    with (GOLDEN / "compare.csv").open() as f:
        golden = list(csv.reader(f))
    with (compare_dir / "compare.csv").open() as f:
        actual = list(csv.reader(f))
    assert actual[0] == golden[0]
    assert len(actual) == len(golden) == 33  # a header and 4 runs x 8 metrics
    for want, got in zip(golden[1:], actual[1:], strict=True):
        assert got == want, f"compare.csv row {want[:3]} changed"
    # and so the bytes (line endings, quoting)
    assert (compare_dir / "compare.csv").read_bytes() == (GOLDEN / "compare.csv").read_bytes()


@pytest.mark.parametrize(("name", "digest"), expected_hashes(), ids=[n for n, _ in expected_hashes()])
def test_run_files_have_their_golden_sha256(compare_dir: Path, name: str, digest: str):
    assert hashlib.sha256((compare_dir / name).read_bytes()).hexdigest() == digest

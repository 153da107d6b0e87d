"""`rvz bench`: it prints each figure against its target (figures, never timed assertions)."""

from __future__ import annotations

import re

from typer.testing import CliRunner

from conftest import scenario, shortened
from rvzcli.cli import app
from rvzcli.engine.loop import ControllerChoice
from rvzcli.studies.bench import Engine, profile_breakdown, sweep_cases

runner = CliRunner()


def test_bench_help_explains_every_option():
    result = runner.invoke(app, ["bench", "--help"], catch_exceptions=False)
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    for option in ("--engine", "--repeats", "--sweep-runs", "--profile"):
        assert option in text


def test_bench_prints_every_figure_against_its_target():
    result = runner.invoke(app, ["bench", "--repeats", "1", "--sweep-runs", "4"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    out = result.output
    assert re.search(r"with link \+ tlog: +[\d.]+ s += +\d+x real time \(target >= 300x: (met|NOT met)\)", out)
    assert re.search(r"with link, no tlog: +[\d.]+ s += +\d+x real time \(target >= 1000x: (met|NOT met)\)", out)
    assert re.search(r"sweep: 4 metrics-only runs .* runs/s; 1000 runs in [\d.]+ s \(target < 60 s: (met|NOT met)\)",
                     out)
    assert "159.88 s simulated" in out  # scenario 1 consensus lands there
    assert "where the time goes" in out and "inside the compiled kernel" in out


def test_sweep_cases_vary_the_experiment_and_are_reproducible():
    base = scenario(1)
    cases = sweep_cases(base, 6)
    assert [c for _, c in cases] == [ControllerChoice.CONSENSUS, ControllerChoice.JOINT] * 3
    assert len({exp.uav.position_m for exp, _ in cases}) == 6
    assert all(abs(exp.uav.position_m[0] - base.uav.position_m[0]) <= 0.5 for exp, _ in cases)
    assert sweep_cases(base, 6) == cases


def test_the_plain_loops_profile_names_where_the_time_goes():
    shares, top = profile_breakdown(shortened(scenario(1), 2.0), ControllerChoice.CONSENSUS, Engine.PLAIN)
    assert abs(sum(shares.values()) - 1.0) < 1e-9
    for category in ("plant + autopilots", "MAVLink encode/decode", "controllers", "logging (tlog)"):
        assert shares.get(category, 0.0) > 0.0, category
    assert shares["plant + autopilots"] > shares["controllers"]
    assert len(top) == 12


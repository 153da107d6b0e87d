"""`rvz bench`: it prints each figure against its target (figures, never timed assertions)."""

from __future__ import annotations

import re

from typer.testing import CliRunner

from conftest import scenario, shortened
from rvzcli.cli import app
from rvzcli.control.choice import ControllerChoice
from rvzcli.studies.bench import FleetTiming, linearity, phase_split, sweep_cases

runner = CliRunner()


def test_bench_help_explains_every_option():
    result = runner.invoke(app, ["bench", "--help"], catch_exceptions=False)
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    for option in ("--engine", "--repeats", "--sweep-runs", "--profile", "--fleets", "--processes"):
        assert option in text


def test_bench_prints_every_figure_against_its_target():
    result = runner.invoke(app, ["bench", "--repeats", "1", "--sweep-runs", "4", "--fleets", "1,2,3",
                                 "--no-processes"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    out = result.output
    assert re.search(r"with link \+ tlog: +[\d.]+ s += +\d+x real time \(target >= 4000x: (met|NOT met)\)", out)
    assert re.search(r"sweep: 4 metrics-only runs .* runs/s; 1000 runs in [\d.]+ s \(target <= 15 s: (met|NOT met)\)",
                     out)
    assert "159.88 s simulated" in out  # scenario 1 consensus lands there
    assert re.search(r"plain-Python plug-in .* \d+x real time \(target >= 200x: (met|NOT met)\)", out)
    for pairs in (1, 2, 3):
        assert re.search(rf"^ +{pairs} +[\d.]+ +[\d.]+ +\d+x +\d+", out, re.MULTILINE)
    assert "line through all but the largest" in out and "inside the compiled tick" in out


def test_bench_refuses_bad_fleet_sizes_in_one_line():
    result = runner.invoke(app, ["bench", "--fleets", "1,x"])
    assert result.exit_code == 2 and "--fleets" in result.output and "Traceback" not in result.output
    result = runner.invoke(app, ["bench", "--fleets", "300"])
    assert result.exit_code == 2 and "between 1 and 127" in result.output


def test_sweep_cases_vary_the_experiment_and_are_reproducible():
    base = scenario(1)
    cases = sweep_cases(base, 6)
    assert [c for _, c in cases] == [ControllerChoice.CONSENSUS, ControllerChoice.JOINT] * 3
    assert len({exp.uav.position_m for exp, _ in cases}) == 6
    assert all(abs(exp.uav.position_m[0] - base.uav.position_m[0]) <= 0.5 for exp, _ in cases)
    assert sweep_cases(base, 6) == cases


def test_linearity_reads_a_straight_line_as_linear_and_a_parabola_as_not():
    line = [FleetTiming(n, 0.002 * n * 10, 10.0, 0) for n in (1, 2, 5, 10)]
    assert linearity(line)[2] == 1.0 or abs(linearity(line)[2] - 1.0) < 1e-9
    parabola = [FleetTiming(n, 0.001 * n * n * 10, 10.0, 0) for n in (1, 2, 5, 10)]
    assert linearity(parabola)[2] > 1.3


def test_the_engine_phases_account_for_a_run():
    parts = phase_split(shortened(scenario(1), 10.0), "consensus")
    assert set(parts) == {"vehicles' telemetry", "controllers", "plants, metrics, termination"}
    assert all(seconds > 0.0 for seconds in parts.values())

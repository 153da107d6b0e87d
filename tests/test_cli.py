"""The command line through typer's CliRunner: outputs, files, refusals, exit codes."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rvzcli.cli import app

runner = CliRunner()


def invoke(*args: str):
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert "Traceback" not in result.output
    return result


@pytest.mark.parametrize("command", [[], ["simulate"], ["compare"], ["inspect"], ["plot"], ["replay"]])
def test_help_explains_every_option(command):
    result = invoke(*command, "--help")
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    for option in {"simulate": ["--controller", "--obstacles", "--out", "--force", "--quiet"],
                   "compare": ["--scenario", "--out", "--force", "--quiet", "--plots"],
                   "inspect": ["--json"], "plot": ["--out", "--format", "png|svg|pdf"],
                   "replay": ["--to", "udpout:127.0.0.1:14550", "--speed", "0 = as fast as possible"]}.get(
                       command[0] if command else "", ["simulate", "compare", "inspect", "plot", "replay"]):
        assert option in text


def test_simulate_writes_a_complete_run_directory(tmp_path: Path, short_experiment_file: Path):
    out = tmp_path / "run"
    result = invoke("simulate", str(short_experiment_file), "--controller", "joint", "--out", str(out), "-q")
    assert result.exit_code == 0
    assert "joint controller" in result.output and str(out) in " ".join(result.output.split())
    assert sorted(p.name for p in out.iterdir()) == [".rvz-run", "experiment.toml", "metrics.csv", "run.tlog",
                                                      "timeseries.csv"]
    with (out / "metrics.csv").open() as f:
        metrics = {row["metric"]: row["value"] for row in csv.DictReader(f)}
    assert metrics["controller"] == "joint"
    assert metrics["termination"] == "time_limit"  # 12 s is far too short to land
    assert float(metrics["end_time_s"]) == pytest.approx(12.0)


def test_simulate_refuses_to_overwrite_without_force(tmp_path: Path, short_experiment_file: Path):
    out = tmp_path / "run"
    assert invoke("simulate", str(short_experiment_file), "--out", str(out), "-q").exit_code == 0
    first = (out / "run.tlog").stat().st_mtime_ns
    again = invoke("simulate", str(short_experiment_file), "--out", str(out), "-q")
    assert again.exit_code == 2
    assert "already holds a run" in again.output and "--force" in again.output
    assert (out / "run.tlog").stat().st_mtime_ns == first
    forced = invoke("simulate", str(short_experiment_file), "--out", str(out), "--force", "-q")
    assert forced.exit_code == 0


def test_default_run_directories_never_collide(tmp_path: Path, short_experiment_file: Path,
                                               monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        assert invoke("simulate", str(short_experiment_file), "-q").exit_code == 0
    names = sorted(p.name for p in (tmp_path / "telemetry_logs").iterdir())
    assert names == ["scenario1-consensus", "scenario1-consensus-2"]


def test_unknown_controller_and_obstacle_count_are_usage_errors():
    bad = runner.invoke(app, ["simulate", "--controller", "pid"])
    assert bad.exit_code == 2 and "pid" in bad.output and "Traceback" not in bad.output
    bad = runner.invoke(app, ["simulate", "--obstacles", "5"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    bad = runner.invoke(app, ["compare", "--scenario", "3"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output


def test_explicit_file_wins_over_obstacles(tmp_path: Path, short_experiment_file: Path):
    result = invoke("simulate", str(short_experiment_file), "--obstacles", "0", "--out",
                    str(tmp_path / "r"), "-q")
    assert result.exit_code == 0
    assert "--obstacles 0 ignored" in " ".join(result.output.split())
    assert "least clearance to obstacle 2" in result.output


def test_compare_prints_table_one_and_writes_compare_csv_and_plots(tmp_path: Path):
    out = tmp_path / "cmp"
    result = invoke("compare", "--scenario", "1", "--out", str(out), "-q", "--plots")
    assert result.exit_code == 0
    assert "TABLE I" in result.output and "TABLE II" not in result.output
    assert "159.72" in result.output and "159.88" in result.output
    with (out / "compare.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["scenario", "metric", "controller", "rvz", "paper", "rel_diff"]
    landing = {r["controller"]: r for r in rows if r["metric"] == "landing_time_s"}
    assert float(landing["joint"]["paper"]) == 159.72
    for r in landing.values():
        rel = (float(r["rvz"]) - float(r["paper"])) / float(r["paper"])
        assert float(r["rel_diff"]) == pytest.approx(rel)
    assert sorted(p.name for p in out.iterdir()) == [".rvz-run", "compare.csv", "plots", "scenario1-consensus",
                                                      "scenario1-joint"]
    # --plots: both controllers in the same figures, and each run's own figures
    figures = ["altitude", "distance", "effort", "relative_errors", "trajectories"]
    assert sorted(p.name for p in (out / "plots").iterdir()) == [f"scenario1-{f}.png" for f in figures]
    for run in ("scenario1-joint", "scenario1-consensus"):
        assert sorted(p.name for p in (out / run / "plots").iterdir()) == [f"{f}.png" for f in figures]
    assert all(p.stat().st_size > 10_000 for p in out.glob("**/*.png"))

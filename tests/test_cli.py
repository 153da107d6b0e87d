"""The command line through typer's CliRunner: outputs, files, refusals, exit codes."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rvzcli.cli import app
from rvzcli.studies.runs import read_metrics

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


@pytest.mark.parametrize("command", [[], ["tune"]])
def test_a_group_without_arguments_prints_its_help_and_no_error_line(command):
    result = invoke(*command)
    assert result.exit_code == 2  # click's code for "no arguments: here is the help"
    assert "Usage:" in result.output and "Commands" in result.output
    assert "error:" not in result.output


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


def test_an_unknown_controller_is_refused_with_the_plug_ins_named(tmp_path: Path):
    bad = runner.invoke(app, ["simulate", "--controller", "pid", "--out", str(tmp_path / "never")])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    (line,) = bad.output.splitlines()
    assert line == ("error: unknown controller 'pid': expected one of consensus, joint, leader_follower or a "
                    "path to a plug-in file (NAME.py)")
    assert not (tmp_path / "never").exists()  # refused before anything ran


@pytest.mark.parametrize(("args", "option", "value", "choices"), [
    (["simulate", "--obstacles", "5"], "--obstacles", "5", ["0", "2", "3"]),
    (["compare", "--scenario", "3"], "--scenario", "3", ["1", "2", "all"]),
])
def test_unknown_controller_obstacle_count_and_scenario_are_usage_errors(tmp_path: Path, args, option, value,
                                                                         choices):
    bad = runner.invoke(app, [*args, "--out", str(tmp_path / "never")])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    text = " ".join(bad.output.replace("│", " ").split())
    assert f"Invalid value for '{option}'" in text and f"'{value}' is not one of" in text
    assert all(f"'{c}'" in text for c in choices)
    assert not (tmp_path / "never").exists()  # refused before anything ran


def test_explicit_file_wins_over_obstacles(tmp_path: Path, short_experiment_file: Path):
    result = invoke("simulate", str(short_experiment_file), "--obstacles", "0", "--out",
                    str(tmp_path / "r"), "-q")
    assert result.exit_code == 0
    assert "--obstacles 0 ignored" in " ".join(result.output.split())
    assert "least clearance to obstacle 2" in result.output


# Table I of the paper, typed from its text (scenario 1): the reference the paper column must show.
PAPER_TABLE_I = {"joint": {"landing_time_s": 159.72, "effort_ugv": 0.9680, "effort_uav": 0.9797},
                 "consensus": {"landing_time_s": 159.88, "effort_ugv": 0.6138, "effort_uav": 1.0767}}
# compare.csv metric -> (the metrics.csv row of the run, the paper's column, the printed label, digits)
COMPARED = {"landing_time_s": ("landing_time_s", "landing_time_s", "Landing time", 2),
            "effort_ugv_total": ("effort_ugv_total", "effort_ugv", "UGV effort u+oa", 4),
            "effort_ugv_controller": ("effort_ugv_controller", "effort_ugv", "UGV, u only", 4),
            "effort_uav_total": ("effort_uav_total", "effort_uav", "UAV effort u+oa", 4),
            "effort_uav_controller": ("effort_uav_controller", "effort_uav", "UAV, u only", 4),
            "distance_ugv_m": ("distance_ugv_m", None, "UGV distance", 3),
            "distance_uav_m": ("distance_uav_m", None, "UAV distance", 3),
            "final_uav_to_rendezvous_m": ("final_uav_to_rendezvous_m", None, "UAV to p_r", 3)}


def printed_row(output: str, label: str) -> list[str]:
    """The cells after `label` on its line of the printed table ('*' of calibrated values dropped)."""
    (line,) = [ln for ln in output.splitlines() if ln.strip().startswith(label + " ")]
    return line.strip()[len(label):].replace("*", "").split()


def test_compare_prints_table_one_and_writes_compare_csv_and_plots(tmp_path: Path):
    out = tmp_path / "cmp"
    result = invoke("compare", "--scenario", "1", "--out", str(out), "-q", "--plots")
    assert result.exit_code == 0
    assert "TABLE I" in result.output and "TABLE II" not in result.output
    with (out / "compare.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["scenario", "metric", "controller", "rvz", "paper", "rel_diff"]
    assert sorted((r["metric"], r["controller"]) for r in rows) == sorted(
        (m, c) for m in COMPARED for c in ("joint", "consensus"))
    runs = {c: read_metrics(out / f"scenario1-{c}") for c in ("joint", "consensus")}
    for r in rows:
        metric_key, paper_key, _, _ = COMPARED[r["metric"]]
        own = float(runs[r["controller"]][metric_key])  # the run's own metrics.csv, written separately
        assert float(r["rvz"]) == pytest.approx(own, rel=1e-9, abs=0.006 if metric_key.endswith("_s") else 0)
        if paper_key is None:
            assert r["paper"] == r["rel_diff"] == ""
            continue
        paper = PAPER_TABLE_I[r["controller"]][paper_key]
        assert float(r["paper"]) == paper, (r["metric"], r["controller"])
        assert float(r["rel_diff"]) == pytest.approx((own - paper) / paper, abs=4e-5)
    # the printed table shows, per controller, the paper's value, rvz's and the difference in percent
    for metric, (metric_key, paper_key, label, digits) in COMPARED.items():
        cells = printed_row(result.output, label)
        expected: list[str] = []
        for c in ("joint", "consensus"):
            own = float(runs[c][metric_key])
            if paper_key is None:
                expected.append(f"{own:.{digits}f}")
                continue
            paper = PAPER_TABLE_I[c][paper_key]
            expected += [f"{paper:.{digits}f}", f"{own:.{digits}f}", f"{(own - paper) / paper:+.1%}"]
        assert cells == expected, metric
    assert sorted(p.name for p in out.iterdir()) == [".rvz-run", "compare.csv", "plots", "scenario1-consensus",
                                                      "scenario1-joint"]
    # --plots: both controllers in the same figures, and each run's own figures
    figures = ["altitude", "distance", "effort", "relative_errors", "trajectories"]
    assert sorted(p.name for p in (out / "plots").iterdir()) == [f"scenario1-{f}.png" for f in figures]
    for run in ("scenario1-joint", "scenario1-consensus"):
        assert sorted(p.name for p in (out / run / "plots").iterdir()) == [f"{f}.png" for f in figures]
    assert all(p.stat().st_size > 10_000 for p in out.glob("**/*.png"))

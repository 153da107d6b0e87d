"""Sweeps: --set values, overrides through the file's validation, identical rows serially, in
parallel and on Dask, interruption and resume, and the command line."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import EXPERIMENTS
from rvzcli.cli import app
from rvzcli.config.experiment import ExperimentError, apply_overrides, load_raw, parse_experiment_data
from rvzcli.engine.loop import ControllerChoice, simulate
from rvzcli.studies.runs import INCOMPLETE, MARKER, read_metrics
from rvzcli.studies.sweep import (
    PLAN_FILE,
    TABLE_FILE,
    Sweep,
    SweepError,
    build_plan,
    dask_backend,
    grid_points,
    metric_names,
    parse_set,
    process_backend,
    read_table,
    sample_points,
    serial_backend,
)

runner = CliRunner()
BASE_RAW = load_raw((EXPERIMENTS / "scenario1.toml").read_text(), "scenario1.toml")


# ------------------------------------------------------------------------------------ --set values


def test_ranges_and_lists():
    assert parse_set("consensus.k4=0.1:0.4:4").grid_values() == pytest.approx((0.1, 0.2, 0.3, 0.4))
    assert parse_set("link.rate_hz=10:50:5").grid_values() == (10, 20, 30, 40, 50)
    assert all(isinstance(v, int) for v in parse_set("link.rate_hz=10:50:5").grid_values())
    assert parse_set("descent.trigger_distance_m=0.2,0.5").grid_values() == (0.2, 0.5)
    assert parse_set("avoidance.clearance=paper,radius").grid_values() == ("paper", "radius")
    assert parse_set("uav.position_m=[5,4,5],[5,4,3]").grid_values() == ([5, 4, 5], [5, 4, 3])
    assert parse_set("consensus.k4=-0.5:-0.1:1").grid_values() == (-0.5,)


@pytest.mark.parametrize(("option", "message"), [
    ("consensus.k4", "write KEY=VALUES"), ("=1,2", "write KEY=VALUES"), ("consensus.k4=", "write KEY=VALUES"),
    ("consensus.k4=1,,2", "empty value"), ("consensus.k4=0.1:0.4:0", "at least 1"),
])
def test_bad_set_options(option: str, message: str):
    with pytest.raises(SweepError, match=message):
        parse_set(option)


def test_a_grid_needs_counts_and_distinct_keys():
    with pytest.raises(SweepError, match="needs a count"):
        grid_points([parse_set("consensus.k4=0.1:0.4")])
    with pytest.raises(SweepError, match="more than once"):
        grid_points([parse_set("consensus.k4=0.1,0.2"), parse_set("consensus.k4=0.3")])


def test_grid_is_every_combination_first_key_slowest():
    points = grid_points([parse_set("consensus.k4=0.1,0.2"), parse_set("descent.kp=1,2,3")])
    assert points == [{"consensus.k4": a, "descent.kp": b} for a in (0.1, 0.2) for b in (1, 2, 3)]


def test_samples_are_seeded_and_within_their_ranges():
    specs = [parse_set("consensus.k4=0.1:0.4"), parse_set("avoidance.clearance=paper,radius"),
             parse_set("descent.kp=0:1:3")]
    points = sample_points(specs, 200, seed=7)
    assert points == sample_points(specs, 200, seed=7)
    assert points != sample_points(specs, 200, seed=8)
    k4 = np.array([p["consensus.k4"] for p in points])
    assert 0.1 <= k4.min() and k4.max() <= 0.4 and k4.std() > 0.05  # spread over the range
    assert {p["avoidance.clearance"] for p in points} == {"paper", "radius"}
    assert {p["descent.kp"] for p in points} == {0.0, 0.5, 1.0}


# -------------------------------------------------------------------------------------- overrides


def test_overrides_reach_sections_obstacles_and_vector_entries():
    raw = apply_overrides(BASE_RAW, {"consensus.k4": 0.3, "obstacles.2.position_m.z": 4.0,
                                     "uav.position_m": [4.0, 4.0, 6.0], "ugv.position_m.y": 1.5})
    exp = parse_experiment_data(raw)
    assert exp.consensus.k4 == 0.3
    assert exp.obstacles[1].position_m == (3.5, 3.0, 4.0)
    assert exp.uav.position_m == (4.0, 4.0, 6.0)
    assert exp.ugv.position_m == (0.0, 1.5)
    assert BASE_RAW["consensus"]["k4"] == 0.2  # the base data is not touched


@pytest.mark.parametrize(("key", "message"), [
    ("k4", "a key is section.key"), ("control.k4", "no section [control]"),
    ("obstacles.3.radius_m", "numbered 1 to 2"), ("obstacles.x.radius_m", "numbered 1 to 2"),
    ("consensus.k4.x", "not a vector"), ("ugv.position_m.z", "not a vector with a z component"),
    ("uav.position_m.w", "component x, y or z"),
])
def test_override_paths_that_do_not_exist(key: str, message: str):
    with pytest.raises(ExperimentError) as error:
        apply_overrides(BASE_RAW, {key: 1.0}, "exp.toml")
    assert message in str(error.value) and key in str(error.value)


@pytest.mark.parametrize(("overrides", "message"), [
    ({"consensus.k4": -0.1}, "[consensus] k4: must be > 0"),
    ({"consensus.k6": 0.1}, "[consensus] k6: unknown key"),
    ({"avoidance.clearance": "sideways"}, "[avoidance] clearance: must be one of"),
    ({"obstacles.1.position_m": [0.0, 1.0, 0.0]}, "[obstacles 1] position_m: the obstacle already contains"),
    ({"uav.position_m.z": -1.0}, "must start above the ground"),
    ({"link.rate_hz": 33.0}, "whole multiple"),
])
def test_overrides_go_through_the_files_validation(tmp_path: Path, overrides, message):
    plan = build_plan(EXPERIMENTS / "scenario1.toml", [overrides], [ControllerChoice.CONSENSUS])
    with pytest.raises(ExperimentError) as error:
        plan.experiment(plan.runs[0])
    text = str(error.value)
    assert message in text and "\n" not in text
    assert next(iter(overrides)) in text  # the source names the override


# -------------------------------------------------------------------------- running: same rows


def small_plan(path: Path, keep_tlogs: bool = False):
    """Two points x two controllers, 12 s each (the short fixture file)."""
    return build_plan(path, grid_points([parse_set("consensus.k4=0.15,0.3")]),
                      [ControllerChoice.CONSENSUS, ControllerChoice.JOINT], keep_tlogs)


@pytest.fixture(scope="module")
def short_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    text = (EXPERIMENTS / "scenario1.toml").read_text().replace("duration_s = 400.0", "duration_s = 12.0")
    path = tmp_path_factory.mktemp("sweep") / "short.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def serial_sweep(short_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("serial") / "sweep"
    status = Sweep.start(small_plan(short_file), directory).run(serial_backend)
    assert status.complete and status.finished == 4
    return directory


def test_rows_hold_the_parameters_and_every_metric(serial_sweep: Path, short_file: Path):
    rows = read_table(serial_sweep / TABLE_FILE)
    assert [(r["run"], r["controller"], r["consensus.k4"]) for r in rows] == [
        ("0", "consensus", "0.15"), ("1", "joint", "0.15"), ("2", "consensus", "0.3"), ("3", "joint", "0.3")]
    assert list(rows[0])[3:] == metric_names(2)
    # a row is the run's RunMetrics, to the last digit
    plan = small_plan(short_file)
    direct = simulate(plan.experiment(plan.runs[2]), ControllerChoice.CONSENSUS).metrics
    for metric in direct.rows():
        assert rows[2][metric.name] == (repr(metric.value) if isinstance(metric.value, float) else metric.value)
    # K4 acts on the consensus run only: the joint rows are equal, the consensus ones are not
    assert rows[1]["effort_uav_total"] == rows[3]["effort_uav_total"]
    assert rows[0]["effort_uav_total"] != rows[2]["effort_uav_total"]
    assert not (serial_sweep / INCOMPLETE).exists()


def test_parallel_gives_the_same_table(serial_sweep: Path, short_file: Path, tmp_path: Path):
    status = Sweep.start(small_plan(short_file), tmp_path / "p").run(process_backend(2))
    assert status.complete
    assert (tmp_path / "p" / TABLE_FILE).read_bytes() == (serial_sweep / TABLE_FILE).read_bytes()


def test_a_dask_cluster_gives_the_same_table(serial_sweep: Path, short_file: Path, tmp_path: Path):
    from dask.distributed import LocalCluster  # in the test extra: never skipped

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        status = Sweep.start(small_plan(short_file), tmp_path / "d").run(dask_backend(cluster.scheduler_address))
    assert status.complete
    assert (tmp_path / "d" / TABLE_FILE).read_bytes() == (serial_sweep / TABLE_FILE).read_bytes()


def test_kept_tlogs_are_whole_run_directories(short_file: Path, tmp_path: Path):
    plan = build_plan(short_file, [{"consensus.k4": 0.3}], [ControllerChoice.CONSENSUS], keep_tlogs=True)
    Sweep.start(plan, tmp_path / "k").run(serial_backend)
    run_dir = tmp_path / "k" / "runs" / "0000-consensus"
    assert (run_dir / "run.tlog").stat().st_size > 0
    row = read_table(tmp_path / "k" / TABLE_FILE)[0]
    assert read_metrics(run_dir)["effort_uav_total"] == row["effort_uav_total"]


# ------------------------------------------------------------------------- interruption, resume


class Interrupt:
    """on_row callback that presses Ctrl-C after `after` rows."""

    def __init__(self, after: int) -> None:
        self.after, self.rows = after, 0

    def __call__(self, _run: int) -> None:
        self.rows += 1
        if self.rows >= self.after:
            raise KeyboardInterrupt


@pytest.mark.parametrize("backend", ["serial", "parallel"])
def test_an_interrupted_sweep_keeps_its_rows_and_resumes(serial_sweep: Path, short_file: Path,
                                                           tmp_path: Path, backend: str):
    directory = tmp_path / "s"
    sweep = Sweep.start(small_plan(short_file), directory)
    chosen = serial_backend if backend == "serial" else process_backend(2)
    with pytest.raises(KeyboardInterrupt):
        sweep.run(chosen, Interrupt(after=1))
    kept = read_table(directory / TABLE_FILE)
    assert 1 <= len(kept) < 4
    assert (directory / INCOMPLETE).exists()
    reopened = Sweep.open(directory)
    assert reopened.status().finished == len(kept)
    assert len(reopened.pending()) == 4 - len(kept)
    status = reopened.run(serial_backend)
    assert status.complete and not (directory / INCOMPLETE).exists()
    assert (directory / TABLE_FILE).read_bytes() == (serial_sweep / TABLE_FILE).read_bytes()


def test_a_row_cut_short_by_a_kill_is_redone(serial_sweep: Path, short_file: Path, tmp_path: Path):
    directory = tmp_path / "s"
    sweep = Sweep.start(small_plan(short_file), directory)
    with pytest.raises(KeyboardInterrupt):
        sweep.run(serial_backend, Interrupt(after=2))
    with (directory / TABLE_FILE).open("a") as f:
        f.write("2,consensus,0.3,time_li")  # the process died in the middle of writing run 2's row
    reopened = Sweep.open(directory)
    assert reopened.status().finished == 2
    reopened.run(serial_backend)
    assert (directory / TABLE_FILE).read_bytes() == (serial_sweep / TABLE_FILE).read_bytes()


def test_a_damaged_sweep_directory_is_refused(serial_sweep: Path, tmp_path: Path):
    with pytest.raises(SweepError, match="not a sweep directory"):
        Sweep.open(tmp_path)
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / PLAN_FILE).write_text((serial_sweep / PLAN_FILE).read_text())
    (damaged / TABLE_FILE).write_text("run,something,else\n")
    with pytest.raises(SweepError, match="not a directory rvz created"):
        Sweep.open(damaged)
    (damaged / MARKER).write_text((serial_sweep / MARKER).read_text())
    with pytest.raises(SweepError, match="columns are not this sweep's"):
        Sweep.open(damaged).status()
    (damaged / PLAN_FILE).write_text("{not json")
    with pytest.raises(SweepError, match="not a valid sweep plan"):
        Sweep.open(damaged)


# ---------------------------------------------------------------------------------- command line


def invoke(*args: str):
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert "Traceback" not in result.output
    return result


def test_sweep_command_writes_the_table(short_file: Path, tmp_path: Path, serial_sweep: Path):
    out = tmp_path / "cli"
    result = invoke("sweep", str(short_file), "--set", "consensus.k4=0.15,0.3", "-c", "consensus", "-c", "joint",
                    "--out", str(out), "--jobs", "1", "-q")
    assert result.exit_code == 0, result.output
    assert "4 runs" in result.output
    assert (out / TABLE_FILE).read_bytes() == (serial_sweep / TABLE_FILE).read_bytes()
    plan = json.loads((out / PLAN_FILE).read_text())
    assert [r["overrides"] for r in plan["runs"]] == [{"consensus.k4": v} for v in (0.15, 0.15, 0.3, 0.3)]


def test_sweep_command_samples(short_file: Path, tmp_path: Path):
    out = tmp_path / "sampled"
    result = invoke("sweep", str(short_file), "--set", "uav.position_m.z=3:6", "--sample", "2", "--seed", "3",
                    "--out", str(out), "-j", "2", "-q")
    assert result.exit_code == 0, result.output
    with (out / TABLE_FILE).open() as f:
        heights = [float(r["uav.position_m.z"]) for r in csv.DictReader(f)]
    assert len(heights) == 2 and all(3 <= h <= 6 for h in heights) and heights[0] != heights[1]


def test_sweep_command_resumes(short_file: Path, tmp_path: Path, serial_sweep: Path):
    directory = tmp_path / "r"
    with pytest.raises(KeyboardInterrupt):
        Sweep.start(small_plan(short_file), directory).run(serial_backend, Interrupt(after=1))
    result = invoke("sweep", "--resume", str(directory), "-j", "1", "-q")
    assert result.exit_code == 0, result.output
    assert (directory / TABLE_FILE).read_bytes() == (serial_sweep / TABLE_FILE).read_bytes()
    again = invoke("sweep", "--resume", str(directory), "-q")  # a finished sweep: nothing to do
    assert again.exit_code == 0 and "4 runs" in again.output


@pytest.mark.parametrize(("args", "message"), [
    (["--set", "consensus.k4=-0.1,0.2"], "consensus.k4=-0.1: [consensus] k4: must be > 0"),
    (["--set", "consensus.gain=1"], "[consensus] gain: unknown key"),
    (["--set", "obstacles.4.radius_m=1"], "obstacles.4.radius_m: obstacles are numbered 1 to 2"),
    (["--set", "consensus.k4"], "write KEY=VALUES"),
    ([], "at least one --set"),
    (["--set", "consensus.k4=0.1:0.2"], "needs a count"),
    (["--set", "consensus.k4=0.2", "--jobs", "0"], "--jobs must be at least 1"),
    (["--set", "consensus.k4=0.2", "--jobs", "2", "--cluster", "tcp://127.0.0.1:8786"], "exclude each other"),
    (["--set", "consensus.k4=0.2", "--keep-tlogs", "--cluster", "tcp://127.0.0.1:8786"], "local only"),
])
def test_sweep_command_errors_are_one_line(short_file: Path, tmp_path: Path, args: list[str], message: str):
    out = tmp_path / "never"
    result = invoke("sweep", str(short_file), *args, "--out", str(out), "-q")
    assert result.exit_code == 2
    assert message in " ".join(result.output.split())
    assert not out.exists()  # nothing half-made


def test_resume_refuses_a_new_plan(serial_sweep: Path):
    result = invoke("sweep", "--resume", str(serial_sweep), "--set", "consensus.k4=0.3", "-q")
    assert result.exit_code == 2 and "drop --set" in result.output
    result = invoke("sweep", "--resume", str(serial_sweep.parent / "nothing"), "-q")
    assert result.exit_code == 2 and "not a sweep directory" in result.output
    result = invoke("sweep", "-q")
    assert result.exit_code == 2 and "base experiment file" in result.output

"""`rvz plot`: the signals extracted from the tlog equal the run's own records, and the figures draw
exactly those signals (checked on the artists' data, not on pixels)."""

from __future__ import annotations

import csv
import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rvzcli.cli import app
from rvzcli.core.world import Clearance, Obstacle
from rvzcli.reporting.plot import (
    FIGURES,
    LoadedRun,
    PlotFormat,
    Scene,
    altitude_figure,
    distance_figure,
    effort_figure,
    load_run,
    relative_errors_figure,
    save_figure,
    trajectories_figure,
)
from rvzcli.studies.runs import read_metrics

runner = CliRunner()
DURATION_S = 70.0  # past the descent start (about 60 s) and both obstacle encounters


def read_timeseries(run_dir: Path) -> dict[str, np.ndarray]:
    with (run_dir / "timeseries.csv").open() as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}


@pytest.fixture(scope="module")
def loaded_runs(written_run) -> dict[str, LoadedRun]:
    """Both controllers on scenario 1, each tlog read once for the module."""
    return {c: load_run(written_run(1, c, DURATION_S)) for c in ("joint", "consensus")}


@pytest.fixture(params=["consensus", "joint"])
def loaded(request, loaded_runs) -> LoadedRun:
    return loaded_runs[request.param]


@pytest.fixture()
def run_dir(loaded) -> Path:
    return loaded.tlog.parent


def test_positions_and_errors_from_the_tlog_equal_the_timeseries(run_dir, loaded):
    s, ts = loaded.series, read_timeseries(run_dir)
    assert s.uav.time_s == pytest.approx(ts["time_s"], abs=1e-6)
    assert s.ugv.time_s == pytest.approx(ts["time_s"], abs=1e-6)
    # float32 on the wire, converted back to the paper frame by link.frames
    assert s.uav.position_m[:, 0] == pytest.approx(ts["uav_x_m"], abs=1e-5)
    assert s.uav.position_m[:, 1] == pytest.approx(ts["uav_y_m"], abs=1e-5)
    assert s.uav.position_m[:, 2] == pytest.approx(ts["uav_z_m"], abs=1e-5)
    assert s.ugv.position_m[:, 0] == pytest.approx(ts["ugv_x_m"], abs=1e-5)
    assert s.ugv.position_m[:, 1] == pytest.approx(ts["ugv_y_m"], abs=1e-5)
    assert s.ugv.position_m[:, 2] == pytest.approx(0.0, abs=1e-9)
    _t, ex, ey = s.relative_errors()
    assert ex == pytest.approx(ts["e_x_m"], abs=2e-5)
    assert ey == pytest.approx(ts["e_y_m"], abs=2e-5)


def test_setpoints_from_the_tlog_are_the_applied_commands(run_dir, loaded):
    s, ts = loaded.series, read_timeseries(run_dir)
    assert s.ugv_setpoints.kind == "velocity" and s.uav_setpoints.kind == "acceleration"
    for sp, who in ((s.ugv_setpoints, "ugv"), (s.uav_setpoints, "uav")):
        assert sp.time_s == pytest.approx(ts["time_s"], abs=1e-6)
        assert sp.vector[:, 0] == pytest.approx(ts[f"{who}_u_x"] + ts[f"{who}_oa_x"], abs=1e-6)
        assert sp.vector[:, 1] == pytest.approx(ts[f"{who}_u_y"] + ts[f"{who}_oa_y"], abs=1e-6)


def test_effort_distance_and_descent_from_the_tlog_match_the_runs_metrics(run_dir, loaded):
    s, m = loaded.series, read_metrics(run_dir)
    end = float(m["end_time_s"])
    for sp, who in ((s.ugv_setpoints, "ugv"), (s.uav_setpoints, "uav")):
        power, total = sp.effort()
        # the run integrates the last setpoint on to its end, between the last tick and end_time_s
        assert total[-1] + power[-1] * (end - sp.time_s[-1]) == pytest.approx(float(m[f"effort_{who}_total"]),
                                                                               rel=1e-6)
        assert np.all(np.diff(total) >= 0.0)
    for track, who in ((s.ugv, "ugv"), (s.uav, "uav")):
        length, run = track.path_length_m(), float(m[f"distance_{who}_m"])
        # the last report is one tick before the run's end: carry on at the last step's speed
        tail = (length[-1] - length[-2]) / (track.time_s[-1] - track.time_s[-2]) * (end - track.time_s[-1])
        # chords between 50 Hz reports are never longer than the run's chords at the 200 Hz plant step
        assert length[-1] <= run + 1e-5
        assert length[-1] + tail == pytest.approx(run, rel=1e-4)
    assert s.descent_start_s == pytest.approx(float(m["descent_start_s"]), abs=1e-6)
    assert s.controller == m["controller"]


def test_figures_draw_exactly_the_extracted_series(loaded):
    s = loaded.series
    fig = distance_figure([loaded])
    uav_line, ugv_line = fig.axes[0].lines[0], fig.axes[1].lines[0]
    assert np.array_equal(uav_line.get_xdata(), s.uav.time_s)
    assert np.array_equal(uav_line.get_ydata(), s.uav.path_length_m())
    assert np.array_equal(ugv_line.get_ydata(), s.ugv.path_length_m())
    assert fig.axes[0].get_ylabel() == "UAV distance travelled [m]" and fig.axes[1].get_xlabel() == "time [s]"

    fig = relative_errors_figure([loaded])
    t, ex, ey = s.relative_errors()
    assert np.array_equal(fig.axes[0].lines[0].get_ydata(), ex)
    assert np.array_equal(fig.axes[1].lines[0].get_ydata(), ey)
    assert np.array_equal(fig.axes[1].lines[0].get_xdata(), t)

    fig = altitude_figure([loaded])
    altitude, marker = fig.axes[0].lines[0], fig.axes[0].lines[1]
    assert np.array_equal(altitude.get_ydata(), s.uav.position_m[:, 2])
    assert list(marker.get_xdata()) == [s.descent_start_s, s.descent_start_s]
    assert f"descent start, t = {s.descent_start_s:.2f} s" in marker.get_label()

    fig = effort_figure([loaded])
    power, total = s.ugv_setpoints.effort()
    assert np.array_equal(fig.axes[0].lines[0].get_ydata(), power)  # UGV, instantaneous
    assert np.array_equal(fig.axes[1].lines[0].get_ydata(), total)  # UGV, cumulative
    assert fig.axes[1].get_ylabel() == "UGV ∫(u_x² + u_y²) dt [m²/s]"
    assert np.array_equal(fig.axes[3].lines[0].get_ydata(), s.uav_setpoints.effort()[1])
    assert fig.axes[3].get_ylabel() == "UAV ∫(u_x² + u_y²) dt [m²/s³]"

    fig = trajectories_figure([loaded])
    ax3, top = fig.axes
    x, y, z = ax3.lines[0].get_data_3d()
    assert np.array_equal(np.column_stack((x, y, z)), s.uav.position_m)
    assert np.array_equal(top.lines[0].get_xydata(), s.uav.position_m[:, :2])  # lines[1]: its start
    assert np.array_equal(top.lines[2].get_xydata(), s.ugv.position_m[:, :2])
    title = fig.get_suptitle()
    assert "scenario1" in title and s.controller in title


@pytest.mark.parametrize(("clearance", "zone"), [(Clearance.PAPER, 1.0 + 0.2**2), (Clearance.RADIUS, 1.0 + 0.2)])
def test_detection_zones_are_drawn_where_the_virtual_force_starts(loaded, clearance, zone):
    """The force acts while d < q; d = |p - p_o| - r^2 (eq. 11 as printed) or - r: so the zone's
    radius about the obstacle's centre is q + r^2 or q + r, and the legend says which."""
    scene = dataclasses.replace(loaded.scene, clearance=clearance)
    fig = trajectories_figure([dataclasses.replace(loaded, scene=scene)])
    top = fig.axes[1]
    dashed = [line for line in top.lines if line.get_linestyle() == "--"]
    assert len(dashed) == len(scene.obstacles) == 2
    for line, obstacle in zip(dashed, scene.obstacles, strict=True):
        xy = line.get_xydata()
        radii = np.hypot(xy[:, 0] - obstacle.position_m[0], xy[:, 1] - obstacle.position_m[1])
        assert radii == pytest.approx(zone, abs=1e-12)
    legend = [t.get_text() for t in top.get_legend().get_texts()]
    rule = "q + r²" if clearance is Clearance.PAPER else "q + r ("
    assert any(rule in text and "d < q = 1 m" in text for text in legend)


def test_zone_radius_follows_the_clearance_rule():
    obstacle = Obstacle((1.5, 1.6, 0.0), 0.2)
    paper = Scene("x", (obstacle,), 1.0, Clearance.PAPER, (0.0, 0.0, 0.0))
    assert paper.zone_radius_m(obstacle) == pytest.approx(1.04)
    assert dataclasses.replace(paper, clearance=Clearance.RADIUS).zone_radius_m(obstacle) == pytest.approx(1.2)


def test_comparison_figures_hold_both_controllers(loaded_runs):
    runs = [loaded_runs["joint"], loaded_runs["consensus"]]
    fig = distance_figure(runs)
    labels = [line.get_label() for line in fig.axes[1].lines]
    assert [label.split(":")[0] for label in labels] == ["joint", "consensus"]
    for line, run in zip(fig.axes[1].lines, runs, strict=True):
        assert np.array_equal(line.get_ydata(), run.series.ugv.path_length_m())
    fig = relative_errors_figure(runs)
    labelled = [line.get_label() for line in fig.axes[0].lines if not line.get_label().startswith("_")]
    assert labelled == ["joint", "consensus"]  # (the other line is the zero axis)
    assert fig.get_suptitle().endswith("joint controller vs consensus controllers")
    assert len(trajectories_figure(runs).axes) == 4  # 3-D and top view per controller


# ------------------------------------------------------------------------------------------- CLI


def plot(*args: str):
    result = runner.invoke(app, ["plot", *args], catch_exceptions=False)
    assert "Traceback" not in result.output
    return result


MAGIC = {PlotFormat.PNG: b"\x89PNG\r\n\x1a\n", PlotFormat.SVG: b"<?xml", PlotFormat.PDF: b"%PDF"}


def test_plot_command_writes_every_figure_in_the_format_asked(tmp_path, written_run):
    out = tmp_path / "figures"
    result = plot(str(written_run(1, "consensus", DURATION_S)), "--out", str(out), "--format", "svg")
    assert result.exit_code == 0, result.output
    files = sorted(p for p in out.iterdir() if p.name != ".rvz-run")  # rvz created the directory: marked
    assert (out / ".rvz-run").is_file()
    assert [p.name for p in files] == sorted(f"{name}.svg" for name in FIGURES)
    for path in files:
        data = path.read_bytes()
        assert data.startswith(MAGIC[PlotFormat.SVG]) and len(data) > 10_000
    assert all(str(p) in " ".join(result.output.split()) for p in files)


@pytest.mark.parametrize("fmt", list(PlotFormat))
def test_figures_save_as_non_empty_images_and_nothing_half_written(tmp_path, loaded_runs, fmt):
    path = save_figure(altitude_figure([loaded_runs["joint"]]), tmp_path / f"altitude.{fmt.value}", fmt)
    data = path.read_bytes()
    assert data.startswith(MAGIC[fmt]) and len(data) > 5_000
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # the .part file was renamed


def test_plot_of_a_bare_tlog_draws_without_obstacles_and_says_so(tmp_path, written_run):
    tlog = tmp_path / "elsewhere.tlog"
    shutil.copy(written_run(1, "consensus", DURATION_S) / "run.tlog", tlog)
    result = plot(str(tlog))
    assert result.exit_code == 0
    assert "no experiment.toml beside the tlog" in " ".join(result.output.split())
    written = sorted(p for p in (tmp_path / "plots").iterdir() if p.name != ".rvz-run")
    assert [p.name for p in written] == sorted(f"{n}.png" for n in FIGURES)
    assert all(p.read_bytes().startswith(MAGIC[PlotFormat.PNG]) and p.stat().st_size > 10_000 for p in written)


def test_plot_refuses_a_log_without_a_ground_vehicle_in_one_line(tmp_path, written_run):
    """Keep only the UAV's and its controller's records: no rendezvous left to draw."""
    source = (written_run(1, "consensus", DURATION_S) / "run.tlog").read_bytes()
    kept, offset = bytearray(), 0
    while offset < len(source):
        length = 8 + 12 + source[offset + 9]
        if source[offset + 8 + 5] != 2:  # the packet's system id byte
            kept += source[offset:offset + length]
        offset += length
    path = tmp_path / "uav-only.tlog"
    path.write_bytes(bytes(kept))
    result = plot(str(path))
    assert result.exit_code == 2
    assert len(result.output.strip().splitlines()) == 1
    assert "no ground vehicle in the log" in result.output


def test_plot_of_a_broken_file_is_one_line(tmp_path):
    path = tmp_path / "empty.tlog"
    path.write_bytes(b"")
    result = plot(str(path))
    assert result.exit_code == 2 and "the file is empty" in result.output
    result = plot(str(tmp_path / "nothing-here"))
    assert result.exit_code == 2 and "no such file" in result.output

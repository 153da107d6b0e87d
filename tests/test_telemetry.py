"""The tlog is a complete, standard record of the link: read back with pymavlink's own tools."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import scenario, shortened
from rvzcli.control import registry
from rvzcli.control.base import Known
from rvzcli.core import frames
from rvzcli.engine.loop import ControllerChoice, EngineRun
from rvzcli.studies.runs import claim_directory, execute_run

MAV_TYPE_QUADROTOR, MAV_TYPE_GROUND_ROVER, MAV_TYPE_ONBOARD_CONTROLLER = 2, 10, 18


@pytest.fixture(scope="module")
def consensus_run(tmp_path_factory):
    run_dir = claim_directory(tmp_path_factory.mktemp("run") / "consensus", force=False)
    exp = shortened(scenario(1), 30.0)
    result = execute_run(exp, ControllerChoice.CONSENSUS, run_dir)
    return exp, result, run_dir


def read_tlog(path: Path) -> list:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="common")
    messages = []
    while (msg := log.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            messages.append(msg)
    return messages


def read_timeseries(run_dir: Path) -> dict[str, np.ndarray]:
    with (run_dir / "timeseries.csv").open() as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}


def test_tlog_positions_equal_the_timeseries_in_the_ned_frame(consensus_run):
    exp, _, run_dir = consensus_run
    series = read_timeseries(run_dir)
    messages = read_tlog(run_dir / "run.tlog")
    for sysid, prefix in ((exp.uav.system_id, "uav"), (exp.ugv.system_id, "ugv")):
        positions = [m for m in messages if m.get_type() == "LOCAL_POSITION_NED"
                     and m.get_srcSystem() == sysid]
        assert len(positions) == len(series["time_s"])
        t = np.array([m.time_boot_ms / 1000.0 for m in positions])
        assert t == pytest.approx(series["time_s"], abs=1e-9)
        north = np.array([m.x for m in positions])
        east = np.array([m.y for m in positions])
        down = np.array([m.z for m in positions])
        # float32 on the wire: agree to its precision; ENU -> NED is N = y, E = x, D = -z
        assert north == pytest.approx(series[f"{prefix}_y_m"], abs=1e-5)
        assert east == pytest.approx(series[f"{prefix}_x_m"], abs=1e-5)
        expected_down = -series["uav_z_m"] if prefix == "uav" else np.zeros_like(north)
        assert down == pytest.approx(expected_down, abs=1e-5)


def test_tlog_timestamps_are_simulated_time_from_the_epoch(consensus_run):
    exp, _, run_dir = consensus_run
    messages = read_tlog(run_dir / "run.tlog")
    stamps = np.array([m._timestamp for m in messages])
    assert stamps[0] == pytest.approx(exp.sim.epoch_unix_s, abs=1e-6)
    assert np.all(np.diff(stamps) >= 0)
    assert stamps[-1] - stamps[0] == pytest.approx(30.0 - exp.link.tick_s, abs=1e-3)


def test_tlog_has_each_system_with_its_type_and_messages(consensus_run):
    exp, result, run_dir = consensus_run
    messages = read_tlog(run_dir / "run.tlog")
    assert len(messages) == result.packets
    heartbeats = {m.get_srcSystem(): m.type for m in messages if m.get_type() == "HEARTBEAT"}
    assert heartbeats == {
        exp.uav.system_id: MAV_TYPE_QUADROTOR,
        exp.ugv.system_id: MAV_TYPE_GROUND_ROVER,
        exp.link.uav_controller_id: MAV_TYPE_ONBOARD_CONTROLLER,
        exp.link.ugv_controller_id: MAV_TYPE_ONBOARD_CONTROLLER,
    }
    n_heartbeats = sum(1 for m in messages if m.get_type() == "HEARTBEAT"
                       and m.get_srcSystem() == exp.uav.system_id)
    assert n_heartbeats == 30  # 1 Hz for 30 s
    setpoints = [m for m in messages if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    by_source = {(m.get_srcSystem(), m.target_system, m.type_mask) for m in setpoints}
    assert by_source == {(exp.link.uav_controller_id, exp.uav.system_id, 3135),
                         (exp.link.ugv_controller_id, exp.ugv.system_id, 3527)}
    assert all(m.coordinate_frame == 1 for m in setpoints)
    assert {m.get_type() for m in messages if m.get_srcSystem() == exp.uav.system_id} == {
        "HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT"}


def test_setpoints_in_the_tlog_are_the_logged_commands(consensus_run):
    exp, _, run_dir = consensus_run
    series = read_timeseries(run_dir)
    messages = read_tlog(run_dir / "run.tlog")
    ugv_sp = [m for m in messages if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
              and m.target_system == exp.ugv.system_id]
    n = len(series["time_s"])
    north = np.array([m.vx for m in ugv_sp[:n]])
    east = np.array([m.vy for m in ugv_sp[:n]])
    # one setpoint per tick, computed from that tick's telemetry; NED north/east = ENU y/x
    assert len(ugv_sp) == n
    assert east == pytest.approx(series["ugv_u_x"] + series["ugv_oa_x"], abs=1e-6)
    assert north == pytest.approx(series["ugv_u_y"] + series["ugv_oa_y"], abs=1e-6)
    uav_sp = [m for m in messages if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
              and m.target_system == exp.uav.system_id]
    down = np.array([m.afz for m in uav_sp])
    assert down == pytest.approx(-(series["uav_u_z"] + series["uav_oa_z"]), abs=1e-6)


def mavlogdump(*args: str) -> list[str]:
    """Run pymavlink's mavlogdump.py (installed with it in this environment); its output lines."""
    script = Path(sys.executable).with_name("mavlogdump.py")
    command = [sys.executable, str(script)] if script.exists() else [shutil.which("mavlogdump.py")]
    assert command[-1] is not None, "mavlogdump.py (installed with pymavlink) not found"
    out = subprocess.run([*command, *args], capture_output=True, text=True, check=True, timeout=120)
    return [line for line in out.stdout.splitlines() if line]


def expected_ned(series: dict[str, np.ndarray], prefix: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The timeseries' true positions in MAVLink's frame: N = y, E = x, D = -z (UGV at z = 0)."""
    east, north = series[f"{prefix}_x_m"], series[f"{prefix}_y_m"]
    down = -series["uav_z_m"] if prefix == "uav" else np.zeros_like(east)
    return north, east, down


def assert_positions_agree(series, prefix, north, east, down, time_s) -> None:
    n, e, d = expected_ned(series, prefix)
    assert len(north) == len(series["time_s"])
    assert np.asarray(time_s) == pytest.approx(series["time_s"], abs=1e-6)
    # float32 on the wire; mavlogdump prints every digit of it
    assert np.asarray(north) == pytest.approx(n, abs=1e-5)
    assert np.asarray(east) == pytest.approx(e, abs=1e-5)
    assert np.asarray(down) == pytest.approx(d, abs=1e-5)


def test_mavlogdump_text_output_gives_each_vehicles_positions(consensus_run):
    exp, _, run_dir = consensus_run
    series = read_timeseries(run_dir)
    lines = mavlogdump("--types", "LOCAL_POSITION_NED", "--show-source", str(run_dir / "run.tlog"))
    pattern = re.compile(r"LOCAL_POSITION_NED \{(.*)\} srcSystem=(\d+) srcComponent=(\d+)$")
    by_system: dict[int, list[dict[str, float]]] = {}
    for line in lines:
        match = pattern.search(line)
        assert match, line
        fields = dict(item.split(" : ") for item in match.group(1).split(", "))
        by_system.setdefault(int(match.group(2)), []).append({k: float(v) for k, v in fields.items()})
    assert set(by_system) == {exp.uav.system_id, exp.ugv.system_id}
    for sysid, prefix in ((exp.uav.system_id, "uav"), (exp.ugv.system_id, "ugv")):
        rows = by_system[sysid]
        assert_positions_agree(series, prefix, [r["x"] for r in rows], [r["y"] for r in rows],
                               [r["z"] for r in rows], [r["time_boot_ms"] / 1000.0 for r in rows])


def test_mavlogdump_csv_per_source_system_agrees_with_the_timeseries(consensus_run):
    exp, _, run_dir = consensus_run
    series = read_timeseries(run_dir)
    for sysid, prefix in ((exp.uav.system_id, "uav"), (exp.ugv.system_id, "ugv")):
        out = mavlogdump("--format", "csv", "--types", "LOCAL_POSITION_NED", "--source-system", str(sysid),
                         str(run_dir / "run.tlog"))
        header = out[0].split(",")
        rows = [dict(zip(header, line.split(","), strict=True)) for line in out[1:]]
        column = {k: np.array([float(r[f"LOCAL_POSITION_NED.{k}"]) for r in rows]) for k in "xyz"}
        stamps = np.array([float(r["timestamp"]) for r in rows]) - exp.sim.epoch_unix_s
        assert_positions_agree(series, prefix, column["x"], column["y"], column["z"], stamps)


def test_mavlogdump_json_with_source_agrees_with_the_timeseries(consensus_run):
    exp, _, run_dir = consensus_run
    series = read_timeseries(run_dir)
    lines = mavlogdump("--format", "json", "--show-source", "--types", "LOCAL_POSITION_NED,HEARTBEAT",
                       str(run_dir / "run.tlog"))
    records = [json.loads(line) for line in lines]
    heartbeats = {(r["meta"]["srcSystem"], r["meta"]["srcComponent"]): r["data"]["type"]
                  for r in records if r["meta"]["type"] == "HEARTBEAT"}
    assert heartbeats == {(exp.uav.system_id, 1): MAV_TYPE_QUADROTOR, (exp.ugv.system_id, 1): MAV_TYPE_GROUND_ROVER,
                          (exp.link.uav_controller_id, 191): MAV_TYPE_ONBOARD_CONTROLLER,
                          (exp.link.ugv_controller_id, 191): MAV_TYPE_ONBOARD_CONTROLLER}
    for sysid, prefix in ((exp.uav.system_id, "uav"), (exp.ugv.system_id, "ugv")):
        rows = [r for r in records if r["meta"]["type"] == "LOCAL_POSITION_NED" and r["meta"]["srcSystem"] == sysid]
        data = [r["data"] for r in rows]
        assert_positions_agree(series, prefix, [d["x"] for d in data], [d["y"] for d in data],
                               [d["z"] for d in data],
                               [r["meta"]["timestamp"] - exp.sim.epoch_unix_s for r in rows])


def test_global_position_int_puts_the_paper_frame_on_the_map_at_home(consensus_run):
    """GLOBAL_POSITION_INT, read back with mavlogdump and converted back with the inverse of rvz's
    conversion, is the true position to the message's resolution (1e-7 deg, 1 mm)."""
    exp, _, run_dir = consensus_run
    series = read_timeseries(run_dir)
    lines = mavlogdump("--format", "json", "--show-source", "--types", "GLOBAL_POSITION_INT",
                       str(run_dir / "run.tlog"))
    records = [json.loads(line) for line in lines]
    for sysid, prefix in ((exp.uav.system_id, "uav"), (exp.ugv.system_id, "ugv")):
        data = [r["data"] for r in records if r["meta"]["srcSystem"] == sysid]
        assert len(data) == len(series["time_s"])
        enu = np.array([frames.geodetic_to_enu(
            frames.Geodetic(d["lat"] * 1e-7, d["lon"] * 1e-7, d["alt"] / 1000.0), exp.home) for d in data])
        up = series["uav_z_m"] if prefix == "uav" else np.zeros(len(data))
        # 1e-7 deg is 1.1 cm of latitude, 0.75 cm of longitude at 47.4 deg: rounding is half that
        assert enu[:, 0] == pytest.approx(series[f"{prefix}_x_m"], abs=0.005)
        assert enu[:, 1] == pytest.approx(series[f"{prefix}_y_m"], abs=0.006)
        assert enu[:, 2] == pytest.approx(up, abs=0.001)
        assert np.array([d["relative_alt"] for d in data]) / 1000.0 == pytest.approx(up, abs=0.001)
        assert [d["time_boot_ms"] for d in data] == [round(t * 1000) for t in series["time_s"]]
    # the home itself: the UGV starts 1 m north of it (p_g0 = [0, 1])
    first_ugv = next(r["data"] for r in records if r["meta"]["srcSystem"] == exp.ugv.system_id)
    assert first_ugv["lon"] == round(exp.home.longitude_deg * 1e7)
    assert first_ugv["alt"] == round(exp.home.altitude_m * 1000)


def test_two_runs_give_byte_identical_tlogs(tmp_path, consensus_run):
    exp, _, first_dir = consensus_run
    second = claim_directory(tmp_path / "again", force=False)
    execute_run(exp, ControllerChoice.CONSENSUS, second)
    assert (second / "run.tlog").read_bytes() == (first_dir / "run.tlog").read_bytes()
    assert (second / "timeseries.csv").read_bytes() == (first_dir / "timeseries.csv").read_bytes()


def test_controllers_know_the_vehicles_only_through_the_wire():
    """What a controller holds is exactly what LOCAL_POSITION_NED carried: float32 values, and only
    from the vehicles its role hears."""
    exp = scenario(1)
    run = EngineRun(exp, registry.get("consensus"), None, ticks_per_call=1)
    assert np.isnan(run.world.known).all()  # before any telemetry: nothing
    run.begin_tick(0)
    known = run.world.known
    for c in range(known.shape[0]):
        for row in known[c, :2]:
            assert row[Known.time_s] == 0.0
            for value in row[Known.x_m:]:
                assert float(np.float32(value)) == value
    ugv_ctrl_uav_row = known[0, 1]  # the UGV controller hears (UGV, UAV)
    assert tuple(ugv_ctrl_uav_row[Known.x_m:Known.z_m + 1]) == pytest.approx(exp.uav.position_m, abs=1e-6)
    assert np.isnan(known[:, 2:]).all()  # no third vehicle heard


def test_interrupted_run_leaves_a_parsable_tlog_and_an_incomplete_marker(tmp_path):
    exp = shortened(scenario(1), 30.0)
    run_dir = claim_directory(tmp_path / "interrupted", force=False)
    stopped_at = []

    def interrupt(t: float, _total: float) -> None:
        if t > 5.0:
            stopped_at.append(t)
            raise KeyboardInterrupt

    import rvzcli.studies.runs as runs

    with pytest.raises(KeyboardInterrupt):
        runs.execute_run(exp, ControllerChoice.JOINT, run_dir, interrupt)
    assert "interrupted" in (run_dir / "INCOMPLETE").read_text()
    assert not (run_dir / "metrics.csv").exists()
    messages = read_tlog(run_dir / "run.tlog")
    assert len(messages) > 100
    # every packet up to the interruption (progress is reported after each stretch the engine wrote)
    last = max(m.time_boot_ms for m in messages if hasattr(m, "time_boot_ms")) / 1000
    assert stopped_at and math.isclose(last, stopped_at[0], abs_tol=0.021)

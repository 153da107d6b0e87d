"""`rvz inspect`: any tlog, read with pymavlink's reader; every broken input is one clear line."""

from __future__ import annotations

import json
import os
import random
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from typer.testing import CliRunner

from rvzcli.cli import app
from rvzcli.reporting.logread import TlogReader, mavutil_state

runner = CliRunner()
MAV_TYPE_FIXED_WING, MAV_TYPE_QUADROTOR, MAV_TYPE_GROUND_ROVER, MAV_TYPE_ONBOARD_CONTROLLER = 1, 2, 10, 18


def inspect(*args: str):
    result = runner.invoke(app, ["inspect", *args], catch_exceptions=False)
    assert "Traceback" not in result.output
    return result


def inspect_json(path: Path) -> dict:
    result = inspect(str(path), "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def record_spans(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of each record of a clean MAVLink 2 tlog, from the format alone (no pymavlink):
    8-byte timestamp, then 0xFD, payload length, ..., 10-byte header + payload + 2-byte CRC."""
    data = path.read_bytes()
    spans, offset = [], 0
    while offset < len(data):
        assert data[offset + 8] == 0xFD
        length = 8 + 12 + data[offset + 9]
        spans.append((offset, length))
        offset += length
    return spans


@pytest.fixture(scope="module")
def consensus_tlog(written_run) -> Path:
    return written_run(1, "consensus", 30.0) / "run.tlog"


def by_component(summary: dict) -> dict[tuple[int, int], dict]:
    return {(s["system_id"], s["component_id"]): s for s in summary["systems"]}


def rates(system: dict) -> dict[str, tuple[int, float | None]]:
    return {m["type"]: (m["count"], m["mean_rate_hz"]) for m in system["messages"]}


def test_rvz_tlog_lists_both_vehicles_and_the_controllers_with_their_rates(consensus_tlog):
    summary = inspect_json(consensus_tlog)
    systems = by_component(summary)
    assert {key: s["mav_type"] for key, s in systems.items()} == {
        (1, 1): MAV_TYPE_QUADROTOR, (2, 1): MAV_TYPE_GROUND_ROVER,
        (101, 191): MAV_TYPE_ONBOARD_CONTROLLER, (102, 191): MAV_TYPE_ONBOARD_CONTROLLER}
    assert systems[(1, 1)]["mav_type_name"] == "MAV_TYPE_QUADROTOR"
    for vehicle in ((1, 1), (2, 1)):
        r = rates(systems[vehicle])
        assert set(r) == {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT"}
        for telemetry in ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT"):
            assert r[telemetry][0] == 1500  # 30 s at 50 Hz
            assert r[telemetry][1] == pytest.approx(50.0, rel=1e-6)
        assert r["HEARTBEAT"][0] == 30
        assert r["HEARTBEAT"][1] == pytest.approx(1.0, rel=1e-6)
    for controller in ((101, 191), (102, 191)):
        r = rates(systems[controller])
        assert r["SET_POSITION_TARGET_LOCAL_NED"][1] == pytest.approx(50.0, rel=1e-6)
        assert r["HEARTBEAT"][1] == pytest.approx(1.0, rel=1e-6)
    assert summary["time_span"]["duration_s"] == pytest.approx(30.0 - 0.02, abs=1e-5)
    assert summary["time_span"]["start_utc"] == "2026-01-01T00:00:00.000Z"  # [sim] epoch_unix_s
    assert summary["read"]["problems"] == []
    assert summary["read"]["record_bytes"] == summary["read"]["size_bytes"] == consensus_tlog.stat().st_size
    assert summary["read"]["records"] == len(record_spans(consensus_tlog))
    assert summary["run"] == {"complete": True, "outcome": "time_limit", "experiment": "scenario1",
                              "controller": "consensus", "landing_time_s": None, "end_time_s": 30.0}


def test_joint_controller_is_one_system_commanding_both_vehicles(written_run):
    summary = inspect_json(written_run(1, "joint", 30.0) / "run.tlog")
    controllers = [s for s in summary["systems"] if s["mav_type"] == MAV_TYPE_ONBOARD_CONTROLLER]
    assert [(c["system_id"], c["component_id"]) for c in controllers] == [(100, 191)]
    # one setpoint per vehicle per 50 Hz tick
    assert rates(controllers[0])["SET_POSITION_TARGET_LOCAL_NED"][1] == pytest.approx(100.0, rel=1e-3)


def test_tables_name_each_system_its_type_and_rates(consensus_tlog):
    result = inspect(str(consensus_tlog))
    assert result.exit_code == 0
    text = result.output
    for expected in ("system 1, component 1 (AUTOPILOT1): QUADROTOR (MAV_TYPE 2)",
                     "system 2, component 1 (AUTOPILOT1): GROUND_ROVER (MAV_TYPE 10)",
                     "system 101, component 191 (ONBOARD_COMPUTER): ONBOARD_CONTROLLER (MAV_TYPE 18)",
                     "finished: time_limit", "LOCAL_POSITION_NED", "50.00", "1.00",
                     "2026-01-01T00:00:00.000Z .. 2026-01-01T00:00:29.980Z (29.98 s)"):
        assert expected in " ".join(text.split()) or expected in text


def test_a_run_directory_is_read_through_its_tlog(consensus_tlog):
    assert inspect_json(consensus_tlog.parent)["read"]["records"] == len(record_spans(consensus_tlog))


def test_an_interrupted_run_reports_its_incomplete_marker(tmp_path, consensus_tlog):
    data = consensus_tlog.read_bytes()
    (tmp_path / "run.tlog").write_bytes(data)
    (tmp_path / "INCOMPLETE").write_text("incomplete: interrupted\n")
    summary = inspect_json(tmp_path / "run.tlog")
    assert summary["run"]["complete"] is False
    assert summary["run"]["outcome"] == "incomplete: interrupted"


# ---------------------------------------------------------------------------------- broken inputs


def test_truncated_file_reads_every_whole_record_and_says_how_many_bytes_were_left(tmp_path, consensus_tlog):
    spans = record_spans(consensus_tlog)
    cut_record = len(spans) // 2
    cut = spans[cut_record][0] + 13  # inside the record: its timestamp and 5 bytes of the packet
    path = tmp_path / "cut.tlog"
    path.write_bytes(consensus_tlog.read_bytes()[:cut])
    result = inspect(str(path), "--json")
    assert result.exit_code == 0  # usable: what was read is reported
    summary = json.loads(result.stdout)
    assert summary["read"]["records"] == cut_record
    assert summary["read"]["truncated_bytes"] == 13
    assert summary["read"]["skipped"] == []
    assert "its last 13 bytes are an unfinished record (truncated file?)" in " ".join(result.stderr.split())


@pytest.mark.parametrize("inside_a_record", [False, True])
def test_garbage_in_the_middle_is_skipped_and_located(tmp_path, consensus_tlog, inside_a_record):
    spans = record_spans(consensus_tlog)
    k = len(spans) // 3
    at = spans[k][0] + (20 if inside_a_record else 0)
    garbage = random.Random(7).randbytes(1000)
    data = consensus_tlog.read_bytes()
    path = tmp_path / "garbage.tlog"
    path.write_bytes(data[:at] + garbage + data[at:])
    result = inspect(str(path), "--json")
    assert result.exit_code == 0
    read = json.loads(result.stdout)["read"]
    lost = 1 if inside_a_record else 0  # the record the garbage was put into cannot be decoded
    assert read["records"] == len(spans) - lost
    assert read["skipped"] == [{"offset": spans[k][0], "length": 1000 + lost * spans[k][1]}]
    assert read["truncated_bytes"] == 0
    assert f"{1000 + lost * spans[k][1]} bytes in 1 stretch(es) between records did not decode" in (
        " ".join(result.stderr.split()))


def assert_one_line_refusal(result, *phrases: str) -> None:
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert lines[0].startswith("error: ")
    for phrase in phrases:
        assert phrase in lines[0]


def test_empty_file_is_refused_in_one_line(tmp_path):
    path = tmp_path / "empty.tlog"
    path.write_bytes(b"")
    assert_one_line_refusal(inspect(str(path)), "empty.tlog", "the file is empty (0 bytes)")


def test_a_file_that_is_not_a_tlog_is_refused_saying_what_was_read(tmp_path):
    path = tmp_path / "notes.tlog"
    text = "[sim]\nduration_s = 1.0\n" * 40
    path.write_text(text)
    assert_one_line_refusal(inspect(str(path)), "no MAVLink record found", f"{len(text)} bytes",
                            "this is not a tlog")
    noise = tmp_path / "noise.bin"
    noise.write_bytes(random.Random(3).randbytes(20_000))
    assert_one_line_refusal(inspect(str(noise)), "no MAVLink record found in 20000 bytes")


def test_a_raw_capture_without_timestamps_is_recognised(tmp_path, consensus_tlog):
    data = consensus_tlog.read_bytes()
    raw = b"".join(data[o + 8:o + n] for o, n in record_spans(consensus_tlog)[:300])
    path = tmp_path / "capture.mavlink"
    path.write_bytes(raw)
    assert_one_line_refusal(inspect(str(path)), "no MAVLink record found",
                            "read without timestamps it holds 300 MAVLink packets", "not a tlog")


def test_missing_file_and_directory_are_refused_in_one_line(tmp_path):
    assert_one_line_refusal(inspect(str(tmp_path / "nope.tlog")), "no such file")
    assert_one_line_refusal(inspect(str(tmp_path)), "is a directory, not a tlog")


# ------------------------------------------------------------------------- logs not written by rvz


def mavutil_protocol(version: int):
    """Put mavutil's process-wide protocol (env MAVLINK20) and dialect where a test wants them."""
    return mavutil_state(mavlink2=version == 2, dialect="common")


def log_a_mavutil_session(path: Path, version: int, heartbeats: int, attitudes_per_heartbeat: int) -> None:
    """A fixed-wing 'vehicle' (system 42) talks over loopback TCP to a mavutil peer that logs what
    it receives with mavutil's own tlog writer (`setup_logfile`; mavutil's UDP class does not log)."""
    with mavutil_protocol(version):
        receiver = mavutil.mavlink_connection("tcpin:127.0.0.1:0")
        receiver.setup_logfile(str(path))
        port = receiver.listen.getsockname()[1]
        sender = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=42, source_component=1)
        expected = heartbeats * (1 + attitudes_per_heartbeat)
        received = 0
        deadline = time.monotonic() + 20.0
        for i in range(heartbeats):
            sender.mav.heartbeat_send(MAV_TYPE_FIXED_WING, mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                      mavutil.mavlink.MAV_STATE_ACTIVE)
            for j in range(attitudes_per_heartbeat):
                sender.mav.attitude_send(i * 100 + j, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
            while received < (i + 1) * (1 + attitudes_per_heartbeat) and time.monotonic() < deadline:
                if receiver.recv_match(blocking=True, timeout=0.5) is not None:
                    received += 1
            time.sleep(0.01)  # so the log spans some time
        sender.close()
        receiver.logfile.close()
        receiver.close()
        assert received == expected


@pytest.mark.parametrize("version", [1, 2])
def test_a_tlog_written_by_mavutil_logging_is_summarised(tmp_path, version):
    path = tmp_path / "session.tlog"
    log_a_mavutil_session(path, version, heartbeats=10, attitudes_per_heartbeat=5)
    first_byte = path.read_bytes()[8]
    assert first_byte == (0xFD if version == 2 else 0xFE)
    summary = inspect_json(path)
    assert summary["run"] is None  # not an rvz run directory
    assert summary["read"]["problems"] == []
    systems = by_component(summary)
    assert list(systems) == [(42, 1)]
    vehicle = systems[(42, 1)]
    assert (vehicle["mav_type_name"], vehicle["autopilot_name"]) == ("MAV_TYPE_FIXED_WING",
                                                                     "MAV_AUTOPILOT_ARDUPILOTMEGA")
    r = rates(vehicle)
    assert {k: v[0] for k, v in r.items()} == {"HEARTBEAT": 10, "ATTITUDE": 50}
    # the mean rate is (count - 1) over the time between the first and the last, as logged
    with mavutil_protocol(2):
        log = mavutil.mavlink_connection(str(path))
        stamps = []
        while (m := log.recv_match(type="HEARTBEAT")) is not None:
            stamps.append(m._timestamp)
        log.close()
    assert len(stamps) == 10 and stamps[-1] - stamps[0] >= 0.09  # nine 10 ms pauses at least
    assert r["HEARTBEAT"][1] == pytest.approx(9 / (stamps[-1] - stamps[0]), rel=1e-9)
    assert summary["time_span"]["start_unix_s"] == pytest.approx(stamps[0], abs=1e-6)


def test_reading_a_log_leaves_mavutils_process_wide_state_as_it_was(consensus_tlog):
    """mavutil switches the process to MAVLink 2 (env MAVLINK20) when it reads a v2 log; rvz's
    reader restores the environment and mavutil's dialect afterwards."""
    with mavutil_protocol(1):
        before = (os.environ.get("MAVLINK20"), mavutil.mavlink, mavutil.current_dialect)
        reader = TlogReader(consensus_tlog)
        assert sum(1 for _ in reader.messages()) == len(record_spans(consensus_tlog))
        assert (os.environ.get("MAVLINK20"), mavutil.mavlink, mavutil.current_dialect) == before
        assert mavutil.mavlink.WIRE_PROTOCOL_VERSION == "1.0"

"""`rvz simulate --link`: a live run watched by a pymavlink client (127.0.0.1 only; bounded waits)."""

from __future__ import annotations

import itertools
import math
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M
from typer.testing import CliRunner
from udp_peers import UAV, UAV_CTRL, UGV, UGV_CTRL, Hold, ScriptedController, encoder, setpoint, start_run

from conftest import scenario, shortened
from rvzcli.cli import app
from rvzcli.engine.loop import ControllerChoice, simulate
from rvzcli.live.transport import LiveOptions, LiveTransport, Pacing
from rvzcli.studies.runs import read_metrics

runner = CliRunner()
GCS = 255


class GroundStation:
    """A client as a ground station is one: mavutil listening on udpin, asking the vehicles things."""

    def __init__(self) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=GCS, dialect="common")
        self.port = self.conn.port.getsockname()[1]
        self.mav = encoder(GCS)
        self.messages: list = []  # (arrival order) every message received
        self.acks: list = []

    def send(self, packet: bytes) -> None:
        self.conn.write(packet)

    def command(self, target: int, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.send(self.mav.command_long_encode(target, 1, command, 0, *p).pack(self.mav))

    def receive_until(self, done, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not done() and (remaining := deadline - time.monotonic()) > 0:
            m = self.conn.recv_match(blocking=True, timeout=min(remaining, 0.5))
            if m is not None and m.get_type() != "BAD_DATA":
                self.messages.append(m)

    def of(self, system: int, kind: str) -> list:
        return [m for m in self.messages if m.get_srcSystem() == system and m.get_type() == kind]


@pytest.fixture()
def live_run(tmp_path):
    """A 6 s scenario-1 run at 10x real time, streamed to a ground station that asks for things.

    The run holds its simulated time at 1 s until the ground station has sent every request, so they are
    all taken in at t = 1 s and answered within the run, however loaded the machine is."""
    exp = shortened(scenario(1), 6.0)
    gcs = GroundStation()
    hold = Hold(at_s=1.0)
    run = start_run(exp, tmp_path / "live", LiveOptions(Pacing.REALTIME, speed=10.0),
                    ControllerChoice.CONSENSUS, peer=("127.0.0.1", gcs.port), hold=hold)
    both = lambda: {m.get_srcSystem() for m in gcs.messages if m.get_type() == "HEARTBEAT"} >= {UAV, UGV}  # noqa: E731
    gcs.receive_until(both, 10.0)
    assert both(), "no heartbeat from both vehicles"
    gcs.command(UAV, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    gcs.command(UGV, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # not something these vehicles do
    gcs.command(UAV, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_RAW_INT)  # a message they do not have
    gcs.command(UAV, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    gcs.command(UAV, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)  # stop ATTITUDE
    gcs.send(gcs.mav.request_data_stream_encode(UGV, 1, M.MAV_DATA_STREAM_POSITION, 5, 1).pack(gcs.mav))
    gcs.send(gcs.mav.mission_request_list_encode(UGV, 1).pack(gcs.mav))
    gcs.send(setpoint(gcs.mav, UAV, 0, (5.0, 0.0, 0.0)))  # a ground station may not fly the UAV
    hold.release.set()
    ended = lambda: len([m for m in gcs.messages if m.get_type() == "HEARTBEAT"  # noqa: E731
                         and m.system_status == M.MAV_STATE_POWEROFF]) == 2
    gcs.receive_until(ended, 20.0)
    result = run.join()
    gcs.conn.close()
    return exp, result, run, gcs


def test_a_pymavlink_client_sees_two_vehicles_with_positions_updating(live_run):
    exp, result, _, gcs = live_run
    kinds = {m.get_srcSystem(): (m.type, m.autopilot) for m in gcs.messages if m.get_type() == "HEARTBEAT"}
    assert kinds == {UAV: (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC),
                     UGV: (M.MAV_TYPE_GROUND_ROVER, M.MAV_AUTOPILOT_GENERIC)}
    assert {m.get_srcSystem() for m in gcs.messages} == {UAV, UGV}  # the controllers stay in the process
    for system, truth in ((UAV, "uav"), (UGV, "ugv")):
        positions = gcs.of(system, "LOCAL_POSITION_NED")
        assert len(positions) > 20  # the UGV at 5 Hz once the client asks for it
        first, last = positions[0], positions[-1]
        assert last.time_boot_ms > first.time_boot_ms
        moved = math.hypot(last.x - first.x, last.y - first.y)
        assert moved > 0.05  # metres, in 6 s
        # what the client saw is the run's truth (ENU x = NED east), to float32 precision
        row = next(r for r in result.timeseries if round(r[0] * 1000) == last.time_boot_ms)
        assert last.y == pytest.approx(row[1 if truth == "uav" else 4], abs=1e-5)
        sys_status = gcs.of(system, "SYS_STATUS")
        assert len(sys_status) == pytest.approx(exp.sim.duration_s, abs=1)  # 1 Hz
    # streaming changed nothing in the run itself
    reference = simulate(exp, ControllerChoice.CONSENSUS)
    assert [r[:7] for r in result.timeseries] == [r[:7] for r in reference.timeseries]
    assert result.metrics.landing_time_s == reference.metrics.landing_time_s


class SteppedClock:
    """A wall clock for LiveTransport that moves only when the transport waits on its port."""

    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


class WaitingPort:
    """Stands in for the UDP port: nothing arrives, and waiting `timeout_s` advances the clock by it."""

    def __init__(self, clock: SteppedClock) -> None:
        self.clock = clock
        self.peers: list = []
        self.gone: list = []
        self.waits: list[float] = []

    def drop_silent(self, _timeout_s: float) -> list:
        return []

    def receive(self, timeout_s: float) -> list:
        self.waits.append(timeout_s)
        self.clock.now_s += max(timeout_s, 0.0)
        return []


@pytest.mark.parametrize("speed", [1.0, 10.0, 40.0])
def test_realtime_pacing_ends_each_tick_at_its_wall_clock_time(speed: float):
    """Tick k (simulated t_k) ends at wall time (t_k + tick) / speed after the start; a late tick does not
    wait (the schedule is absolute, so lateness is caught up, never accumulated)."""
    exp = shortened(scenario(1), 1.0)
    clock = SteppedClock()
    port = WaitingPort(clock)
    transport = LiveTransport(exp, port, LiveOptions(Pacing.REALTIME, speed=speed), external=False, clock=clock)

    class NoTelemetry:  # no vehicles are registered with the transport: nothing is forwarded
        def tick_packets(self) -> list[bytes]:
            return []

    run = NoTelemetry()
    tick = exp.link.tick_s
    for k in range(5):
        transport.exchange(run, k, k * tick)  # type: ignore[arg-type]
        assert clock.now_s == pytest.approx((k + 1) * tick / speed, abs=1e-12)
    clock.now_s += 1.0  # the machine stalled for a wall-clock second
    port.waits.clear()
    transport.exchange(run, 5, 5 * tick)  # type: ignore[arg-type]
    assert clock.now_s == pytest.approx(5 * tick / speed + 1.0) and all(w <= 0 for w in port.waits)


def test_the_vehicles_answer_what_the_client_asks(live_run):
    _, _, run, gcs = live_run
    acks = {(m.get_srcSystem(), m.command): m for m in gcs.messages if m.get_type() == "COMMAND_ACK"}
    results = sorted(m.result for m in gcs.messages if m.get_type() == "COMMAND_ACK"
                     and m.command == M.MAV_CMD_REQUEST_MESSAGE)
    assert results == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED]  # AUTOPILOT_VERSION yes, GPS_RAW_INT no
    assert acks[(UGV, M.MAV_CMD_COMPONENT_ARM_DISARM)].result == M.MAV_RESULT_UNSUPPORTED
    assert acks[(UAV, M.MAV_CMD_SET_MESSAGE_INTERVAL)].result == M.MAV_RESULT_ACCEPTED
    assert all(a.target_system == GCS for a in acks.values())
    (version,) = gcs.of(UAV, "AUTOPILOT_VERSION")
    assert version.uid == UAV and version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    (interval,) = gcs.of(UAV, "MESSAGE_INTERVAL")
    assert (interval.message_id, interval.interval_us) == (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)  # 50 Hz
    (count,) = gcs.of(UGV, "MISSION_COUNT")
    assert count.count == 0
    # everything comes from one socket, in order: what follows an answer was sent after the request
    def after(reply) -> list:
        return gcs.messages[gcs.messages.index(reply) + 1:]

    ack = acks[(UAV, M.MAV_CMD_SET_MESSAGE_INTERVAL)]
    later = [(m.get_srcSystem(), m.get_type()) for m in after(ack)]
    assert (UAV, "ATTITUDE") not in later  # stopped for this client
    assert (UGV, "ATTITUDE") in later and (UAV, "LOCAL_POSITION_NED") in later
    # the UGV's LOCAL_POSITION_NED slowed from 50 Hz to the 5 Hz asked for (REQUEST_DATA_STREAM went
    # before MISSION_REQUEST_LIST)
    stamps = [m.time_boot_ms for m in after(count) if m.get_srcSystem() == UGV
              and m.get_type() == "LOCAL_POSITION_NED"]
    assert len(stamps) > 5
    assert {b - a for a, b in itertools.pairwise(stamps)} == {200}
    metrics = read_metrics(run.run_dir)
    assert metrics["setpoints_refused_uav_unknown_source"] == "1"
    assert metrics["link_peer_systems"] == str(GCS)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def invoke(*args: str):
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert "Traceback" not in result.output
    return result


@pytest.mark.parametrize(("args", "expected"), [
    (["simulate", "--speed", "2"], "--speed and --connect-timeout need --link"),
    (["simulate", "--link", "tcp:127.0.0.1:5760"], "unknown link type 'tcp'"),
    (["simulate", "--link", "udpout:127.0.0.1:http"], "the port must be a number"),
    (["simulate", "--link", "udpout:127.0.0.1:14550", "--speed", "0"], "--speed must be > 0"),
    (["serve", "--mode", "lockstep", "--speed", "inf"], "--speed inf: a lost controller's ticks would run unpaced"),
    (["serve", "--retry-interval", "0"], "--retry-interval must be > 0"),
    (["serve", "--lost-limit", "nan"], "--lost-limit must be > 0"),
    (["serve", "--signing-key-file", "/nonexistent/key"], "no such signing key file"),
    (["serve", "--answer-timeout", "-1"], "--answer-timeout must be > 0"),
])
def test_bad_link_options_are_one_line_and_exit_2(tmp_path: Path, args, expected):
    result = invoke(*args, "--out", str(tmp_path / "run"))
    assert result.exit_code == 2
    assert expected in " ".join(result.output.split())
    assert not (tmp_path / "run").exists()


def test_serve_gives_up_when_no_controller_connects(tmp_path: Path):
    port = free_port()
    result = invoke("serve", "--link", f"udpin:{port}", "--connect-timeout", "0.3", "--out", str(tmp_path / "r"))
    assert result.exit_code == 2
    assert f"udpin:127.0.0.1:{port}: no peer sent a packet within 0.3 s" in " ".join(result.output.split())
    assert not (tmp_path / "r").exists()


def test_a_port_in_use_is_a_clear_error(tmp_path: Path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        result = invoke("serve", "--link", f"udpin:127.0.0.1:{port}", "--out", str(tmp_path / "r"))
    assert result.exit_code == 2
    assert "cannot open the UDP socket" in result.output
    assert not (tmp_path / "r").exists()


def test_serve_with_signing_shows_the_refused_unsigned_setpoints_in_its_summary(tmp_path: Path,
                                                                                 short_experiment_file: Path):
    key_file = tmp_path / "key.txt"
    key_file.write_text("0123456789abcdef" * 4)
    port = free_port()
    unsigned = ScriptedController(("127.0.0.1", port), lambda ms, _: [
        setpoint(encoder(UAV_CTRL), UAV, ms, (0.0, 0.0, 0.0)), setpoint(encoder(UGV_CTRL), UGV, ms, (0.1, 0.0, 0.0))])

    thread = unsigned.start()  # greets until rvz serve, started below, has bound its port and answers
    out = tmp_path / "run"
    result = invoke("serve", str(short_experiment_file), "--link", f"udpin:127.0.0.1:{port}", "--signing-key-file",
                    str(key_file), "--connect-timeout", "10", "--answer-timeout", "0.5", "--speed", "50",
                    "--lost-limit", "20", "--out", str(out), "-q")
    thread.join(10)
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    ticks = round(12.0 * 50)
    # A refused setpoint does not answer a tick: lock-step waits once, then the controller counts as lost and
    # the run goes on paced (here 50x real time), so how many of its setpoints arrive (all refused) before the
    # run ends depends on the machine.
    metrics = read_metrics(out)
    refused = int(metrics["setpoints_refused_ugv_unsigned"])
    assert 1 <= refused <= ticks
    assert f"0 / 0 / {refused}" in text, result.output  # obeyed / late / refused, as in metrics.csv
    assert f"unsigned {refused}" in text
    assert "1 hold(s)" in text and "first at 1.00 s" in text
    assert metrics["setpoints_accepted"] == "0"


@pytest.mark.parametrize("command", [["serve"], ["simulate"]])
def test_help_explains_the_link_options(command):
    result = invoke(*command, "--help")
    text = " ".join(result.output.split())
    options = {"serve": ["--controller", "--link", "--mode", "--speed", "--signing-key-file", "--answer-timeout",
                         "--retry-interval", "--lost-limit", "--connect-timeout", "--out", "--force", "--quiet"],
               "simulate": ["--link", "--speed", "--connect-timeout"]}[command[0]]
    for option in options:
        assert option in text

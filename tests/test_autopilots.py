"""`[uav] / [ugv] autopilot = "px4" | "ardupilot"`: arming and flight modes as pymavlink's own helpers
(mavutil `set_mode_px4`, `set_mode_apm`, `arducopter_arm`, `motors_armed_wait`) drive them, over
`rvz serve` on 127.0.0.1 (every wait bounded)."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M
from udp_peers import start_run

from conftest import scenario, shortened
from rvzcli.engine.loop import simulate
from rvzcli.live.endpoints import VehiclePorts, open_link
from rvzcli.live.transport import LiveOptions, Pacing
from rvzcli.live.udp import Direction, LinkAddress, LinkAddressError
from rvzcli.onboard import flight_modes
from rvzcli.onboard.state import VehicleInts

UAV, UGV, JOINT = 1, 2, 100
SPEED = 4.0  # simulated seconds per wall-clock second


def connect(address: tuple[str, int], system: int = JOINT) -> mavutil.mavfile:
    m = mavutil.mavlink_connection("udpout:{}:{}".format(*address), source_system=system, source_component=191)
    try:  # a loaded machine must not drop the vehicles' answers in a small socket buffer
        m.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 16 * 1024 * 1024)
    except OSError:
        pass
    m.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
    return m


def heartbeat_of(m: mavutil.mavfile, system: int, timeout_s: float = 5.0) -> M.MAVLink_heartbeat_message:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcSystem() == system:
            return hb
    raise AssertionError(f"no HEARTBEAT from system {system}")


def ack_of(m: mavutil.mavfile, command: int, timeout_s: float = 5.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == command:
            return int(ack.result)
    raise AssertionError(f"no COMMAND_ACK for command {command}")


def stream(m: mavutil.mavfile, target: int, ned: tuple[float, float, float], seconds: float) -> None:
    """Setpoints at 50 Hz of wall clock (12.5 Hz simulated): an acceleration to the UAV, a velocity to the UGV."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if target == UAV:  # yaw and yaw rate set too, as MAVSDK and MAVROS send them: taken, not followed
            m.mav.set_position_target_local_ned_send(0, UAV, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_0000_0011_1111,
                                                     0, 0, 0, 0, 0, 0, *ned, 0.0, 0.0)
        else:
            m.mav.set_position_target_local_ned_send(0, UGV, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_0001_1100_0111,
                                                     0, 0, 0, *ned, 0, 0, 0, 0.0, 0.0)
        time.sleep(0.02)


class Streamer:
    """A second connection streaming setpoints to one vehicle from a thread until stopped."""

    def __init__(self, address: tuple[str, int], target: int, ned: tuple[float, float, float]) -> None:
        # as the vehicle's own controller (101 / 102): the joint id is the commanding connection's, and a
        # vehicle takes one system id's setpoints from one address only
        self.m, self.target, self.ned = connect(address, 100 + target), target, ned
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        while not self.stop.is_set():
            stream(self.m, self.target, self.ned, 0.1)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.m.close()


def armed_within(m: mavutil.mavfile, timeout_s: float) -> bool:
    """mavutil's motors_armed_wait (it waits forever) on the current target, bounded by a thread."""
    done = threading.Event()

    def wait() -> None:
        m.motors_armed_wait()
        done.set()

    threading.Thread(target=wait, daemon=True).start()
    return done.wait(timeout_s)


def mode_of(m: mavutil.mavfile, system: int) -> str:
    hb = heartbeat_of(m, system)
    return mavutil.mode_string_v10(hb)


def mode_becomes(m: mavutil.mavfile, system: int, want: str, timeout_s: float = 5.0) -> str:
    """The vehicle's mode once it is `want` (or the last one seen when `timeout_s` passes): heartbeats
    already queued in the socket are older than the change."""
    deadline, mode = time.monotonic() + timeout_s, ""
    while time.monotonic() < deadline and mode != want:
        mode = mode_of(m, system)
    return mode


def test_pymavlink_helpers_arm_and_switch_modes(tmp_path):
    """A PX4 UAV and an ArduPilot UGV in one run, each driven by pymavlink's helpers for its kind."""
    exp = shortened(scenario(1), 14.0).replace({"uav.autopilot": "px4", "ugv.autopilot": "ardupilot",
                                               "link.rate_hz": 10.0})  # fewer packets for a loaded machine
    run = start_run(exp, tmp_path / "run", LiveOptions(Pacing.REALTIME, speed=SPEED, connect_timeout_s=10.0))
    m = connect(run.address)
    streamers: list[Streamer] = []
    try:
        for system, autopilot in ((UAV, M.MAV_AUTOPILOT_PX4), (UGV, M.MAV_AUTOPILOT_ARDUPILOTMEGA)):
            hb = heartbeat_of(m, system)
            assert hb.autopilot == autopilot and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            # the airborne UAV is armed and holds; the UGV is disarmed in hold
            assert bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) == (system == UAV)
            assert hb.system_status == (M.MAV_STATE_ACTIVE if system == UAV else M.MAV_STATE_STANDBY)
            assert mavutil.mode_string_v10(hb) == ("LOITER" if system == UAV else "HOLD")
        # PX4: OFFBOARD only after a setpoint stream
        m.target_system, m.target_component = UAV, 1
        m.set_mode_px4("OFFBOARD", None, None)
        assert ack_of(m, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_DENIED
        streamers = [Streamer(run.address, UAV, (0.0, 0.0, 0.0)), Streamer(run.address, UGV, (1.0, 0.0, 0.0))]
        time.sleep(0.3)
        m.set_mode_px4("OFFBOARD", None, None)
        assert ack_of(m, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
        m.arducopter_arm()  # already armed: accepted
        assert ack_of(m, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
        assert armed_within(m, 5.0)
        assert mode_becomes(m, UAV, "OFFBOARD") == "OFFBOARD"
        # the UAV cannot be disarmed in the air, even forced
        m.mav.command_long_send(UAV, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
        assert ack_of(m, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_DENIED
        # ArduPilot: GUIDED (rover mode 15), armed, driven north at 1 m/s
        m.target_system = UGV
        m.set_mode_apm(mavutil.mode_mapping_byname(M.MAV_TYPE_GROUND_ROVER)["GUIDED"])
        assert ack_of(m, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
        m.arducopter_arm()
        assert ack_of(m, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
        assert armed_within(m, 5.0)
        assert mode_becomes(m, UGV, "GUIDED") == "GUIDED"
        start = run.transport.run.world.vf[1, 1]  # (reading the plant: the test checks the vehicle moved)
        time.sleep(0.75)  # 3 s simulated
        moved = run.transport.run.world.vf[1, 1] - start
        assert 1.5 < moved < 3.5  # north = paper y, about 1 m/s for the 3 s (plus the ticks in between)
        for streamer in streamers:
            streamer.close()
        # the setpoints stop: PX4 switches to hold (AUTO.LOITER) after lost_link_timeout_s; ArduPilot stays
        # in GUIDED and stops
        time.sleep(2.0 * exp.link.lost_link_timeout_s / SPEED)
        assert mode_becomes(m, UAV, "LOITER") == "LOITER"
        assert mode_becomes(m, UGV, "GUIDED") == "GUIDED"
        vi = run.transport.run.world.vi
        assert vi[0, VehicleInts.holding] == 1 and vi[1, VehicleInts.holding] == 1
    finally:
        for streamer in streamers:
            streamer.close()
        m.close()
    result = run.join(30.0)
    assert result.metrics.termination.value.startswith("time")


def test_a_refusing_vehicle_names_its_refusal(tmp_path):
    """A failed pre-arm check: SYS_STATUS reports the vehicle not armable, arming is DENIED."""
    exp = shortened(scenario(1), 6.0).replace({"uav.autopilot": "px4", "ugv.autopilot": "px4", "link.rate_hz": 10.0})
    run = start_run(exp, tmp_path / "run", LiveOptions(Pacing.REALTIME, speed=SPEED, connect_timeout_s=10.0))
    m = connect(run.address)
    try:
        heartbeat_of(m, UGV)
        run.transport.run.world.vi[1, VehicleInts.prearm_ok] = 0
        m.target_system, m.target_component = UGV, 1
        m.arducopter_arm()
        assert ack_of(m, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_DENIED
        status = m.recv_match(type="SYS_STATUS", blocking=True, timeout=3.0,
                              condition=f"SYS_STATUS.get_srcSystem() == {UGV}")
        assert status is not None and status.onboard_control_sensors_present & M.MAV_SYS_STATUS_PREARM_CHECK
        assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    finally:
        m.close()
    run.join(30.0)


def test_generic_vehicles_are_what_they_were():
    """The default autopilot changes nothing: the same run as with the key written out."""
    exp = shortened(scenario(1), 5.0)
    a, b = simulate(exp, "consensus"), simulate(exp.replace({"uav.autopilot": "generic"}), "consensus")
    assert np.array_equal(np.array(a.timeseries), np.array(b.timeseries), equal_nan=True)


def test_px4_vehicles_flown_in_process_hold_until_offboard():
    """In-process controllers send setpoints but nobody switches to OFFBOARD: the vehicles hold where they are."""
    exp = shortened(scenario(1), 3.0).replace({"uav.autopilot": "px4", "ugv.autopilot": "px4"})
    result = simulate(exp, "consensus")
    rows = np.array(result.timeseries)
    for column in ("uav_x_m", "uav_y_m", "uav_z_m", "ugv_x_m", "ugv_y_m"):
        i = result.columns.index(column)
        assert rows[-1, i] == rows[0, i], column  # at rest, braking (a = -k v = 0) and stopped: exactly


def test_offboard_needs_a_stream_faster_than_2_hz():
    vf, vi = np.full(64, np.nan), np.zeros(64, np.int64)
    flight_modes.initial_row(vf, vi, 1, flight_modes.PX4, 0)
    offboard = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, flight_modes.PX4_MAIN_OFFBOARD, 0)
    flight_modes.note_setpoint(vf, vi, 1.0)
    assert flight_modes.set_mode(vf, vi, 1.1, *offboard) == M.MAV_RESULT_DENIED  # one setpoint is no stream
    flight_modes.note_setpoint(vf, vi, 1.6)  # 0.6 s apart: 1.7 Hz
    assert flight_modes.set_mode(vf, vi, 1.7, *offboard) == M.MAV_RESULT_DENIED
    flight_modes.note_setpoint(vf, vi, 2.0)  # 0.4 s apart
    assert flight_modes.set_mode(vf, vi, 2.6, *offboard) == M.MAV_RESULT_DENIED  # the latest is 0.6 s old
    assert flight_modes.set_mode(vf, vi, 2.3, *offboard) == M.MAV_RESULT_ACCEPTED
    assert flight_modes.custom_mode(vi) == 6 << 16
    assert flight_modes.set_mode(vf, vi, 2.3, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0) == M.MAV_RESULT_UNSUPPORTED


def test_one_endpoint_per_vehicle(tmp_path):
    exp = shortened(scenario(1), 2.0)
    vehicles = [("uav", 0, 1), ("ugv", 0, 2)]
    with pytest.raises(LinkAddressError, match="missing ugv"):
        open_link(["uav=udpin:127.0.0.1:14561"], vehicles)
    with pytest.raises(LinkAddressError, match="not both"):
        open_link(["uav=udpin:127.0.0.1:14561", "udpin:127.0.0.1:14562"], vehicles)
    any_port = LinkAddress(Direction.IN, "127.0.0.1", 0)
    ports = VehiclePorts([("uav", UAV, any_port), ("ugv", UGV, any_port)])
    from rvzcli.live.transport import LiveTransport
    from rvzcli.studies.runs import claim_directory, execute_run

    transport = LiveTransport(exp, ports, LiveOptions(Pacing.REALTIME, speed=SPEED, connect_timeout_s=10.0),
                              external=True)  # type: ignore[arg-type]
    heard: dict[int, set[int]] = {}

    def listen(system: int) -> None:
        m = connect(ports.local_of(system))
        deadline = time.monotonic() + 1.5
        seen: set[int] = set()
        while time.monotonic() < deadline:
            msg = m.recv_match(blocking=True, timeout=0.2)
            if msg is not None:
                seen.add(msg.get_srcSystem())
        heard[system] = seen
        m.close()

    threads = [threading.Thread(target=listen, args=(s,), daemon=True) for s in (UAV, UGV)]
    for t in threads:
        t.start()
    transport.wait_for_peer()
    execute_run(exp, "external", claim_directory(tmp_path / "run", force=False), transport=transport)
    for t in threads:
        t.join(10.0)
    ports.close()
    assert heard == {UAV: {UAV}, UGV: {UGV}}

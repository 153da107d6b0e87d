"""What a vehicle answers to the ground stations and controllers beyond the process.

The engine sends HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE and GLOBAL_POSITION_INT. Over a live link a
vehicle also sends SYS_STATUS (1 Hz unless a peer asks otherwise) and answers, to the peer that
asked:

- COMMAND_LONG / COMMAND_INT with MAV_CMD_REQUEST_MESSAGE (one message now),
  MAV_CMD_SET_MESSAGE_INTERVAL / MAV_CMD_GET_MESSAGE_INTERVAL (that peer's rate of one message),
  MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (AUTOPILOT_VERSION): COMMAND_ACK MAV_RESULT_ACCEPTED, then
  the message; MAV_RESULT_DENIED for a message id the vehicle cannot send; every other command
  COMMAND_ACK MAV_RESULT_UNSUPPORTED (the vehicle does nothing but follow setpoints);
- REQUEST_DATA_STREAM (the older stream groups): sets that peer's intervals of the group's messages;
- MISSION_REQUEST_LIST: MISSION_COUNT 0 (nothing is stored on board);
- PARAM_REQUEST_LIST / PARAM_REQUEST_READ: one read-only PARAM_VALUE, RVZ_SYSID (the system id),
  so a ground station's parameter download completes instead of retrying forever.

These are queries and per-peer rates only: nothing a peer sends here changes how a vehicle flies,
so they are answered for any sender (setpoints are where the vehicle checks who is commanding).
Rates are per peer: a ground station slowing its LOCAL_POSITION_NED never slows the controller's.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli import __version__
from rvzcli.core.signals import VehicleKind
from rvzcli.live.udp import Peer

VEHICLE_COMPONENT = mavlink2.MAV_COMP_ID_AUTOPILOT1


class VehicleLink(Protocol):
    """A vehicle's side of the live link, as its services need it."""

    system_id: int
    kind: VehicleKind
    mav: mavlink2.MAVLink  # pymavlink's encoder for this vehicle's system and component
    flight: FlightState | None  # a px4 / ardupilot vehicle's arming and modes; None: generic

    def pack(self, message: mavlink2.MAVLink_message) -> bytes:
        """The message as a packet of this vehicle, with its next sequence number."""

    def latest(self, msg_id: int) -> bytes | None:
        """A fresh copy (new sequence number) of the vehicle's latest packet of msg_id, if it sent one."""


class FlightState(Protocol):
    """A px4 / ardupilot vehicle's arming and flight modes (rvzcli.onboard.flight_modes, in the engine)."""

    home: tuple[int, int, int]  # HOME_POSITION: latitude, longitude [1e-7 deg], altitude [mm]

    def command(self, command: int, p1: float, p2: float, p3: float, time_s: float) -> int:
        """Carry out a flight command (arm, set mode): its MAV_RESULT."""

    def set_mode(self, base_mode: int, custom_mode: int, time_s: float) -> int:
        """The SET_MODE message: its MAV_RESULT."""

    @property
    def landed_state(self) -> int: ...

    @property
    def armable(self) -> bool: ...

M = mavlink2
SYS_STATUS_DEFAULT_INTERVAL_S = 1.0  # MAVLink convention for SYS_STATUS, as HEARTBEAT
PARAM_NAME = b"RVZ_SYSID"

# REQUEST_DATA_STREAM groups -> the messages of ours each one covers (as ArduPilot groups them)
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
}

_CONTROLS = {
    VehicleKind.UAV: (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                      | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                      | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS),
    VehicleKind.UGV: M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS,
}
# health: 1 = "no error". Nothing in a simulated vehicle fails, so every subsystem bit reads healthy
# (with 0 for the absent ones, MAVProxy announces a "fence breach" on the first SYS_STATUS).
_HEALTHY = sum(v for v in M.enums["MAV_SYS_STATUS_SENSOR"] if v < M.MAV_SYS_STATUS_EXTENSION_USED)
# what a px4 / ardupilot vehicle reports present, enabled and healthy (MAVSDK's health: gyro, accelerometer,
# magnetometer, position; "armable" is the pre-arm check's health bit)
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
            | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS)
_FLIGHT_COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE)
_FLIGHT_STREAMS = (M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
FLIGHT_STATE_INTERVAL_S = 1.0  # HOME_POSITION and EXTENDED_SYS_STATE of a px4 / ardupilot vehicle
_CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                 | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
_REQUESTS = (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL,
             M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)


def _software_version() -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch bytes, then the release type."""
    parts = ([int(p) for p in __version__.split(".")[:3] if p.isdigit()] + [0, 0, 0])[:3]
    return parts[0] << 24 | parts[1] << 16 | parts[2] << 8 | M.FIRMWARE_VERSION_TYPE_DEV


class VehicleServices:
    """The answering side of one vehicle's autopilot on a live link."""

    def __init__(self, endpoint: VehicleLink, tick_s: float, heartbeat_interval_s: float) -> None:
        self.endpoint = endpoint
        self.system_id = endpoint.system_id
        self.tick_s = tick_s
        self.heartbeat_interval_s = heartbeat_interval_s
        self.streamed: set[int] = {M.MAVLINK_MSG_ID_SYS_STATUS}  # ids this vehicle sends; grows as seen
        self._interval: dict[tuple[Peer, int], float] = {}  # requested [s]; math.inf = off
        self._last_sent: dict[tuple[Peer, int], float] = {}
        self._last_sys_status_s: float | None = None
        self.commands_accepted = 0
        self.commands_refused = 0  # DENIED or UNSUPPORTED
        self.flight = getattr(endpoint, "flight", None)
        if self.flight is not None:
            self.streamed.update(_FLIGHT_STREAMS)
        self._last_flight_s: float | None = None

    # --------------------------------------------------------------------------- rates per peer

    def generated_interval_s(self, msg_id: int) -> float:
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat_interval_s
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            return SYS_STATUS_DEFAULT_INTERVAL_S
        return self.tick_s  # the loop sends its telemetry every link tick

    def interval_s(self, peer: Peer, msg_id: int) -> float:
        """The interval `peer` receives `msg_id` at [s] (math.inf: not at all)."""
        requested = self._interval.get((peer, msg_id))
        if requested is None:
            return self.generated_interval_s(msg_id)
        return max(requested, self.tick_s) if math.isfinite(requested) else math.inf

    def admit(self, peer: Peer, msg_id: int, time_s: float) -> bool:
        """Whether a packet of `msg_id` sent now goes to `peer`; remembers it if so."""
        self.streamed.add(msg_id)
        key = (peer, msg_id)
        if key not in self._interval and msg_id != M.MAVLINK_MSG_ID_SYS_STATUS:
            return True  # as the loop sends it (SYS_STATUS is sent as fast as the fastest peer wants)
        interval = self.interval_s(peer, msg_id)
        last = self._last_sent.get(key)
        if interval == math.inf or (last is not None and time_s - last < interval - 1e-9):
            return False
        self._last_sent[key] = time_s
        return True

    def sys_status_due(self, time_s: float, peers: Iterable[Peer]) -> bool:
        """Whether to send SYS_STATUS now: at 1 Hz, or faster if a peer asked for it."""
        interval = min([SYS_STATUS_DEFAULT_INTERVAL_S,
                        *(self.interval_s(p, M.MAVLINK_MSG_ID_SYS_STATUS) for p in peers)])
        last = self._last_sys_status_s
        if last is not None and time_s - last < interval - 1e-9:
            return False
        self._last_sys_status_s = time_s
        return True

    # ------------------------------------------------------------------------------- messages

    def sys_status_packet(self, received: int, malformed: int) -> bytes:
        controls = present = _CONTROLS[self.endpoint.kind]
        health = _HEALTHY
        if self.flight is not None:
            present = controls | _SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
            health = _HEALTHY if self.flight.armable else _HEALTHY & ~M.MAV_SYS_STATUS_PREARM_CHECK
        drop_rate = round(10000 * malformed / received) if received else 0  # c%
        return self.endpoint.pack(self.endpoint.mav.sys_status_encode(
            present, present, health, 0, 0xFFFF, -1, -1, min(drop_rate, 10000), malformed & 0xFFFF,
            0, 0, 0, 0))

    def flight_packets(self, time_s: float) -> list[bytes]:
        """A px4 / ardupilot vehicle's EXTENDED_SYS_STATE and HOME_POSITION when due (1 Hz), else none."""
        last = self._last_flight_s
        if self.flight is None or (last is not None and time_s - last < FLIGHT_STATE_INTERVAL_S - 1e-9):
            return []
        self._last_flight_s = time_s
        return [self._extended_sys_state(), self._home_position()]

    def _extended_sys_state(self) -> bytes:
        assert self.flight is not None
        return self.endpoint.pack(self.endpoint.mav.extended_sys_state_encode(
            M.MAV_VTOL_STATE_UNDEFINED, self.flight.landed_state))

    def _home_position(self) -> bytes:
        """The home is the paper frame's origin ([home]): local position 0."""
        assert self.flight is not None
        lat, lon, alt = self.flight.home
        return self.endpoint.pack(self.endpoint.mav.home_position_encode(
            lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0))

    def statustext_packet(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> bytes:
        return self.endpoint.pack(self.endpoint.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _autopilot_version(self) -> bytes:
        zeros8 = [0] * 8
        return self.endpoint.pack(self.endpoint.mav.autopilot_version_encode(
            _CAPABILITIES, _software_version(), 0, 0, 0, zeros8, zeros8, zeros8, 0, 0, self.system_id,
        ))

    def _message_interval(self, peer: Peer, msg_id: int) -> bytes:
        if msg_id not in self.streamed:
            interval_us = 0  # "not available"
        else:
            interval = self.interval_s(peer, msg_id)
            interval_us = -1 if interval == math.inf else round(interval * 1e6)
        return self.endpoint.pack(self.endpoint.mav.message_interval_encode(msg_id, interval_us))

    def _param_value(self) -> bytes:
        return self.endpoint.pack(self.endpoint.mav.param_value_encode(
            PARAM_NAME, float(self.system_id), M.MAV_PARAM_TYPE_INT32, 1, 0))

    def _one_message(self, msg_id: int, peer: Peer, time_s: float, param2: float) -> list[bytes] | None:
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [self._autopilot_version()]
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return [self._message_interval(peer, int(param2))]
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            return [self.sys_status_packet(0, 0)]
        if self.flight is not None and msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            return [self._home_position()]
        if self.flight is not None and msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return [self._extended_sys_state()]
        if msg_id in self.streamed:  # what the engine sends: its latest, with a new sequence number
            fresh = self.endpoint.latest(msg_id)
            return [fresh] if fresh is not None else None
        return None

    # ------------------------------------------------------------------------------- requests

    def addressed(self, message: M.MAVLink_message) -> bool:
        system = getattr(message, "target_system", None)
        component = getattr(message, "target_component", 0)
        return system in (0, self.system_id) and component in (0, VEHICLE_COMPONENT)

    def answer(self, message: M.MAVLink_message, peer: Peer, time_s: float) -> list[bytes]:
        """Packets to send back to `peer` for `message` (empty if it asks nothing of this vehicle)."""
        msg_id = message.get_msgId()
        if msg_id in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            return self._command(message, peer, time_s)
        if msg_id == M.MAVLINK_MSG_ID_SET_MODE and self.flight is not None:  # MAVROS: answered as DO_SET_MODE
            result = self.flight.set_mode(message.base_mode, message.custom_mode, time_s)
            return [self._ack(M.MAV_CMD_DO_SET_MODE, result, message)]
        if msg_id == M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
            self._data_stream(message, peer)
            return []
        if msg_id == M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
            return [self.endpoint.pack(self.endpoint.mav.mission_count_encode(
                message.get_srcSystem(), message.get_srcComponent(), 0, message.mission_type,
            ))]
        if msg_id == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            return [self._param_value()]
        if msg_id == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            wanted = message.param_index == 0 or (message.param_index == -1 and message.param_id == PARAM_NAME.decode())
            return [self._param_value()] if wanted else []
        return []

    def _command(self, message: M.MAVLink_message, peer: Peer, time_s: float) -> list[bytes]:
        command = message.command
        result, extra = M.MAV_RESULT_UNSUPPORTED, None
        if command in _REQUESTS:
            result, extra = self._request(command, message, peer, time_s)
        elif self.flight is not None and command in _FLIGHT_COMMANDS:
            result = self.flight.command(command, message.param1, message.param2, message.param3, time_s)
        elif self.flight is not None and command == M.MAV_CMD_GET_HOME_POSITION:
            result, extra = M.MAV_RESULT_ACCEPTED, [self._home_position()]
        return [self._ack(command, result, message), *(extra or [])]

    def _ack(self, command: int, result: int, message: M.MAVLink_message) -> bytes:
        """COMMAND_ACK to the sender of `message`, counted."""
        if result == M.MAV_RESULT_ACCEPTED:
            self.commands_accepted += 1
        else:
            self.commands_refused += 1
        return self.endpoint.pack(self.endpoint.mav.command_ack_encode(
            command, result, 0, 0, message.get_srcSystem(), message.get_srcComponent()))

    def _request(self, command: int, message: M.MAVLink_message, peer: Peer,
                 time_s: float) -> tuple[int, list[bytes] | None]:
        msg_id = _int_param(message.param1)
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return M.MAV_RESULT_ACCEPTED, [self._autopilot_version()]
        if msg_id is None:
            return M.MAV_RESULT_DENIED, None
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            packets = self._one_message(msg_id, peer, time_s, message.param2)
            return (M.MAV_RESULT_DENIED, None) if packets is None else (M.MAV_RESULT_ACCEPTED, packets)
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            return M.MAV_RESULT_ACCEPTED, [self._message_interval(peer, msg_id)]
        # MAV_CMD_SET_MESSAGE_INTERVAL: param2 = interval [us]; -1 off, 0 the default
        if msg_id not in self.streamed or not math.isfinite(message.param2) or message.param2 < -1:
            return M.MAV_RESULT_DENIED, None
        self._set_interval(peer, msg_id, message.param2)
        return M.MAV_RESULT_ACCEPTED, None

    def _set_interval(self, peer: Peer, msg_id: int, interval_us: float) -> None:
        key = (peer, msg_id)
        if interval_us == 0:
            self._interval.pop(key, None)
        else:
            self._interval[key] = math.inf if interval_us < 0 else interval_us * 1e-6

    def _data_stream(self, message: M.MAVLink_message, peer: Peer) -> None:
        group = message.req_stream_id
        if group == M.MAV_DATA_STREAM_ALL:
            ids = tuple(i for i in self.streamed if i != M.MAVLINK_MSG_ID_HEARTBEAT)
        else:
            ids = tuple(i for i in STREAM_GROUPS.get(group, ()) if i in self.streamed)
        on = message.start_stop and message.req_message_rate > 0
        for msg_id in ids:
            self._set_interval(peer, msg_id, 1e6 / message.req_message_rate if on else -1)


def _int_param(value: float) -> int | None:
    if not math.isfinite(value) or value < 0 or value != int(value) or value > 0xFFFFFF:
        return None
    return int(value)

"""MAVLink endpoints: what a vehicle's autopilot and a controller put on and take off the link.

A vehicle emits HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE and (given a home) GLOBAL_POSITION_INT and
obeys SET_POSITION_TARGET_LOCAL_NED addressed to it, from its configured controllers only (and, with
a signature check, only signed ones). A setpoint's time_boot_ms is the time of the telemetry it
answers (as every rvz controller sends it): one stamped ahead of the vehicle's clock or not newer
than the last obeyed is refused; one answering earlier telemetry than the latest is obeyed but
counted late. A controller emits HEARTBEAT and SET_POSITION_TARGET_LOCAL_NED, announces the start of
the UAV's descent with a STATUSTEXT, and keeps the last LOCAL_POSITION_NED of each vehicle, which is
all it knows of them.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.control.base import Command, Controller
from rvzcli.core import frames
from rvzcli.core.signals import Setpoint, SetpointKind, Telemetry, Vec3, VehicleKind
from rvzcli.onboard.vehicle import Vehicle

# type_mask bits set mean "ignore": the UAV takes afx/afy/afz, the UGV vx/vy/vz (NOTES section 2).
TYPE_MASK = {SetpointKind.ACCELERATION: 3135, SetpointKind.VELOCITY: 3527}
MAV_TYPE = {VehicleKind.UAV: mavlink2.MAV_TYPE_QUADROTOR, VehicleKind.UGV: mavlink2.MAV_TYPE_GROUND_ROVER}
VEHICLE_COMPONENT = mavlink2.MAV_COMP_ID_AUTOPILOT1
CONTROLLER_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER


SignatureCheck = Callable[[mavlink2.MAVLink_message], "str | None"]
"""Returns why a received packet's MAVLink 2 signature is not acceptable, or None (rvzcli.link.signing)."""

REFUSAL_REASONS = ("unsigned", "bad signature", "replayed signature", "unknown source", "unsupported frame",
                   "unsupported type_mask", "non-finite value", "stamped ahead of the vehicle", "out of order")
"""Every reason a vehicle refuses a setpoint addressed to it, in the order they are checked."""

# STATUSTEXT a controller sends once, in the tick its descent PD switches to the landing altitude
DESCENT_STARTED_TEXT = "rvz: descent started"


def pack(mav: mavlink2.MAVLink, message: mavlink2.MAVLink_message) -> bytes:
    """`message` as a packet from `mav`'s system and component, numbered with `mav`'s sequence number,
    which then advances (mod 256), as pymavlink's MAVLink.send does: ground stations count lost
    packets from the gaps. (`message.pack(mav)` alone would leave every packet at 0.)"""
    packet = message.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return packet


def time_boot_ms(time_s: float) -> int:
    return round(time_s * 1000.0) & 0xFFFFFFFF


def _int16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


def global_position_int_fields(t: Telemetry, yaw_ned_rad: float, home: frames.Geodetic
                               ) -> tuple[int, int, int, int, int, int, int, int]:
    """lat, lon [degE7], alt AMSL and relative_alt [mm], vx, vy, vz NED [cm/s], hdg [cdeg]."""
    point = frames.enu_to_geodetic(t.position_m, home)
    vn, ve, vd = frames.enu_to_ned(t.velocity_m_s)
    return (round(point.latitude_deg * 1e7), round(point.longitude_deg * 1e7),
            round(point.altitude_m * 1000.0), round((point.altitude_m - home.altitude_m) * 1000.0),
            _int16(vn * 100.0), _int16(ve * 100.0), _int16(vd * 100.0),
            round(math.degrees(yaw_ned_rad) * 100.0) % 36000)


class VehicleEndpoint:
    """A vehicle's autopilot link: telemetry out, setpoints in."""

    def __init__(
        self, vehicle: Vehicle, system_id: int, controllers: Iterable[int] | None = None,
        signature_check: SignatureCheck | None = None,

        home: frames.Geodetic | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.home = home  # the paper frame's origin on the Earth; None: no GLOBAL_POSITION_INT
        self.system_id = system_id
        self.allowed_sources = frozenset(controllers) if controllers is not None else None
        self.signature_check = signature_check
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=VEHICLE_COMPONENT)
        self.wants = frozenset({mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED})
        self.setpoints_accepted = 0
        self.setpoints_rejected: Counter[str] = Counter()
        self.setpoints_late = 0  # obeyed, but answering telemetry older than the latest sent
        self.clock_ms: int | None = None  # time_boot_ms of the latest telemetry sent
        self.last_setpoint_ms: int | None = None
        self.last_setpoint: Setpoint | None = None

    def telemetry_packets(self, time_s: float, heartbeat: bool) -> list[bytes]:
        t = self.vehicle.telemetry(time_s)
        ms = time_boot_ms(time_s)
        self.clock_ms = ms
        x, y, z = frames.enu_to_ned(t.position_m)
        vx, vy, vz = frames.enu_to_ned(t.velocity_m_s)
        roll, pitch, yaw = frames.attitude_enu_to_ned(t.roll_rad, t.pitch_rad, t.yaw_rad)
        mav = self.mav
        packets = []
        if heartbeat:
            packets.append(self.heartbeat_packet())
        packets.append(pack(mav, mav.local_position_ned_encode(ms, x, y, z, vx, vy, vz)))
        packets.append(pack(mav, mav.attitude_encode(ms, roll, pitch, yaw, 0.0, 0.0, 0.0)))
        if self.home is not None:
            packets.append(pack(mav, mav.global_position_int_encode(
                ms, *global_position_int_fields(t, yaw, self.home))))
        return packets

    def heartbeat_packet(self, state: int = mavlink2.MAV_STATE_ACTIVE) -> bytes:
        return pack(self.mav, self.mav.heartbeat_encode(
            MAV_TYPE[self.vehicle.kind], mavlink2.MAV_AUTOPILOT_GENERIC,
            mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, 0, state,
        ))

    def receive(self, message: mavlink2.MAVLink_message) -> None:
        if message.get_msgId() != mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            return
        if message.target_system != self.system_id:
            return
        reason = self._refusal(message)
        if reason is not None:
            self.setpoints_rejected[reason] += 1
            return
        setpoint = Setpoint(self.vehicle.accepts, self._vector(message))
        self.vehicle.hold(setpoint)
        self.setpoints_accepted += 1
        self.last_setpoint, self.last_setpoint_ms = setpoint, message.time_boot_ms
        if self.clock_ms is not None and message.time_boot_ms < self.clock_ms:
            self.setpoints_late += 1

    def _vector(self, message: mavlink2.MAVLink_message) -> Vec3:
        if self.vehicle.accepts is SetpointKind.ACCELERATION:
            return frames.ned_to_enu((message.afx, message.afy, message.afz))
        return frames.ned_to_enu((message.vx, message.vy, message.vz))

    def _refusal(self, message: mavlink2.MAVLink_message) -> str | None:
        if self.signature_check is not None and (reason := self.signature_check(message)) is not None:
            return reason
        if self.allowed_sources is not None and message.get_srcSystem() not in self.allowed_sources:
            return "unknown source"
        if message.coordinate_frame != mavlink2.MAV_FRAME_LOCAL_NED:
            return "unsupported frame"
        if message.type_mask != TYPE_MASK[self.vehicle.accepts]:
            return "unsupported type_mask"
        if not all(map(math.isfinite, self._vector(message))):
            return "non-finite value"
        if self.clock_ms is not None and message.time_boot_ms > self.clock_ms:
            return "stamped ahead of the vehicle"
        if self.last_setpoint_ms is not None and message.time_boot_ms <= self.last_setpoint_ms:
            return "out of order"
        return None


class ControllerEndpoint:
    """A controller's link: telemetry in (its whole knowledge of the vehicles), setpoints out."""

    def __init__(self, controller: Controller, vehicle_ids: Iterable[int]) -> None:
        self.controller = controller
        self.system_id = controller.system_id
        self.vehicle_ids = frozenset(vehicle_ids)
        self.mav = mavlink2.MAVLink(None, srcSystem=self.system_id, srcComponent=CONTROLLER_COMPONENT)
        self.wants = frozenset({mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED})
        self.known: dict[int, Telemetry] = {}
        self.descent_announced = False

    def receive(self, message: mavlink2.MAVLink_message) -> None:
        if message.get_msgId() != mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return
        source = message.get_srcSystem()
        if source not in self.vehicle_ids:
            return
        self.known[source] = Telemetry(
            time_s=message.time_boot_ms / 1000.0,
            position_m=frames.ned_to_enu((message.x, message.y, message.z)),
            velocity_m_s=frames.ned_to_enu((message.vx, message.vy, message.vz)),
        )

    def heartbeat_packet(self) -> bytes:
        return pack(self.mav, self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE,
        ))

    def command_packets(self, commands: Iterable[Command], time_s: float) -> list[bytes]:
        ms = time_boot_ms(time_s)
        packets = []
        for command in commands:
            north, east, down = frames.enu_to_ned(command.total)
            vel = acc = (0.0, 0.0, 0.0)
            if command.kind is SetpointKind.ACCELERATION:
                acc = (north, east, down)
            else:
                vel = (north, east, down)
            packets.append(pack(self.mav, self.mav.set_position_target_local_ned_encode(
                ms, command.target_system, VEHICLE_COMPONENT, mavlink2.MAV_FRAME_LOCAL_NED,
                TYPE_MASK[command.kind], 0.0, 0.0, 0.0, *vel, *acc, 0.0, 0.0,
            )))
        if not self.descent_announced and self.controller.descent_started_s is not None:
            self.descent_announced = True
            packets.append(pack(self.mav, self.mav.statustext_encode(
                mavlink2.MAV_SEVERITY_NOTICE, DESCENT_STARTED_TEXT.encode())))
        return packets

"""`rvz fly`: rvz's controllers as offboard software for vehicles beyond the process (rvz serve, PX4,
ArduPilot, or any MAVLink vehicle that takes SET_POSITION_TARGET_LOCAL_NED).

The controllers are the in-process ones, run by the engine's own turn (rvzcli.engine.loop
`controllers_turn`, the plug-in's `update` over the engine's arrays): each vehicle's
LOCAL_POSITION_NED goes, decoded once by the engine (tick.deliver_local_position), into the `known`
rows of the controllers that hear it; once every vehicle has reported anew, the controllers take
their turn at the vehicles' time and their packets (setpoints, heartbeats, the descent's
STATUSTEXT) go to the vehicles. A setpoint is stamped with the telemetry it answers, so
`rvz serve --mode lockstep` runs in lock-step with it.

The flight: wait for both vehicles' HEARTBEAT and position; check readiness (SYS_STATUS pre-arm
health where it is reported, HOME_POSITION for px4 / ardupilot vehicles); stream setpoints from the
first report; arm; switch to OFFBOARD (PX4) or GUIDED (ArduPilot) once setpoints have streamed;
fly; when the UAV reports it has landed (EXTENDED_SYS_STATE on ground, or disarmed), disarm the
UGV. Safety: Ctrl-C, a vehicle silent for `lost_after_s` of wall clock, one outside the geofence
or faster than the speed limit, a vehicle leaving OFFBOARD / GUIDED, the time limit: every vehicle
is switched to hold and the flight ends with FlightAborted (non-zero exit). Every COMMAND_ACK
that is not ACCEPTED is printed in one line with its result by name. A generic vehicle (rvz's
own autopilot without modes) is flown without arming or mode changes.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from rvzcli.config.experiment import Experiment
from rvzcli.control import registry
from rvzcli.control.base import Known
from rvzcli.core.csvfiles import write_rows
from rvzcli.core.errors import RvzError
from rvzcli.engine import tick as T
from rvzcli.engine.layout import ControllerInts, GlobalInts
from rvzcli.engine.loop import EngineRun, controllers_turn
from rvzcli.link.tlog import TlogWriter
from rvzcli.live.udp import Framer, UdpPort

TICKS_PER_BUFFER = 64  # controller turns the engine's packet buffer could hold (it is emptied every turn)
FLIGHT_AUTOPILOTS = (M.MAV_AUTOPILOT_PX4, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
ARM, SET_MODE, REQUEST = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_REQUEST_MESSAGE
STREAM_TURNS = 5  # setpoints streamed before asking for OFFBOARD (PX4 wants more than 2 Hz)


class FlightAborted(RvzError):
    """The flight ended without a landing: the vehicles were told to hold."""


@dataclass(frozen=True, slots=True)
class FlyOptions:
    connect_timeout_s: float = 30.0  # wall clock: both vehicles' heartbeat and position
    command_timeout_s: float = 1.0  # wall clock per try of a command; 3 tries
    lost_after_s: float = 3.0  # wall clock without a packet from a vehicle
    geofence_m: float | None = None  # |x|, |y|, |z| bound (paper frame); None: [sim] divergence_distance_m
    speed_limit_m_s: float = 20.0


def _name(enum: str, value: int) -> str:
    entry = M.enums[enum].get(value)
    return entry.name if entry is not None else f"{enum} {value}"


@dataclass
class Remote:
    """One vehicle as the flight knows it: its port and what it last reported."""

    name: str  # "uav" / "ugv" (with the pair number when there are several)
    system_id: int
    index: int  # the engine's vehicle index
    port: UdpPort
    mav: M.MAVLink  # encodes the flight's commands to it (as the controller that commands it)
    heartbeat: M.MAVLink_heartbeat_message | None = None
    position_ms: int = -1  # time_boot_ms of its latest LOCAL_POSITION_NED
    turn_ms: int = -1  # ... at the controllers' latest turn
    armable: bool = True
    home: bool = False
    landed_state: int = M.MAV_LANDED_STATE_UNDEFINED
    heard_wall_s: float = 0.0
    confirmed: bool = False  # its HEARTBEAT has shown OFFBOARD / GUIDED since the switch
    pending: dict[int, tuple[bytes, float, int]] = field(default_factory=dict)  # command: packet, sent, tries

    @property
    def modes(self) -> bool:
        """Whether it has PX4's or ArduPilot's arming and modes."""
        return self.heartbeat is not None and self.heartbeat.autopilot in FLIGHT_AUTOPILOTS

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode_name(self) -> str:
        return mavutil.mode_string_v10(self.heartbeat) if self.heartbeat is not None else "?"

    def follow_mode(self) -> tuple[float, float, float]:
        """DO_SET_MODE's params 1-3 for OFFBOARD / GUIDED."""
        assert self.heartbeat is not None
        if self.heartbeat.autopilot == M.MAV_AUTOPILOT_PX4:
            return tuple(float(x) for x in mavutil.px4_map["OFFBOARD"])  # type: ignore[return-value]
        return float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(self._apm("GUIDED")), 0.0

    def hold_mode(self) -> tuple[float, float, float]:
        assert self.heartbeat is not None
        if self.heartbeat.autopilot == M.MAV_AUTOPILOT_PX4:
            return tuple(float(x) for x in mavutil.px4_map["LOITER"])  # type: ignore[return-value]
        return float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(self._apm("LOITER" if self._copter() else "HOLD")), 0.0

    def following(self) -> bool:
        return self.mode_name() in ("OFFBOARD", "GUIDED")

    def _copter(self) -> bool:
        return self.heartbeat is not None and self.heartbeat.type != M.MAV_TYPE_GROUND_ROVER

    def _apm(self, mode: str) -> int:
        assert self.heartbeat is not None
        return int(mavutil.mode_mapping_byname(self.heartbeat.type)[mode])


class Flight:
    """One flight of an experiment's pair(s) by a controller plug-in over the vehicles' links."""

    def __init__(self, exp: Experiment, controller: str, ports: dict[int, UdpPort], options: FlyOptions,
                 tlog: TlogWriter | None, say: Callable[[str], None], clock: Callable[[], float] = time.monotonic):
        """`ports`: each vehicle's link, by system id (the same port may serve several)."""
        self.exp, self.options, self.tlog, self.say, self.clock = exp, options, tlog, say, clock
        self.plugin = registry.get(controller)
        self.run = EngineRun(exp, self.plugin, None, TICKS_PER_BUFFER, keep_packets=True)
        w = self.run.world
        self.tick_s = exp.substeps_per_tick * exp.sim.step_s
        self.remotes: dict[int, Remote] = {}
        for v in self.run.vehicles:
            sender = next(int(w.ci[c, ControllerInts.system_id]) for c in range(w.ci.shape[0])
                          if v.index in w.targets[c, :w.ci[c, ControllerInts.n_commands]])
            mav = M.MAVLink(None, srcSystem=sender, srcComponent=M.MAV_COMP_ID_ONBOARD_COMPUTER)
            name = v.name + (str(v.pair + 1) if len(exp.pairs) > 1 else "")
            self.remotes[v.system_id] = Remote(name, v.system_id, v.index, ports[v.system_id], mav)
        self.ports = list({id(p): p for p in ports.values()}.values())
        self.framer, self.parser = Framer(), M.MAVLink(None)
        self.fence = options.geofence_m if options.geofence_m is not None else exp.sim.divergence_distance_m
        self.phase = "connect"
        self.turns = self.setpoints_sent = self.packets_in = self.refusals = 0
        self.offboard_s = self.landing_s = math.nan
        self.outcome = ""

    # ------------------------------------------------------------------------------ the link

    def _stamp(self) -> int:
        latest = max((r.position_ms for r in self.remotes.values()), default=0)
        return T.tlog_stamp(self.run.world, max(latest, 0) / 1000.0)

    def _send(self, remote: Remote, packet: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(self._stamp(), packet)
        for peer in remote.port.peers:
            remote.port.send(packet, peer)

    def command(self, remote: Remote, command: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0,
                p7: float = 0.0) -> None:
        """COMMAND_LONG to `remote`, retried until its COMMAND_ACK comes (3 tries)."""
        mav = remote.mav
        packet = mav.command_long_encode(remote.system_id, 1, command, 0, p1, p2, p3, 0, 0, 0, p7).pack(mav)
        remote.pending[command] = (packet, self.clock(), 1)
        self._send(remote, packet)

    def _retry(self) -> None:
        now = self.clock()
        for remote in self.remotes.values():
            for command, (packet, sent, tries) in list(remote.pending.items()):
                if now - sent < self.options.command_timeout_s:
                    continue
                if tries >= 3:
                    raise self.abort(f"{remote.name.upper()} did not answer {_name('MAV_CMD', command)} (3 tries)")
                remote.pending[command] = (packet, now, tries + 1)
                self._send(remote, packet)

    def _receive(self, timeout_s: float) -> None:
        ready, _, _ = select.select([p.sock for p in self.ports], [], [], max(timeout_s, 0.0))
        for port in self.ports:
            if port.sock not in ready:
                continue
            for data, _peer in port.receive(0.0):
                for piece in self.framer.split(data):
                    if piece.message is not None and piece.message.get_srcSystem() in self.remotes:
                        self._handle(piece.data, piece.message)

    def _handle(self, packet: bytes, m: M.MAVLink_message) -> None:
        remote = self.remotes[m.get_srcSystem()]
        if m.get_srcComponent() != 1:
            return
        self.packets_in += 1
        remote.heard_wall_s = self.clock()
        if self.tlog is not None:
            self.tlog.write(self._stamp(), packet)
        kind = m.get_type()
        if kind == "HEARTBEAT":
            remote.heartbeat = m
        elif kind == "LOCAL_POSITION_NED":
            w = self.run.world
            w.pkt[:len(packet)] = bytearray(packet)
            T.deliver_local_position(w, len(packet))
            remote.position_ms = int(m.time_boot_ms)
        elif kind == "SYS_STATUS" and m.onboard_control_sensors_present & M.MAV_SYS_STATUS_PREARM_CHECK:
            remote.armable = bool(m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        elif kind == "HOME_POSITION":
            remote.home = True
        elif kind == "EXTENDED_SYS_STATE":
            remote.landed_state = int(m.landed_state)
        elif kind == "COMMAND_ACK" and m.target_system == remote.mav.srcSystem:
            self._ack(remote, int(m.command), int(m.result))

    def _ack(self, remote: Remote, command: int, result: int) -> None:
        if command not in remote.pending or result == M.MAV_RESULT_IN_PROGRESS:
            return
        del remote.pending[command]
        if result != M.MAV_RESULT_ACCEPTED:
            self.refusals += 1
            self.say(f"{remote.name.upper()} (system {remote.system_id}) refused {_name('MAV_CMD', command)}: "
                     f"{_name('MAV_RESULT', result)}")
            if self.phase != "holding":
                raise self.abort(f"{remote.name.upper()} refused {_name('MAV_CMD', command)}: "
                                 f"{_name('MAV_RESULT', result)}")

    # --------------------------------------------------------------------------- the controllers

    def _turn(self) -> None:
        """The controllers' turn once every vehicle has reported anew: their packets to the vehicles."""
        w, remotes = self.run.world, self.remotes.values()
        ms = max(r.position_ms for r in remotes)
        k = round(ms / 1000.0 / self.tick_s)
        start = int(w.gi[GlobalInts.tlog_bytes])
        controllers_turn(self.run, k)
        data = w.tbuf[start:w.gi[GlobalInts.tlog_bytes]].tobytes()
        w.gi[GlobalInts.tlog_bytes] = w.gi[GlobalInts.tlog_records] = 0
        i = 0
        while i < len(data):
            length = data[i + 9] + 12 + (13 if data[i + 10] & 1 else 0)
            packet = data[i + 8:i + 8 + length]
            i += 8 + length
            m = self.parser.decode(bytearray(packet))
            target = getattr(m, "target_system", 0)
            for remote in remotes:
                if target in (0, remote.system_id):
                    self._send(remote, packet)
            self.setpoints_sent += m.get_msgId() == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED
        for r in remotes:
            r.turn_ms = r.position_ms
        self.turns += 1

    def _check_limits(self) -> None:
        w = self.run.world
        for remote in self.remotes.values():
            rows = [w.known[c, s] for c in range(w.ci.shape[0]) for s in range(w.ci[c, ControllerInts.n_heard])
                    if w.heard[c, s] == remote.index]
            if not rows:
                continue
            k = rows[0]
            x, y, z = k[Known.x_m], k[Known.y_m], k[Known.z_m]
            if max(abs(x), abs(y), abs(z)) > self.fence:
                raise self.abort(f"{remote.name.upper()} left the geofence (|x|, |y|, |z| <= {self.fence:g} m) at "
                                 f"({x:.2f}, {y:.2f}, {z:.2f})")
            speed = math.sqrt(k[Known.vx_m_s] ** 2 + k[Known.vy_m_s] ** 2 + k[Known.vz_m_s] ** 2)
            if speed > self.options.speed_limit_m_s:
                raise self.abort(f"{remote.name.upper()} exceeded the speed limit: {speed:.2f} m/s > "
                                 f"{self.options.speed_limit_m_s:g} m/s")

    # ------------------------------------------------------------------------------ the phases

    def _progress(self) -> None:
        """Move the flight on by what the vehicles have reported."""
        remotes = list(self.remotes.values())
        if self.phase == "connect":
            if all(r.heartbeat is not None and r.position_ms >= 0 for r in remotes):
                self.phase = "ready"
                for r in remotes:
                    if r.modes and not r.home:
                        self.command(r, REQUEST, float(M.MAVLINK_MSG_ID_HOME_POSITION))
                self.say("heard " + ", ".join(f"{r.name.upper()} (system {r.system_id}, {r.mode_name()}, "
                                             f"{'armed' if r.armed else 'disarmed'})" for r in remotes))
            return
        if self.phase == "ready" and all(not r.pending and (r.home or not r.modes) for r in remotes):
            for r in remotes:
                if not r.armable:
                    self.say(f"{r.name.upper()} reports its pre-arm checks failing (SYS_STATUS); arming anyway")
                if r.modes:
                    self.command(r, ARM, 1.0)
            self.phase = "arming"
        elif self.phase == "arming" and not any(r.pending for r in remotes) and self.turns >= STREAM_TURNS:
            for r in remotes:
                if r.modes:
                    self.command(r, SET_MODE, *r.follow_mode())
            self.phase = "switching"
        elif self.phase == "switching" and not any(r.pending for r in remotes):
            self.phase = "flying"
            self.offboard_s = max(r.position_ms for r in remotes) / 1000.0
            self.say(f"flying from t = {self.offboard_s:.2f} s (vehicle time)")
        elif self.phase == "flying":
            self._flying(remotes)

    def _flying(self, remotes: list[Remote]) -> None:
        uavs = [r for r in remotes if r.name.startswith("uav")]
        if all(r.landed_state == M.MAV_LANDED_STATE_ON_GROUND or (r.modes and not r.armed) for r in uavs):
            self.landing_s = max(r.position_ms for r in remotes) / 1000.0
            self.phase = "landed"
            for r in remotes:
                if r.modes and r.armed and not r.name.startswith("uav"):
                    self.command(r, ARM, 0.0)
            return
        for r in remotes:
            if r.modes and r.following():
                r.confirmed = True
            elif r.modes and r.confirmed:
                wanted = "OFFBOARD" if r.heartbeat is not None and r.heartbeat.autopilot == M.MAV_AUTOPILOT_PX4 \
                    else "GUIDED"
                raise self.abort(f"{r.name.upper()} left {wanted} (now {r.mode_name()})")
        self._check_limits()

    def abort(self, why: str) -> FlightAborted:
        """Every vehicle with modes to hold; the error to raise."""
        self.phase = "holding"
        for r in self.remotes.values():
            if r.modes:
                r.pending.clear()
                packet = r.mav.command_long_encode(r.system_id, 1, SET_MODE, 0, *r.hold_mode(), 0, 0, 0, 0).pack(r.mav)
                self._send(r, packet)
        self.outcome = f"aborted: {why}"
        return FlightAborted(f"flight aborted, vehicles told to hold: {why}")

    # ------------------------------------------------------------------------------- the loop

    def fly(self) -> None:
        """Until the UAV(s) have landed (and the UGVs disarmed), or FlightAborted."""
        start = last_hello = self.clock()
        try:
            while True:
                now = self.clock()
                if self.phase == "connect" and (now - last_hello >= 1.0 or now == start):
                    self._hello()
                    last_hello = now
                if self.phase == "connect" and now - start > self.options.connect_timeout_s:
                    missing = [r.name.upper() for r in self.remotes.values()
                               if r.heartbeat is None or r.position_ms < 0]
                    raise FlightAborted(f"no HEARTBEAT and LOCAL_POSITION_NED from {', '.join(missing)} within "
                                        f"{self.options.connect_timeout_s:g} s")
                self._receive(0.05)
                self._powered_off()
                if self.phase == "done":
                    return
                if self.phase != "connect":
                    self._lost(now)
                self._retry()
                remotes = self.remotes.values()
                if all(r.position_ms > r.turn_ms for r in remotes):
                    self._turn()
                    if max(r.position_ms for r in remotes) / 1000.0 > self.exp.sim.duration_s:
                        raise self.abort(f"no landing by t = {self.exp.sim.duration_s:g} s ([sim] duration_s)")
                self._progress()
                if self.phase == "landed" and not any(r.pending for r in remotes):
                    self.outcome = "landed"
                    return
        except KeyboardInterrupt:
            raise self.abort("interrupted (Ctrl-C)") from None

    def _hello(self) -> None:
        for r in self.remotes.values():
            self._send(r, r.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 M.MAV_STATE_ACTIVE).pack(r.mav))

    def _lost(self, now: float) -> None:
        for r in self.remotes.values():
            if now - r.heard_wall_s > self.options.lost_after_s:
                raise self.abort(f"lost {r.name.upper()}: nothing heard for {self.options.lost_after_s:g} s")

    def _powered_off(self) -> None:
        """rvz serve ends its run (MAV_STATE_POWEROFF) when the UAV has landed: the flight is over."""
        off = [r for r in self.remotes.values()
               if r.heartbeat is not None and r.heartbeat.system_status == M.MAV_STATE_POWEROFF]
        if not off:
            return
        if self.phase in ("flying", "landed"):
            if math.isnan(self.landing_s):
                self.landing_s = max(r.position_ms for r in self.remotes.values()) / 1000.0
            self.outcome, self.phase = "landed", "done"
            return
        raise FlightAborted(f"{off[0].name.upper()} powered off before the flight began")

    # ----------------------------------------------------------------------------- the report

    def metric_rows(self) -> list[tuple[str, object, str, str]]:
        return [
            ("experiment", self.exp.name, "", "experiment name"),
            ("controller", self.plugin.name, "", "rendezvous controller (in this process: rvz fly)"),
            ("outcome", self.outcome or "unfinished", "", "landed, or why the flight was aborted"),
            ("offboard_start_s", self.offboard_s, "s", "vehicle time when every vehicle followed the setpoints"),
            ("landing_time_s", self.landing_s, "s", "vehicle time of the report that the UAV had landed"),
            ("controller_turns", self.turns, "", "controller updates (one per round of vehicle reports)"),
            ("setpoints_sent", self.setpoints_sent, "", "SET_POSITION_TARGET_LOCAL_NED sent to the vehicles"),
            ("packets_in", self.packets_in, "", "packets received from the vehicles' autopilots"),
            ("refusals", self.refusals, "", "COMMAND_ACK results other than MAV_RESULT_ACCEPTED"),
            *((f"autopilot_{r.name}", _name("MAV_AUTOPILOT", r.heartbeat.autopilot) if r.heartbeat else "unknown",
               "", f"the {r.name.upper()}'s HEARTBEAT autopilot") for r in self.remotes.values()),
        ]

    def write_metrics(self, run_dir: Path) -> None:
        write_rows(("metric", "value", "unit", "description"), self.metric_rows(), run_dir / "metrics.csv")

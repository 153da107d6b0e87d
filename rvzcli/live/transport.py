"""A run's MAVLink link carried beyond the process over UDP.

Two uses, one transport (plugged into `sim.simulate` as its `Transport`):

- live streaming (`rvz simulate --link`): the in-process controllers fly the vehicles as always;
  every packet the vehicles send also goes to the UDP peers, paced to real time (or `speed` times
  it), and the vehicles answer what ground stations ask (rvzcli.live.services);
- external controllers (`rvz serve`): no controller in the process; the peers receive the
  vehicles' telemetry and send SET_POSITION_TARGET_LOCAL_NED, which the vehicles check (source,
  signature, frame, values, time order) and obey, from one source per vehicle (rvzcli.live.ownership).
  In lock-step the simulated time advances only once each vehicle's controller has answered the tick,
  lost packets recovered by resending the tick (rvzcli.live.lockstep: deterministic whatever the
  machine's speed or the link's losses); in real time each tick lasts 1 / rate_hz of wall-clock time
  divided by `speed`, and an answer that misses its tick is applied at the next one and counted late.
  A vehicle whose setpoints stop holds after `[link] lost_link_timeout_s` (rvzcli.onboard.failsafe).

However the run ends (done, a signal: rvzcli.core.interrupts, a failure) the peers are told: a
STATUSTEXT, then MAV_STATE_POWEROFF heartbeats. Peers silent for `peer_timeout_s` are no longer sent to.

Every packet that crosses the UDP link in either direction goes into the run's tlog, stamped with the
simulated time it was handled at; of what is received, only whole, CRC-checked packets of known
messages (`TlogIntake`): garbage is counted by reason and never written, so it cannot make a
neighbouring packet unreadable in the log. Nothing here runs, or changes a byte, when no --link is given.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.config.experiment import Experiment
from rvzcli.core import interrupts
from rvzcli.core.errors import RvzError
from rvzcli.core.signals import VehicleKind
from rvzcli.engine import tick as T
from rvzcli.engine.layout import CONTROLLER_LOST, GlobalInts, Globals
from rvzcli.engine.loop import EngineRun
from rvzcli.engine.metrics import Termination
from rvzcli.engine.results import VehicleStats, vehicle_stats
from rvzcli.engine.world import VEHICLE_COMPONENT
from rvzcli.link.signing import SignatureCheck
from rvzcli.live.lockstep import LockStep
from rvzcli.live.ownership import Owners, describe, source_of
from rvzcli.live.pacing import Pacing
from rvzcli.live.services import VehicleServices
from rvzcli.live.udp import Direction, Framed, Framer, Peer, UdpPort, is_unknown
from rvzcli.onboard import flight_modes
from rvzcli.onboard.state import REFUSAL_REASONS, VehicleInts

GOODBYE_REPEATS = 5  # the end-of-run POWEROFF heartbeat is sent this many times, ...
GOODBYE_GAP_S = 0.02  # ... this far apart (wall clock): one lost datagram does not leave a peer waiting


class LinkError(RvzError):
    pass


@dataclass(frozen=True, slots=True)
class LiveOptions:
    pacing: Pacing = Pacing.REALTIME
    speed: float = 1.0  # simulated seconds per wall-clock second in real time; math.inf: no pacing
    answer_timeout_s: float = 2.0  # lock-step: wall-clock wait for a tick's answers before a controller is lost
    connect_timeout_s: float = 60.0  # udpin: wait for a first peer; lock-step: for a first answer
    signing_key: bytes | None = None  # external controllers: obey only setpoints signed with it
    retry_interval_s: float = 0.01  # lock-step: resend a tick's telemetry after this long without its answers
    lost_limit_s: float = 10.0  # lock-step: simulated seconds a lost controller may stay silent (then the run ends)
    peer_timeout_s: float = 5.0  # udpin: a peer silent this long (wall clock) is no longer sent to

    def describe(self) -> str:
        if self.pacing is Pacing.LOCKSTEP:
            return "lock-step"
        return "as fast as possible" if math.isinf(self.speed) else f"real time x{self.speed:g}"


def time_boot_ms(time_s: float) -> int:
    return round(time_s * 1000.0) & 0xFFFFFFFF


def message_id(packet: bytes) -> int:
    """The message id in a MAVLink 2 (0xFD) or MAVLink 1 (0xFE) packet header."""
    if packet[0] == mavlink2.PROTOCOL_MARKER_V2:
        return packet[7] | packet[8] << 8 | packet[9] << 16
    return packet[5]


INTAKE_REASONS = ("empty datagram", "not MAVLink", "bad CRC or cut short", "unknown message id",
                  "invalid incompat flags")


class TlogIntake:
    """Decides whether a piece of a received datagram may enter the tlog: only a whole packet whose
    CRC was checked (a message id the dialect knows) with valid MAVLink 2 flags. Everything else is
    counted by reason (`refused`)."""

    def __init__(self) -> None:
        self.refused: Counter[str] = Counter()

    def admit(self, piece: Framed) -> bool:
        reason = self.reason(piece)
        if reason is not None:
            self.refused[reason] += 1
        return reason is None

    def empty_datagram(self) -> None:
        self.refused["empty datagram"] += 1

    @staticmethod
    def reason(piece: Framed) -> str | None:
        """Why `piece` may not be logged, or None if it may."""
        data = piece.data
        if piece.message is None:
            magic = data[0] in (mavlink2.PROTOCOL_MARKER_V1, mavlink2.PROTOCOL_MARKER_V2)
            return "bad CRC or cut short" if magic else "not MAVLink"
        if is_unknown(piece.message):
            return "unknown message id"
        if data[0] == mavlink2.PROTOCOL_MARKER_V2 and data[2] & ~mavlink2.MAVLINK_IFLAG_SIGNED:
            return "invalid incompat flags"
        return None


MAX_LATE_S = 0.25  # real time: a tick this late (wall seconds) is a stall; the run slips rather than races


class EngineFlight:
    """A px4 / ardupilot engine vehicle's arming and modes, as its live services reach them: each
    command is carried out by the engine's own rule (rvzcli.onboard.flight_modes) on its row."""

    def __init__(self, run: EngineRun, index: int) -> None:
        self.run, self.index = run, index
        home = run.exp.home
        self.home = (round(home.latitude_deg * 1e7), round(home.longitude_deg * 1e7), round(home.altitude_m * 1000))
        # The rules compiled (or loaded from the cache) now, on scratch copies of the row: compiling them at
        # the first command would stall a real-time run for seconds, and the pacer would then race to catch up.
        vf, vi = (row.copy() for row in self._rows())  # type: ignore[attr-defined]
        flight_modes.command(vf, vi, 0.0, -1, 0.0, 0.0, 0.0)
        flight_modes.set_mode(vf, vi, 0.0, 0, 0, 0)

    def _rows(self) -> tuple[object, object]:
        w = self.run.world
        return w.vf[self.index], w.vi[self.index]

    def command(self, command: int, p1: float, p2: float, p3: float, time_s: float) -> int:
        vf, vi = self._rows()
        return int(flight_modes.command(vf, vi, time_s, command, p1, p2, p3))

    def set_mode(self, base_mode: int, custom_mode: int, time_s: float) -> int:
        vf, vi = self._rows()
        if int(vi[VehicleInts.autopilot]) == flight_modes.PX4:  # main mode << 16 | sub mode << 24
            return int(flight_modes.set_mode(vf, vi, time_s, base_mode, custom_mode >> 16 & 0xFF, custom_mode >> 24))
        return int(flight_modes.set_mode(vf, vi, time_s, base_mode, custom_mode, 0))

    @property
    def landed_state(self) -> int:
        return int(self.run.world.vi[self.index, VehicleInts.landed_state])

    @property
    def armable(self) -> bool:
        return bool(self.run.world.vi[self.index, VehicleInts.prearm_ok])


class EngineVehicleLink:
    """One engine vehicle as its live services see it: pymavlink packs their answers, with the
    sequence numbers the engine keeps for the vehicle, so a ground station sees one numbered stream."""

    def __init__(self, run: EngineRun, index: int) -> None:
        vehicle = run.vehicles[index]
        self.run, self.index = run, index
        self.system_id = vehicle.system_id
        self.kind = VehicleKind.UAV if vehicle.name == "uav" else VehicleKind.UGV
        self.mav = mavlink2.MAVLink(None, srcSystem=vehicle.system_id, srcComponent=VEHICLE_COMPONENT)
        self._latest: dict[int, bytes] = {}
        self._parser = mavlink2.MAVLink(None)
        generic = run.world.vi[index, VehicleInts.autopilot] == flight_modes.GENERIC
        self.flight = None if generic else EngineFlight(run, index)

    def pack(self, message: mavlink2.MAVLink_message) -> bytes:
        self.mav.seq = self.run.next_seq(self.index)
        return message.pack(self.mav)

    def saw(self, packet: bytes) -> None:
        self._latest[message_id(packet)] = packet

    def latest(self, msg_id: int) -> bytes | None:
        packet = self._latest.get(msg_id)
        if packet is None:
            return None
        return self.pack(self._parser.decode(bytearray(packet)))


class LiveTransport:
    """The UDP side of a run: forwarding, pacing, answering, and (external) setpoint intake."""

    def __init__(self, exp: Experiment, port: UdpPort, options: LiveOptions, external: bool,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.exp, self.port, self.options, self.external, self.clock = exp, port, options, external, clock
        self.tick_s = exp.substeps_per_tick * exp.sim.step_s
        self.framer = Framer()
        self.run: EngineRun | None = None
        self.links: dict[int, EngineVehicleLink] = {}  # by system id
        self.intake = TlogIntake()
        self.services: dict[int, VehicleServices] = {}
        self.signature_check: SignatureCheck | None = None
        self.lockstep: LockStep | None = None
        self.owners = Owners()
        self.warnings: list[str] = []  # one line per event worth a warning, as given to on_warning
        self.on_warning: Callable[[str], None] = lambda _text: None
        self._pending: list[tuple[bytes, Peer]] = []
        self._k = 0
        self._now_s = 0.0
        self._tick_packets: list[bytes] = []  # the vehicles' packets of the current tick (lock-step resends)
        self._answered: set[int] = set()  # vehicles that obeyed a setpoint stamped with the current tick
        self._obeyed_ms: dict[int, int] = {}  # by vehicle: the stamp of the last setpoint it obeyed
        self._wall_start = self._pace_start = 0.0
        self.slipped_s = 0.0
        self._wall_end: float | None = None
        self._deferring = False
        self.end_s = 0.0
        self.packets_in = 0
        self.malformed = 0
        self.unknown_messages = 0
        self.repeated_setpoints = 0
        self.peers_dropped = 0
        self.peer_systems: set[int] = set()

    # ------------------------------------------------------------------------------- set up

    def wait_for_peer(self, on_wait: Callable[[], None] | None = None) -> None:
        """udpin: block until a first packet arrives (at most connect_timeout_s); udpout: return."""
        if self.port.address.direction is Direction.OUT:
            return
        if on_wait is not None:
            on_wait()
        deadline = self.clock() + self.options.connect_timeout_s
        while not self._pending:
            remaining = deadline - self.clock()
            if remaining <= 0:
                raise LinkError(f"--link {self.port.address}: no peer sent a packet within "
                                f"{self.options.connect_timeout_s:g} s (see --connect-timeout)")
            self._pending.extend(self.port.receive(remaining))

    def start(self, run: EngineRun) -> None:
        self.run = run
        heartbeat_interval = 1.0 / self.exp.link.heartbeat_hz
        for vehicle in run.vehicles:
            link = EngineVehicleLink(run, vehicle.index)
            self.links[vehicle.system_id] = link
            self.services[vehicle.system_id] = VehicleServices(link, self.tick_s, heartbeat_interval)
        if self.external and self.options.signing_key is not None:
            self.signature_check = SignatureCheck(self.options.signing_key)
        if self.external and self.options.pacing is Pacing.LOCKSTEP:
            o = self.options
            self.lockstep = LockStep(tuple(self.links), self.tick_s, o.retry_interval_s, o.answer_timeout_s,
                                     o.connect_timeout_s, o.lost_limit_s, o.speed, self.clock)
        interrupts.defer()  # from here a signal ends the run at the next safe point (exchange)
        self._deferring = True
        for svc in self.services.values():  # STATUSTEXT carries 50 characters
            self._send_own(svc.statustext_packet(f"rvz: {self.exp.name[:20]} started, {self.options.describe()}"))
        self._wall_start = self.clock()
        self._pace_start = self._wall_start  # moves on after a stall (real time: see _pace)

    def _send_own(self, packet: bytes) -> None:
        """A vehicle's own packet beyond the tick's telemetry: logged and sent to every peer."""
        assert self.run is not None
        self.run.log(packet, self._k)
        self._forward(packet)

    def _forward(self, packet: bytes) -> None:
        source = packet[5] if packet[0] == mavlink2.PROTOCOL_MARKER_V2 else packet[3]
        services = self.services.get(source)
        if services is None:  # only the vehicles' own packets go out; controllers stay in the process
            return
        self.links[source].saw(packet)
        msg_id = message_id(packet)
        for peer in self.port.peers_of(source):
            if services.admit(peer, msg_id, self._now_s):
                self.port.send(packet, peer)

    # ------------------------------------------------------------------------------ per tick

    def exchange(self, run: EngineRun, k: int, time_s: float) -> None:
        interrupts.raise_pending()
        self._k, self._now_s = k, time_s
        self._tick_packets = [p for p in run.tick_packets() if (p[5] if p[0] == 0xFD else p[3]) in self.services]
        for packet in self._tick_packets:
            self._forward(packet)
        for svc in self.services.values():
            if svc.sys_status_due(time_s, self.port.peers):
                self._send_own(svc.sys_status_packet(self.packets_in, self.malformed))
            for packet in svc.flight_packets(time_s):
                self._send_own(packet)
        self._answered = set()
        pending, self._pending = self._pending, []
        self._take_in(pending)
        if self.lockstep is not None:
            lost = self.lockstep.wait(time_s, self._answered, self._receive, self._resend)
            if lost is not None:
                self._end_run(run, lost, time_s)
        elif self.options.pacing is Pacing.REALTIME:
            self._pace(time_s)
        self._drop_silent_peers()  # after receiving: a run that stalled itself does not mistake its peers for silent

    def _pace(self, time_s: float) -> None:
        """Real time: wait for the next tick's wall-clock time. After a stall of the process (a first
        compile, a paused machine) the run slips instead of racing through the missed ticks, which would
        give the peers no time to answer them; `slipped_s` counts the wall time given up so."""
        deadline = self._pace_start + (time_s + self.tick_s) / self.options.speed
        late = self.clock() - deadline
        if late > MAX_LATE_S:
            self._pace_start += late
            self.slipped_s += late
            deadline += late
        self._wait_until(deadline)

    def _receive(self, timeout_s: float) -> None:
        self._take_in(self.port.receive(timeout_s))

    def _resend(self) -> None:
        """The tick's telemetry again, to every peer of its vehicle (the same packets: not logged twice)."""
        for packet in self._tick_packets:
            for peer in self.port.peers_of(packet[5] if packet[0] == 0xFD else packet[3]):
                self.port.send(packet, peer)

    def _end_run(self, run: EngineRun, system_id: int, time_s: float) -> None:
        """Lock-step: the vehicle's controller has answered nothing for --lost-limit; the run ends here."""
        T.finish(run.world, CONTROLLER_LOST, self.links[system_id].index, -1, time_s)
        self._warn(f"the {self.links[system_id].kind.name}'s controller answered no tick for "
                   f"{self.options.lost_limit_s:g} s of simulated time: the run ends at t = {time_s:.2f} s "
                   "(controller lost)")

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        self.on_warning(text)

    def _wait_until(self, deadline: float) -> None:
        while True:
            interrupts.raise_pending()
            remaining = deadline - self.clock()
            self._take_in(self.port.receive(min(remaining, 0.05)))
            if remaining <= 0:
                return

    def _drop_silent_peers(self) -> None:
        for peer in self.port.drop_silent(self.options.peer_timeout_s):
            self.peers_dropped += 1
            freed = self.owners.release(peer)
            self._warn(f"peer {peer[0]}:{peer[1]} silent for {self.options.peer_timeout_s:g} s: no longer "
                       "sent to" + (f"; it no longer commands system {', '.join(map(str, freed))}" if freed else ""))

    # ------------------------------------------------------------------------------- intake

    def _take_in(self, datagrams: list[tuple[bytes, Peer]]) -> None:
        for data, peer in datagrams:
            if not data:
                self.intake.empty_datagram()
            for piece in self.framer.split(data):
                if piece.message is None or is_unknown(piece.message):  # no CRC the dialect can check
                    self.malformed += 1
                    self.unknown_messages += piece.message is not None
                    self.intake.admit(piece)
                elif self.intake.admit(piece):
                    self._handle(piece.data, piece.message, peer)

    def _handle(self, packet: bytes, message: mavlink2.MAVLink_message, peer: Peer) -> None:
        assert self.run is not None
        self.packets_in += 1
        self.peer_systems.add(message.get_srcSystem())
        if message.get_msgId() == mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            self._setpoint(packet, message, peer)
        else:
            self.run.log(packet, self._k)
        for svc in self.services.values():
            if svc.addressed(message):
                for response in svc.answer(message, peer, self._now_s):
                    self.run.log(response, self._k)
                    self.port.send(response, peer)

    def _setpoint(self, packet: bytes, message: mavlink2.MAVLink_message, peer: Peer) -> None:
        """Into the engine, which checks and obeys it; only an obeyed setpoint stamped with this tick
        answers it (a refused one must not let lock-step move on while the good one is in flight). A
        repeat of the answer the vehicle obeyed last (a resent tick answered again, a duplicated
        datagram) is logged and counted, not handed over again."""
        assert self.run is not None
        target, stamp = message.target_system, message.time_boot_ms
        link = self.links.get(target)
        source = source_of(packet, peer)
        allowed = link is not None and bool(self.run.world.allowed[link.index, message.get_srcSystem()])
        if allowed and self.lockstep is not None:
            self.lockstep.present.add(target)  # the controller is there (whether or not the vehicle obeys it)
        verdict = 0
        if self.signature_check is not None and (reason := self.signature_check(message)) is not None:
            verdict = REFUSAL_REASONS.index(reason) + 1
        elif allowed and self.owners.competing(target, source):  # refused here, by the link
            self.run.log(packet, self._k)
            if self.owners.first_refusal(target, source):
                self._warn(f"refused setpoints for system {target} from {describe(source)}: the vehicle is "
                           f"commanded by {describe(self.owners.owner[target])} (competing source)")
            return
        elif allowed and self._obeyed_ms.get(target) == stamp and link is not None and link.flight is None:
            # from its owner, as just checked (a px4 / ardupilot vehicle ignores time_boot_ms, as PX4 and
            # ArduPilot do: a stream stamped 0, as many pymavlink scripts send, is a stream)
            self.repeated_setpoints += 1
            self.run.log(packet, self._k)
            return
        if self.run.inject(packet, self._k, verdict) >= 0:
            self.owners.obeyed(target, source)
            self._obeyed_ms[target] = stamp
            if stamp == time_boot_ms(self._now_s):
                self._answered.add(target)

    # ------------------------------------------------------------------------------- the end

    def finish(self, run: EngineRun, time_s: float, termination: Termination) -> None:
        self.end_s, self._wall_end = time_s, self.clock()
        self._goodbye(run, f"run ended at t = {time_s:.2f} s: {termination.value.split(':')[0]}")

    def abort(self, run: EngineRun, error: BaseException) -> None:
        """The run stops on an exception (a signal, a crash): the peers are told, as at a normal end."""
        self.end_s, self._wall_end = float(run.world.g[Globals.end_s]), self.clock()
        why = f"interrupted by {error.signal_name}" if isinstance(error, interrupts.Interrupted) else "failed"
        self._goodbye(run, f"run {why} at t = {self.end_s:.2f} s")

    def _goodbye(self, run: EngineRun, text: str) -> None:
        """STATUSTEXT, then MAV_STATE_POWEROFF heartbeats GOODBYE_REPEATS times, GOODBYE_GAP_S apart
        (each logged); what arrives meanwhile is logged, not obeyed."""
        if self._deferring:
            interrupts.undefer()
            self._deferring = False
        for svc in self.services.values():
            self._farewell(svc.statustext_packet(f"rvz: {text}"))
            for packet in svc.flight_packets(math.inf):  # a px4 / ardupilot UAV reports its landing
                self._farewell(packet)
        gi = run.world.gi
        for i in range(GOODBYE_REPEATS):
            if i:
                self._log_only(self.port.receive(GOODBYE_GAP_S))
            for link in self.links.values():
                vi = run.world.vi[link.index]
                autopilot, base, custom, _ = flight_modes.heartbeat_fields(
                    vi, gi[GlobalInts.vehicle_base_mode], gi[GlobalInts.state_active])
                self._farewell(link.pack(link.mav.heartbeat_encode(
                    int(vi[VehicleInts.mav_type]), int(autopilot), int(base), int(custom),
                    mavlink2.MAV_STATE_POWEROFF)))

    def _farewell(self, packet: bytes) -> None:
        """Sent as a vehicle's own packet, and to the peers dropped for silence too (they may be paused)."""
        self._send_own(packet)
        for peer in self.port.gone:
            self.port.send(packet, peer)

    def _log_only(self, datagrams: list[tuple[bytes, Peer]]) -> None:
        assert self.run is not None
        for data, _peer in datagrams:
            for piece in self.framer.split(data):
                if piece.message is not None and not is_unknown(piece.message) and self.intake.admit(piece):
                    self.run.log(piece.data, self._k)

    @property
    def wall_time_s(self) -> float:
        return (self._wall_end if self._wall_end is not None else self.clock()) - self._wall_start

    # ------------------------------------------------------------------------------- report

    def _stats(self) -> list[VehicleStats]:
        assert self.run is not None
        return vehicle_stats(self.run)

    def metric_rows(self) -> list[tuple[str, object, str, str]]:
        rows: list[tuple[str, object, str, str]] = [
            ("link", str(self.port.address), "", "the UDP link (--link)"),
            ("link_pacing", self.options.describe(), "", "how simulated time was paced"),
            ("link_peer_systems", " ".join(map(str, sorted(self.peer_systems))), "",
             "MAVLink system ids heard from the UDP peers"),
            ("link_packets_out", self.port.datagrams_sent, "", "packets sent to the UDP peers"),
            ("link_packets_in", self.packets_in, "", "whole MAVLink packets received from the UDP peers"),
            ("link_malformed", self.malformed, "", "received bytes that were not a whole packet with a valid CRC "
             "(each run of them counted once; packets of message ids outside the common dialect too)"),
            ("link_unknown_messages", self.unknown_messages, "", "of the malformed: packets of message ids outside "
             "the common dialect (their CRC cannot be checked: counted, not logged, not read)"),
            ("link_repeated_setpoints", self.repeated_setpoints, "", "setpoints repeating the one their vehicle "
             "obeyed last, from the same source (a resent tick answered again, a duplicated datagram): logged, "
             "not obeyed again"),
            ("link_peers_dropped", self.peers_dropped, "",
             f"peers no longer sent to after {self.options.peer_timeout_s:g} s of silence"),

            *((f"link_not_logged_{_slug(reason)}", self.intake.refused[reason], "",
               f"received pieces kept out of run.tlog: {reason}") for reason in INTAKE_REASONS),
            ("setpoints_to_unknown_system", self._unknown_target(), "",
             "SET_POSITION_TARGET_LOCAL_NED addressed to a system id that is not a vehicle"),
        ]
        if self.lockstep is not None:
            c = self.lockstep.counters
            rows += [
                ("lockstep_unanswered_ticks", c.unanswered_ticks, "",
                 "ticks after which a controller counted as lost (no answer within --answer-timeout)"),
                ("lockstep_lost_ticks", c.lost_ticks, "", "ticks run, paced to real time x --speed, while a "
                 "controller was lost"),
                ("lockstep_resends", c.resends, "", "times a tick's telemetry was sent again for missing answers "
                 "(every --retry-interval)"),
                ("lockstep_retried_ticks", c.retried_ticks, "", "ticks that needed at least one resend"),
                ("link_wall_time_s", self.wall_time_s, "s", "wall-clock time of the run"),
            ]
        answered = sum(s.commands_accepted for s in self.services.values())
        refused = sum(s.commands_refused for s in self.services.values())
        rows += [("commands_accepted", answered, "", "COMMAND_LONG/INT requests the vehicles carried out"),
                 ("commands_refused", refused, "", "commands answered MAV_RESULT_UNSUPPORTED or DENIED")]
        for s in self._stats():
            rows.append((f"setpoints_late_{s.name}", s.late, "",
                         f"setpoints the {s.name.upper()} obeyed one or more ticks after the telemetry they answer"))
            for reason in REFUSAL_REASONS:
                rows.append((f"setpoints_refused_{s.name}_{_slug(reason)}", s.refused[reason], "",
                             f"setpoints the {s.name.upper()} refused: {reason}"))
            rows.append((f"setpoints_refused_{s.name}_competing_source", self.owners.refused[s.system_id], "",
                         f"setpoints for the {s.name.upper()} the link refused: from another source (address, "
                         "signature link id) than the one commanding it"))
        if self.external:
            for s in self._stats():
                rows += [
                    (f"lost_link_holds_{s.name}", s.holds, "",
                     f"times the {s.name.upper()} held after [link] lost_link_timeout_s without a setpoint"),
                    (f"lost_link_first_s_{s.name}", s.first_hold_s, "s", "when the first hold began (NaN: never)"),
                    (f"lost_link_held_s_{s.name}", s.held_s, "s", "simulated time spent holding"),
                ]
        return rows

    def _unknown_target(self) -> int:
        assert self.run is not None
        return int(self.run.world.gi[GlobalInts.unknown_target])

    def summary_rows(self) -> list[tuple[str, str, str]]:
        """(label, value, unit) rows for the run's summary table."""
        rate = self.end_s / self.wall_time_s if self.wall_time_s > 0 else math.inf
        rows = [
            ("link", f"{self.port.address}, {self.options.describe()}", ""),
            ("peers heard (system ids)", " ".join(map(str, sorted(self.peer_systems))) or "none", ""),
            ("UDP packets out / in / malformed",
             f"{self.port.datagrams_sent} / {self.packets_in} / {self.malformed}", ""),
            ("simulated / wall-clock time", f"{rate:.2f}", "x"),
        ]
        if self._unknown_target():
            rows.append(("setpoints to unknown systems", str(self._unknown_target()), ""))
        if self.lockstep is not None:
            c = self.lockstep.counters
            rows.append(("lock-step: resends / retried ticks / lost ticks",
                         f"{c.resends} / {c.retried_ticks} / {c.lost_ticks}", ""))
        stats = self._stats()
        for s in stats:
            name = s.name.upper() if len(stats) == 2 else f"{s.name.upper()} {s.system_id}"  # a fleet: by id
            competing = self.owners.refused[s.system_id]
            refusals = ", ".join([*(f"{r} {n}" for r in REFUSAL_REASONS if (n := s.refused[r])),
                                  *([f"competing source {competing}"] if competing else [])])
            rows.append((f"setpoints {name}: obeyed / late / refused",
                         f"{s.accepted} / {s.late} / {sum(s.refused.values()) + competing}", ""))
            if refusals:
                rows.append((f"  {name} refused", refusals, ""))
        if self.external:
            for s in stats:
                value = (f"{s.holds} hold(s), first at {s.first_hold_s:.2f} s, {s.held_s:.2f} s in all"
                         if s.holds else "never")
                rows.append((f"lost link {s.name.upper() if len(stats) == 2 else f'{s.name.upper()} {s.system_id}'}",
                             value, ""))
        return rows

def _slug(reason: str) -> str:
    return "_".join(reason.replace("-", " ").replace("_", " ").split())

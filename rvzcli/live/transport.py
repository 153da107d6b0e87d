"""A run's MAVLink link carried beyond the process over UDP.

Two uses, one transport (plugged into `sim.simulate` as its `Transport`):

- live streaming (`rvz simulate --link`): the in-process controllers fly the vehicles as always;
  every packet the vehicles send also goes to the UDP peers, paced to real time (or `speed` times
  it), and the vehicles answer what ground stations ask (rvzcli.live.services);
- external controllers (`rvz serve`): no controller in the process; the peers receive the
  vehicles' telemetry and send SET_POSITION_TARGET_LOCAL_NED, which the vehicles check (source,
  signature, frame, values, time order) and obey. In lock-step the simulated time advances only once
  each vehicle's controller has answered the tick (deterministic whatever the machine's speed); in
  real time each tick lasts 1 / rate_hz of wall-clock time divided by `speed`, and an answer that
  misses its tick is applied at the next one and counted late. A vehicle whose setpoints stop holds
  after `[link] lost_link_timeout_s` (rvzcli.onboard.failsafe).

Every packet that crosses the UDP link in either direction goes into the run's tlog, stamped with the
simulated time it was handled at; of what is received, only whole, CRC-checked packets of known
messages (`TlogIntake`): garbage is counted by reason and never written, so it cannot make a
neighbouring packet unreadable in the log. Nothing here runs, or changes a byte, when no --link is given.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import StrEnum

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.config.experiment import Experiment
from rvzcli.control.base import Command
from rvzcli.core.errors import RvzError
from rvzcli.core.signals import Vec3
from rvzcli.engine.loop import Participants
from rvzcli.engine.metrics import Termination
from rvzcli.link.bus import Link, message_id
from rvzcli.link.endpoints import REFUSAL_REASONS, VehicleEndpoint, time_boot_ms
from rvzcli.link.signing import SignatureCheck
from rvzcli.live.services import VehicleServices
from rvzcli.live.udp import Direction, Framed, Framer, Peer, UdpPort, is_unknown
from rvzcli.onboard.failsafe import LostLinkFailsafe

_NAN3: Vec3 = (math.nan, math.nan, math.nan)
FIRST_ANSWER_RESEND_S = 1.0  # lock-step, until a controller first answers: resend the tick's telemetry


class LinkError(RvzError):
    pass


class Pacing(StrEnum):
    REALTIME = "realtime"
    LOCKSTEP = "lockstep"


@dataclass(frozen=True, slots=True)
class LiveOptions:
    pacing: Pacing = Pacing.REALTIME
    speed: float = 1.0  # simulated seconds per wall-clock second in real time; math.inf: no pacing
    answer_timeout_s: float = 2.0  # lock-step: wall-clock wait for a tick's answers before moving on
    connect_timeout_s: float = 60.0  # udpin: wait for a first peer; lock-step: for a first answer
    signing_key: bytes | None = None  # external controllers: obey only setpoints signed with it

    def describe(self) -> str:
        if self.pacing is Pacing.LOCKSTEP:
            return "lock-step"
        return "as fast as possible" if math.isinf(self.speed) else f"real time x{self.speed:g}"


@dataclass(frozen=True, slots=True)
class ReceivedCommand(Command):
    """A setpoint as a vehicle obeys it from an external controller. The wire carries only the whole
    command, so the split into the controller's term and the virtual force is unknown (NaN)."""

    applied: Vec3

    @property
    def total(self) -> Vec3:
        return self.applied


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


class LiveTransport:
    """The UDP side of a run: forwarding, pacing, answering, and (external) setpoint intake."""

    def __init__(self, exp: Experiment, port: UdpPort, options: LiveOptions, external: bool,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.exp = exp
        self.port = port
        self.options = options
        self.external = external
        self.clock = clock
        self.tick_s = exp.substeps_per_tick * exp.sim.step_s
        self.framer = Framer()
        self.intake = TlogIntake()
        self.link: Link | None = None
        self.vehicles: dict[int, VehicleEndpoint] = {}
        self.services: dict[int, VehicleServices] = {}
        self.failsafes: dict[int, LostLinkFailsafe] = {}
        self._pending: list[tuple[bytes, Peer]] = []
        self._now_s = 0.0
        self._tick_packets: list[bytes] = []  # the vehicles' packets of the current tick (lock-step)
        self._tick_packets_s = -1.0
        self._answered: set[int] = set()
        self._answered_ever: set[int] = set()
        self._silent: set[int] = set()  # lock-step: an answer timed out; not waited for until it is back
        self._wall_start = 0.0
        self._wall_end: float | None = None
        self.end_s = 0.0
        # counters for the report
        self.packets_in = 0
        self.malformed = 0
        self.unknown_messages = 0
        self.setpoints_unknown_target = 0
        self.unanswered_ticks = 0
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

    def start(self, link: Link, parts: Participants) -> None:
        self.link = link
        heartbeat_interval = 1.0 / self.exp.link.heartbeat_hz
        for endpoint in (parts.uav_link, parts.ugv_link):
            self.vehicles[endpoint.system_id] = endpoint
            self.services[endpoint.system_id] = VehicleServices(endpoint, self.tick_s, heartbeat_interval)
            if self.external:
                if self.options.signing_key is not None:
                    endpoint.signature_check = SignatureCheck(self.options.signing_key)
                self.failsafes[endpoint.system_id] = LostLinkFailsafe(
                    endpoint, self.exp.link.lost_link_timeout_s, self.exp.link.lost_link_brake_1_s)
        for svc in self.services.values():  # STATUSTEXT carries 50 characters
            link.transmit(svc.endpoint, [svc.statustext_packet(
                f"rvz: {self.exp.name[:20]} started, {self.options.describe()}")], 0.0)
        self._wall_start = self.clock()

    # ------------------------------------------------------------------------------ per tick

    def forward(self, packet: bytes, time_s: float) -> None:
        source = packet[5] if packet[0] == mavlink2.PROTOCOL_MARKER_V2 else packet[3]
        services = self.services.get(source)
        if services is None:  # only the vehicles' own packets go out; controllers stay in the process
            return
        if time_s != self._tick_packets_s:
            self._tick_packets, self._tick_packets_s = [], time_s
        self._tick_packets.append(packet)
        msg_id = message_id(packet)
        for peer in self.port.peers:
            if services.admit(peer, msg_id, time_s):
                self.port.send(packet, peer)

    def exchange(self, time_s: float) -> Mapping[int, Command]:
        assert self.link is not None, "start() first"
        self._now_s = time_s
        for svc in self.services.values():
            if svc.sys_status_due(time_s, self.port.peers):
                self.link.transmit(svc.endpoint, [svc.sys_status_packet(self.packets_in, self.malformed)], time_s)
        pending, self._pending = self._pending, []
        self._take_in(pending)
        if self.options.pacing is Pacing.LOCKSTEP:
            self._wait_for_answers(time_s)
        else:
            self._wait_until(self._wall_start + (time_s + self.tick_s) / self.options.speed)
        if not self.external:
            return {}
        held: dict[int, Command] = {}
        for system_id, failsafe in self.failsafes.items():
            endpoint = self.vehicles[system_id]
            setpoint = failsafe.update(time_s) or endpoint.last_setpoint
            if setpoint is not None:
                held[system_id] = ReceivedCommand(system_id, setpoint.kind, _NAN3, _NAN3, setpoint.vector)
        return held

    def _wait_until(self, deadline: float) -> None:
        while True:
            remaining = deadline - self.clock()
            self._take_in(self.port.receive(remaining))
            if remaining <= 0:
                return

    def _wait_for_answers(self, time_s: float) -> None:
        self._answered = set()
        self._take_in(self.port.receive(0.0))
        waiting = set(self.failsafes) - self._silent  # a holding vehicle's controller may still answer
        first = not waiting <= self._answered_ever
        now = self.clock()
        deadline = now + (self.options.connect_timeout_s if first else self.options.answer_timeout_s)
        resend_at = now + FIRST_ANSWER_RESEND_S
        while not waiting <= self._answered:
            now = self.clock()
            if first and waiting <= self._answered_ever:  # every controller is there: the usual wait from now
                first = False
                deadline = min(deadline, now + self.options.answer_timeout_s)
            if now >= deadline:
                self.unanswered_ticks += 1
                self._silent |= waiting - self._answered
                return
            if first and now >= resend_at:  # a controller started after this tick's telemetry went out
                for peer in self.port.peers:
                    for packet in self._tick_packets:
                        self.port.send(packet, peer)
                resend_at = now + FIRST_ANSWER_RESEND_S
            self._take_in(self.port.receive(min(deadline, resend_at if first else deadline) - now))

    # ------------------------------------------------------------------------------- intake

    def _take_in(self, datagrams: list[tuple[bytes, Peer]]) -> None:
        for data, peer in datagrams:
            if not data:
                self.intake.empty_datagram()
            for piece in self.framer.split(data):
                if piece.message is None:
                    self.malformed += 1
                    self.intake.admit(piece)
                elif is_unknown(piece.message):
                    self.packets_in += 1
                    self.unknown_messages += 1
                    self.intake.admit(piece)
                elif self.intake.admit(piece):
                    self._handle(piece.data, piece.message, peer)

    def _handle(self, packet: bytes, message: mavlink2.MAVLink_message, peer: Peer) -> None:
        assert self.link is not None
        t = self._now_s
        self.packets_in += 1
        self.peer_systems.add(message.get_srcSystem())
        endpoint = None
        if message.get_msgId() == mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            endpoint = self._note_setpoint(message)
        obeyed_before = endpoint.setpoints_accepted if endpoint is not None else 0
        self.link.inject([packet], t)
        if endpoint is not None and endpoint.setpoints_accepted > obeyed_before:
            # Only a setpoint the vehicle obeyed answers a tick: a refused one (unsigned, stamped ahead, ...)
            # must not let lock-step move on while the rest of the controller's answer is still in flight.
            self._silent.discard(message.target_system)
            if message.time_boot_ms == time_boot_ms(self._now_s):
                self._answered.add(message.target_system)
        for svc in self.services.values():
            if svc.addressed(message):
                responses = svc.answer(message, peer, t)
                if responses:
                    self.link.inject(responses, t)
                    for response in responses:
                        self.port.send(response, peer)

    def _note_setpoint(self, message: mavlink2.MAVLink_message) -> VehicleEndpoint | None:
        """The vehicle a setpoint from one of its controllers is for (None: unknown target or source)."""
        target = message.target_system
        endpoint = self.vehicles.get(target)
        if endpoint is None:
            self.setpoints_unknown_target += 1
            return None
        sources = endpoint.allowed_sources
        if sources is None or message.get_srcSystem() in sources:
            self._answered_ever.add(target)  # the controller is there (whether or not the vehicle obeys it)
            return endpoint
        return None

    # ------------------------------------------------------------------------------- the end

    def finish(self, time_s: float, termination: Termination) -> None:
        assert self.link is not None
        self.end_s = time_s
        self._wall_end = self.clock()
        outcome = termination.value.split(":")[0]
        for svc in self.services.values():
            self.link.transmit(svc.endpoint, [
                svc.statustext_packet(f"rvz: run ended at t = {time_s:.2f} s: {outcome}"),
                svc.endpoint.heartbeat_packet(mavlink2.MAV_STATE_POWEROFF),
            ], time_s)

    @property
    def wall_time_s(self) -> float:
        return (self._wall_end if self._wall_end is not None else self.clock()) - self._wall_start

    # ------------------------------------------------------------------------------- report

    def _name(self, system_id: int) -> str:
        return self.vehicles[system_id].vehicle.kind.value

    def metric_rows(self) -> list[tuple[str, object, str, str]]:
        rows: list[tuple[str, object, str, str]] = [
            ("link", str(self.port.address), "", "the UDP link (--link)"),
            ("link_pacing", self.options.describe(), "", "how simulated time was paced"),
            ("link_peer_systems", " ".join(map(str, sorted(self.peer_systems))), "",
             "MAVLink system ids heard from the UDP peers"),
            ("link_packets_out", self.port.datagrams_sent, "", "packets sent to the UDP peers"),
            ("link_packets_in", self.packets_in, "", "whole MAVLink packets received from the UDP peers"),
            ("link_malformed", self.malformed, "", "received bytes that were not a whole packet with a valid CRC "
             "(each run of them counted once)"),
            ("link_unknown_messages", self.unknown_messages, "", "received packets of message ids outside "
             "the common dialect (their CRC cannot be checked: counted, not logged, not read)"),
            *((f"link_not_logged_{_slug(reason)}", self.intake.refused[reason], "",
               f"received pieces kept out of run.tlog: {reason}") for reason in INTAKE_REASONS),
            ("setpoints_to_unknown_system", self.setpoints_unknown_target, "",
             "SET_POSITION_TARGET_LOCAL_NED addressed to a system id that is not a vehicle"),
        ]
        if self.options.pacing is Pacing.LOCKSTEP:
            rows.append(("lockstep_unanswered_ticks", self.unanswered_ticks, "",
                         "ticks that went on after --answer-timeout without every vehicle's answer"))
        answered = sum(s.commands_accepted for s in self.services.values())
        refused = sum(s.commands_refused for s in self.services.values())
        rows += [("commands_accepted", answered, "", "COMMAND_LONG/INT requests the vehicles carried out"),
                 ("commands_refused", refused, "", "commands answered MAV_RESULT_UNSUPPORTED or DENIED")]
        for system_id, endpoint in self.vehicles.items():
            name = self._name(system_id)
            rows.append((f"setpoints_late_{name}", endpoint.setpoints_late, "",
                         f"setpoints the {name.upper()} obeyed one or more ticks after the telemetry they answer"))
            for reason in REFUSAL_REASONS:
                rows.append((f"setpoints_refused_{name}_{_slug(reason)}", endpoint.setpoints_rejected[reason], "",
                             f"setpoints the {name.upper()} refused: {reason}"))
        for system_id, failsafe in self.failsafes.items():
            name = self._name(system_id)
            first = failsafe.episodes[0].start_s if failsafe.episodes else math.nan
            rows += [
                (f"lost_link_holds_{name}", len(failsafe.episodes), "",
                 f"times the {name.upper()} held after [link] lost_link_timeout_s without a setpoint"),
                (f"lost_link_first_s_{name}", first, "s", "when the first hold began (NaN: never)"),
                (f"lost_link_held_s_{name}", failsafe.held_s(self.end_s), "s", "simulated time spent holding"),
            ]
        return rows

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
        if self.setpoints_unknown_target:
            rows.append(("setpoints to unknown systems", str(self.setpoints_unknown_target), ""))
        if self.options.pacing is Pacing.LOCKSTEP:
            rows.append(("lock-step ticks unanswered", str(self.unanswered_ticks), ""))
        for system_id, endpoint in self.vehicles.items():
            name = self._name(system_id).upper()
            refusals = ", ".join(f"{r} {n}" for r in REFUSAL_REASONS if (n := endpoint.setpoints_rejected[r]))
            rows.append((f"setpoints {name}: obeyed / late / refused",
                         f"{endpoint.setpoints_accepted} / {endpoint.setpoints_late} / "
                         f"{sum(endpoint.setpoints_rejected.values())}", ""))
            if refusals:
                rows.append((f"  {name} refused", refusals, ""))
        for system_id, failsafe in self.failsafes.items():
            name = self._name(system_id).upper()
            if failsafe.episodes:
                value = (f"{len(failsafe.episodes)} hold(s), first at {failsafe.episodes[0].start_s:.2f} s, "
                         f"{failsafe.held_s(self.end_s):.2f} s in all")
            else:
                value = "never"
            rows.append((f"lost link {name}", value, ""))
        return rows


def _slug(reason: str) -> str:
    return "_".join(reason.replace("-", " ").replace("_", " ").split())

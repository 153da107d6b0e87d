"""Test-side MAVLink peers on 127.0.0.1, every socket operation bounded by a timeout: a scripted
external controller, and `rvz serve` / `rvz simulate --link` run in a background thread."""

from __future__ import annotations

import itertools
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.config.experiment import Experiment
from rvzcli.engine.loop import EXTERNAL, RunResult
from rvzcli.live.transport import LiveOptions, LiveTransport
from rvzcli.live.udp import Direction, LinkAddress, UdpPort
from rvzcli.studies.runs import claim_directory, execute_run

LOOPBACK = "127.0.0.1"
UAV, UGV, UAV_CTRL, UGV_CTRL = 1, 2, 101, 102
ACC, VEL = 3135, 3527  # type_mask: acceleration only (UAV), velocity only (UGV)


def encoder(system_id: int, key: bytes | None = None, timestamp: int = 1_000_000) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = timestamp
    return mav


def setpoint(mav: mavlink2.MAVLink, target: int, ms: int, ned: tuple[float, float, float],
             type_mask: int | None = None, frame: int = mavlink2.MAV_FRAME_LOCAL_NED) -> bytes:
    """SET_POSITION_TARGET_LOCAL_NED: an acceleration for the UAV, a velocity for the UGV (NED)."""
    mask = type_mask if type_mask is not None else (ACC if target == UAV else VEL)
    vel = ned if mask == VEL else (0.0, 0.0, 0.0)
    acc = ned if mask != VEL else (0.0, 0.0, 0.0)
    return mav.set_position_target_local_ned_encode(ms, target, 1, frame, mask, 0.0, 0.0, 0.0, *vel, *acc,
                                                    0.0, 0.0).pack(mav)


class Peer:
    """A UDP MAVLink peer: sends datagrams to `server`, parses what comes back."""

    def __init__(self, server: tuple[str, int]) -> None:
        self.server = server
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # A large receive buffer: this peer is a Python thread sharing the GIL with the run it talks to,
        # and an unpaced run can send faster than it reads; on the default ~200 KB buffer the kernel
        # then drops datagrams, which the tests would misread as rvz's behaviour.
        for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
            if option is None:
                continue
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, option, 16 * 1024 * 1024)
                break
            except OSError:
                continue
        self.sock.bind((LOOPBACK, 0))
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.greetings = 0  # heartbeats sent by greet()

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.server)

    def messages(self, deadline: float) -> Iterator[mavlink2.MAVLink_message]:
        """Every message received until the monotonic `deadline`."""
        while (remaining := deadline - time.monotonic()) > 0:
            self.sock.settimeout(remaining)
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                return
            for message in self.parser.parse_buffer(data) or []:
                if message.get_type() != "BAD_DATA":
                    yield message

    def greet(self, hello: bytes, deadline: float, every_s: float = 0.2) -> list[mavlink2.MAVLink_message]:
        """Send `hello` every `every_s` until a first datagram comes back (or the monotonic `deadline`);
        its messages. No race with a server that binds its port later: the greeting is simply repeated."""
        while (remaining := deadline - time.monotonic()) > 0:
            self.send(hello)
            self.greetings += 1
            self.sock.settimeout(min(every_s, remaining))
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            return [m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        return []

    def close(self) -> None:
        self.sock.close()


Answer = Callable[[int, dict[int, mavlink2.MAVLink_message]], list[bytes]]


@dataclass
class ScriptedController:
    """Answers each tick (both vehicles' LOCAL_POSITION_NED with one time_boot_ms) with `answer`'s
    datagrams, until both vehicles report MAV_STATE_POWEROFF or `timeout_s` passes. With `repeats`, a
    tick sent again (both vehicles' telemetry of the tick last answered) is answered again with the same
    datagrams; telemetry older than the newest of its vehicle is ignored."""

    server: tuple[str, int]
    answer: Answer
    timeout_s: float = 60.0
    ticks: int = 0
    greetings: int = 0  # heartbeats sent before the server first answered
    received: list[mavlink2.MAVLink_message] = field(default_factory=list)
    finished: bool = False
    repeats: bool = False

    def run(self) -> None:
        peer = Peer(self.server)
        try:
            hb = encoder(UGV_CTRL)
            hello = hb.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID,
                                        0, 0, mavlink2.MAV_STATE_ACTIVE).pack(hb)
            deadline = time.monotonic() + self.timeout_s
            first = peer.greet(hello, deadline)
            self.greetings = peer.greetings
            latest: dict[int, mavlink2.MAVLink_message] = {}
            off: set[int] = set()
            answered, sent, again = -1, [], set()
            for m in itertools.chain(first, peer.messages(deadline)):
                self.received.append(m)
                if m.get_type() == "HEARTBEAT" and m.system_status == mavlink2.MAV_STATE_POWEROFF:
                    off.add(m.get_srcSystem())
                    if off == {UAV, UGV}:
                        self.finished = True
                        return
                if m.get_type() != "LOCAL_POSITION_NED":
                    continue
                before = latest.get(m.get_srcSystem())
                if self.repeats and before is not None and m.time_boot_ms < before.time_boot_ms:
                    continue
                latest[m.get_srcSystem()] = m
                if m.time_boot_ms == answered:
                    again.add(m.get_srcSystem())
                    if self.repeats and again >= {UAV, UGV}:
                        again.clear()
                        for datagram in sent:
                            peer.send(datagram)
                    continue
                a, g = latest.get(UAV), latest.get(UGV)
                if a is None or g is None or a.time_boot_ms != g.time_boot_ms:
                    continue
                answered, again = a.time_boot_ms, set()
                sent = self.answer(answered, latest)
                for datagram in sent:
                    peer.send(datagram)
                self.ticks += 1
        finally:
            peer.close()

    def start(self) -> threading.Thread:
        thread = threading.Thread(target=self.run, daemon=True)
        thread.start()
        return thread


@dataclass
class BackgroundRun:
    """`rvz serve` (external) or `rvz simulate --link` (in-process controllers) in a thread."""

    transport: LiveTransport
    run_dir: Path
    thread: threading.Thread
    box: dict[str, object]

    @property
    def address(self) -> tuple[str, int]:
        return self.transport.port.local

    def join(self, timeout_s: float = 60.0) -> RunResult:
        self.thread.join(timeout_s)
        assert not self.thread.is_alive(), "the run did not end by itself"
        self.transport.port.close()
        if "error" in self.box:
            raise self.box["error"]  # type: ignore[misc]
        return self.box["result"]  # type: ignore[return-value]


@dataclass
class Hold:
    """Stop a run's simulated time at `at_s` until the test sets `release` (at most `timeout_s` of wall
    clock): what a test sends meanwhile is taken in at that tick, however slow the machine is."""

    at_s: float
    release: threading.Event = field(default_factory=threading.Event)
    reached: threading.Event = field(default_factory=threading.Event)
    timeout_s: float = 30.0


class HeldTransport(LiveTransport):
    """LiveTransport whose exchange waits once, at the hold's simulated time, for the test's signal."""

    hold: Hold | None = None

    def exchange(self, run, k: int, time_s: float):  # type: ignore[no-untyped-def, override]
        if self.hold is not None and time_s >= self.hold.at_s and not self.hold.reached.is_set():
            self.hold.reached.set()
            assert self.hold.release.wait(self.hold.timeout_s), "the test never released the run"
        return super().exchange(run, k, time_s)


def start_run(exp: Experiment, run_dir: Path, options: LiveOptions,
              choice: str = EXTERNAL,
              peer: tuple[str, int] | None = None, hold: Hold | None = None) -> BackgroundRun:
    """Listen on an ephemeral loopback port (or send to `peer`) and run in a background thread."""
    address = LinkAddress(Direction.OUT, *peer) if peer is not None else LinkAddress(Direction.IN, LOOPBACK, 0)
    port = UdpPort(address)
    transport = HeldTransport(exp, port, options, external=str(choice) == EXTERNAL)
    transport.hold = hold
    claimed = claim_directory(run_dir, force=False)
    box: dict[str, object] = {}

    def target() -> None:
        try:
            transport.wait_for_peer()
            box["result"] = execute_run(exp, choice, claimed, transport=transport)
        except BaseException as exc:  # handed to the test by join()
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return BackgroundRun(transport, claimed, thread, box)

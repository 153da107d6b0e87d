"""`rvz replay`: send a tlog's packets to a ground station or any MAVLink peer, paced by their
timestamps, so a run can be watched live (MAVProxy, QGroundControl, ...).

The packets are the log's own bytes (as pymavlink's reader decoded them: CRC-checked, sequence
numbers and system ids untouched); whatever did not decode is not sent. Targets: `udpout:HOST:PORT`
(a UDP datagram per packet, the usual way to feed a ground station listening on 14550) or
`tcp:HOST:PORT` (a stream to a peer that listens). The socket is blocking, so a packet is never
dropped on the sending side.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

from rvzcli.core.errors import RvzError
from rvzcli.reporting.choices import DEFAULT_REPLAY_TARGET as DEFAULT_TARGET
from rvzcli.reporting.logread import ReadAccount, TlogReader, plausible_time, require_usable

MAX_WAIT_S = 10.0  # wall-clock cap on the wait between two packets, whatever the log's gap


class ReplayError(RvzError):
    pass


@dataclass(frozen=True, slots=True)
class Target:
    scheme: str  # "udpout" or "tcp"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_target(text: str) -> Target:
    scheme, _, rest = text.partition(":")
    host, _, port_text = rest.rpartition(":")
    if scheme not in ("udpout", "tcp") or not host or not port_text:
        raise ReplayError(f"--to {text!r}: expected udpout:HOST:PORT or tcp:HOST:PORT "
                          f"(e.g. {DEFAULT_TARGET})")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise ReplayError(f"--to {text!r}: the port must be a number from 1 to 65535")
    return Target(scheme, host, port)


def check_speed(speed: float) -> float:
    if not 0.0 <= speed < float("inf"):
        raise ReplayError(f"--speed {speed:g}: must be a finite number >= 0 (0 = as fast as possible)")
    return speed


class _Sender:
    def __init__(self, target: Target) -> None:
        self.target = target
        try:
            if target.scheme == "tcp":
                self.sock = socket.create_connection((target.host, target.port), timeout=5.0)
                self.address = None
            else:
                info = socket.getaddrinfo(target.host, target.port, socket.AF_INET, socket.SOCK_DGRAM)
                self.address = info[0][4]
                self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as exc:
            raise ReplayError(f"cannot open {target}: {exc.strerror or exc}") from None

    def send(self, packet: bytes) -> None:
        try:
            if self.address is None:
                self.sock.sendall(packet)
            else:
                self.sock.sendto(packet, self.address)
        except OSError as exc:
            raise ReplayError(f"sending to {self.target} failed: {exc.strerror or exc}") from None

    def close(self) -> None:
        self.sock.close()


@dataclass(frozen=True, slots=True)
class ReplayResult:
    target: Target
    packets_sent: int
    log_span_s: float  # log time covered by the packets sent
    wall_s: float
    interrupted: bool
    account: ReadAccount


Progress = Callable[[float, int], None]  # (log time since the first packet [s], packets sent)


def replay(path: Path, target: Target, speed: float, progress: Progress | None = None) -> ReplayResult:
    """Send every decoded packet of `path` to `target`, each after the previous one by the log's
    gap between them divided by `speed` (speed 0: as fast as possible), at most MAX_WAIT_S of wall
    clock. Only plausible stamps pace (`logread.StampJudge`): a packet whose stamp is not is sent
    right after the one before. Ctrl-C ends it early; the result says so."""
    check_speed(speed)
    reader = TlogReader(path)
    sender = _Sender(target)
    pacer = _Pacer(speed)
    sent, interrupted = 0, False
    started = time.monotonic()
    try:
        with closing(reader.messages()) as messages:
            for msg in messages:
                if plausible_time(msg):
                    pacer.wait_for(msg._timestamp)
                sender.send(msg.get_msgbuf())
                sent += 1
                if progress is not None and sent % 200 == 0:
                    progress(pacer.span_s, sent)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        sender.close()
    if not interrupted:
        require_usable(reader.account)
    return ReplayResult(target, sent, pacer.span_s, time.monotonic() - started, interrupted, reader.account)


class _Pacer:
    """Waits until a packet stamped `stamp` [s] is due: the previous paced packet's wall-clock time
    plus the log's gap / speed, capped at MAX_WAIT_S."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self.first: float | None = None
        self.previous = 0.0
        self.due = 0.0
        self.span_s = 0.0  # log time covered so far (plausible stamps only)

    def wait_for(self, stamp: float) -> None:
        if self.first is None:
            self.first, self.previous, self.due = stamp, stamp, time.monotonic()
            return
        self.span_s = max(self.span_s, stamp - self.first)
        if self.speed > 0.0:
            self.due += min(max(stamp - self.previous, 0.0) / self.speed, MAX_WAIT_S)
            delay = self.due - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
        self.previous = stamp

"""A fault-injecting UDP proxy for tests: sits between a controller and `rvz serve` on 127.0.0.1 and
loses, delays, duplicates, reorders and corrupts datagrams, each direction on its own seeded faults.

    proxy = FaultProxy(server=("127.0.0.1", serve_port), to_server=Faults(loss=0.1), seed=1)
    proxy.start()            # the controller sends to proxy.address instead of the server
    ...
    proxy.close()            # bounded: the thread also stops by itself after `lifetime_s`

One socket, bound to an ephemeral loopback port: a datagram from the server goes to the client (the
last address other than the server's that sent to the proxy); any other goes to the server, which
therefore sees the proxy as its one peer. Randomness comes only from `seed` (one numpy Generator per
direction); which datagrams a fault hits depends on their order, not on the wall clock, except for
`outage`, a window of wall-clock time since the server's first datagram (the run has started) in which
everything is lost.
"""

from __future__ import annotations

import heapq
import itertools
import select
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

LOOPBACK = "127.0.0.1"
Address = tuple[str, int]


@dataclass(frozen=True, slots=True)
class Faults:
    """What happens to the datagrams of one direction (probabilities per datagram, times in seconds)."""

    loss: float = 0.0  # independent loss
    burst_start: float = 0.0  # Gilbert model: chance a good datagram starts a burst of losses ...
    burst_length: float = 4.0  # ... whose length is geometric with this mean (datagrams)
    delay_s: float = 0.0  # added to every datagram
    jitter_s: float = 0.0  # plus a uniform random delay in [0, jitter_s)
    duplicate: float = 0.0  # sent twice (the copy right after the original)
    reorder: float = 0.0  # held back until the next datagram of the direction has gone (or hold_s passed)
    hold_s: float = 0.05
    corrupt: float = 0.0  # one byte XOR-ed with a random non-zero value
    outage: tuple[float, float] | None = None  # [start, end) wall-clock s after the server's first datagram: all lost


class Direction:
    """One direction's faults, random stream and counters."""

    def __init__(self, faults: Faults, rng: np.random.Generator) -> None:
        self.faults, self.rng = faults, rng
        self.in_burst = False
        self.held: list[tuple[bytes, Address]] = []  # reordered datagrams waiting for the next one
        self.counts: Counter[str] = Counter()

    def lost(self, since_first_s: float) -> bool:
        f, rng = self.faults, self.rng
        if f.outage is not None and f.outage[0] <= since_first_s < f.outage[1]:
            self.counts["outage"] += 1
            return True
        if self.in_burst:
            self.in_burst = rng.random() >= 1.0 / max(f.burst_length, 1.0)
        elif f.burst_start > 0.0 and rng.random() < f.burst_start:
            self.in_burst = True
        if self.in_burst:
            self.counts["burst"] += 1
            return True
        if f.loss > 0.0 and rng.random() < f.loss:
            self.counts["lost"] += 1
            return True
        return False

    def mangle(self, data: bytes) -> bytes:
        f, rng = self.faults, self.rng
        if f.corrupt > 0.0 and data and rng.random() < f.corrupt:
            self.counts["corrupted"] += 1
            out = bytearray(data)
            out[int(rng.integers(len(out)))] ^= int(rng.integers(1, 256))
            return bytes(out)
        return data

    def delay(self) -> float:
        f = self.faults
        return f.delay_s + (float(self.rng.random()) * f.jitter_s if f.jitter_s > 0.0 else 0.0)


class FaultProxy:
    """The proxy's thread, its socket and the datagrams it has scheduled."""

    def __init__(self, server: Address, to_server: Faults = Faults(), to_client: Faults = Faults(),
                 seed: int = 0, lifetime_s: float = 120.0) -> None:
        streams = np.random.SeedSequence(seed).spawn(2)
        self.server = server
        self.directions = {"to_server": Direction(to_server, np.random.default_rng(streams[0])),
                           "to_client": Direction(to_client, np.random.default_rng(streams[1]))}
        self.lifetime_s = lifetime_s
        self.client: Address | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
            if option is not None:
                try:
                    self.sock.setsockopt(socket.SOL_SOCKET, option, 8 * 1024 * 1024)
                    break
                except OSError:
                    continue
        self.sock.bind((LOOPBACK, 0))
        self.sock.setblocking(False)
        self._queue: list[tuple[float, int, bytes, Address]] = []  # (due, order, data, destination)
        self._order = itertools.count()
        self.started: float | None = None  # time.monotonic() of the server's first datagram
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def address(self) -> Address:
        host, port = self.sock.getsockname()
        return str(host), int(port)

    def counts(self, direction: str) -> Counter[str]:
        return self.directions[direction].counts

    def start(self) -> FaultProxy:
        self._thread.start()
        return self

    def close(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)
        self.sock.close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------ the thread

    def _run(self) -> None:
        deadline = time.monotonic() + self.lifetime_s
        while not self._stop.is_set() and (now := time.monotonic()) < deadline:
            wait = min(0.05, deadline - now, *(self._queue[0][0] - now for _ in self._queue[:1]))
            ready, _, _ = select.select([self.sock], [], [], max(wait, 0.0))
            if ready:
                self._receive_all()
            self._send_due()

    def _receive_all(self) -> None:
        while True:
            try:
                data, source = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # an ICMP error from an earlier send (a peer gone): not data
                continue
            source = (str(source[0]), int(source[1]))
            if source == self.server:
                if self.started is None:
                    self.started = time.monotonic()
                if self.client is not None:
                    self._route(data, self.client, self.directions["to_client"])
            else:
                self.client = source
                self._route(data, self.server, self.directions["to_server"])

    def _route(self, data: bytes, destination: Address, direction: Direction) -> None:
        now = time.monotonic()
        direction.counts["seen"] += 1
        if direction.lost(now - self.started if self.started is not None else -1.0):
            return
        copies = 2 if direction.faults.duplicate > 0.0 and direction.rng.random() < direction.faults.duplicate else 1
        direction.counts["duplicated"] += copies - 1
        reorder = direction.faults.reorder > 0.0 and direction.rng.random() < direction.faults.reorder
        released, direction.held = direction.held, []
        for _ in range(copies):
            packet = direction.mangle(data)
            if reorder:
                direction.counts["reordered"] += 1
                direction.held.append((packet, destination))
                self._schedule(now + direction.faults.hold_s, packet, destination, held=direction)
                reorder = False
            else:
                self._schedule(now + direction.delay(), packet, destination)
        for packet, to in released:  # overtaken by this one: go right after it
            self._schedule(now + direction.delay(), packet, to)

    def _schedule(self, due: float, data: bytes, destination: Address, held: Direction | None = None) -> None:
        if held is not None:  # a timer for a held datagram: sent then only if nothing released it before
            heapq.heappush(self._queue, (due, next(self._order), data, ("held", id(held))))  # type: ignore[arg-type]
            return
        heapq.heappush(self._queue, (due, next(self._order), data, destination))

    def _send_due(self) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            _, _, data, destination = heapq.heappop(self._queue)
            if destination[0] == "held":
                self._release_held(data)
                continue
            try:
                self.sock.sendto(data, destination)
            except OSError:
                continue

    def _release_held(self, data: bytes) -> None:
        for direction in self.directions.values():
            for i, (packet, to) in enumerate(direction.held):
                if packet is data:
                    del direction.held[i]
                    try:
                        self.sock.sendto(packet, to)
                    except OSError:
                        pass
                    return

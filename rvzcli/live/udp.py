"""MAVLink over UDP: link addresses, the socket, and splitting datagrams into whole packets.

Addresses follow mavutil's spelling: `udpout:HOST:PORT` sends to a peer that listens there (a ground
station started with `--master=udpin:HOST:PORT`); `udpin:HOST:PORT` listens and answers every
address that has sent it a packet. `udpin:PORT` / `udpout:PORT` mean host 127.0.0.1: rvz stays on
the loopback interface unless the user names another address.

Every socket operation is bounded: sends never block, receives wait at most the timeout asked for.
"""

from __future__ import annotations

import ipaddress
import select
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.core.errors import RvzError

LOOPBACK = "127.0.0.1"
_MAX_DATAGRAM = 65535
Peer = tuple[str, int]


class LinkAddressError(RvzError):
    pass


class Direction(StrEnum):
    IN = "udpin"  # listen; the peers are whoever sends to us
    OUT = "udpout"  # send to one peer


@dataclass(frozen=True, slots=True)
class LinkAddress:
    direction: Direction
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.direction.value}:{self.host}:{self.port}"

    @property
    def on_loopback(self) -> bool:
        return ipaddress.ip_address(self.host).is_loopback


def parse_link_address(text: str) -> LinkAddress:
    """`udpin:HOST:PORT`, `udpout:HOST:PORT`, or either with only a PORT (host 127.0.0.1)."""
    usage = "expected udpin:HOST:PORT or udpout:HOST:PORT (e.g. udpout:127.0.0.1:14550)"
    scheme, _, rest = text.partition(":")
    try:
        direction = Direction(scheme)
    except ValueError:
        raise LinkAddressError(f"--link {text!r}: unknown link type {scheme!r}; {usage}") from None
    host, _, port_text = rest.rpartition(":")
    host = host or LOOPBACK
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise LinkAddressError(f"--link {text!r}: the port must be a number from 1 to 65535; {usage}")
    try:
        resolved = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)[0][4][0]
    except (socket.gaierror, UnicodeError):
        raise LinkAddressError(f"--link {text!r}: cannot resolve host {host!r} to an IPv4 address") from None
    return LinkAddress(direction, str(resolved), int(port_text))


class UdpPort:
    """One UDP socket and the peers it talks to."""

    def __init__(self, address: LinkAddress) -> None:
        self.address = address
        self.peers: list[Peer] = []
        self.heard: dict[Peer, float] = {}  # udpin: when each peer last sent (time.monotonic)
        self.gone: list[Peer] = []  # udpin: peers dropped for silence (and not back)
        self.datagrams_sent = 0
        self.datagrams_received = 0
        self.send_errors = 0
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if address.direction is Direction.IN:
                sock.bind((address.host, address.port))
            else:
                # bind where the peer is reachable: the loopback interface for a loopback peer
                sock.bind((LOOPBACK if address.on_loopback else "0.0.0.0", 0))
                self.peers.append((address.host, address.port))
        except OSError as exc:
            sock.close()
            raise LinkAddressError(f"--link {address}: cannot open the UDP socket: {exc.strerror}") from None
        sock.setblocking(False)
        self.sock = sock

    @property
    def local(self) -> Peer:
        host, port = self.sock.getsockname()
        return str(host), int(port)

    def peers_of(self, system_id: int) -> list[Peer]:
        """The peers a vehicle's packets go to: on one link, every peer (rvzcli.live.endpoints: its own)."""
        return self.peers

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> UdpPort:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def send(self, packet: bytes, peer: Peer) -> None:
        try:
            self.sock.sendto(packet, peer)
            self.datagrams_sent += 1
        except OSError:  # full buffer, or an ICMP "port unreachable" from an earlier send: UDP drops it
            self.send_errors += 1

    def receive(self, timeout_s: float) -> list[tuple[bytes, Peer]]:
        """Every datagram waiting, after waiting at most `timeout_s` for the first one."""
        ready, _, _ = select.select([self.sock], [], [], max(timeout_s, 0.0))
        out: list[tuple[bytes, Peer]] = []
        while ready:
            try:
                data, peer = self.sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP error reported on a later call (peer not listening): not data
                self.send_errors += 1
                continue
            self.datagrams_received += 1
            peer = (str(peer[0]), int(peer[1]))
            if self.address.direction is Direction.IN:
                if peer not in self.peers:
                    self.peers.append(peer)
                    if peer in self.gone:
                        self.gone.remove(peer)
                self.heard[peer] = time.monotonic()
            out.append((data, peer))
        return out

    def drop_silent(self, timeout_s: float) -> list[Peer]:
        """udpin: stop sending to the peers that have sent nothing for `timeout_s`; they come back with
        their next datagram. Returns the peers dropped (udpout's one peer is never dropped)."""
        now = time.monotonic()
        silent = [p for p in self.peers if now - self.heard.get(p, now) > timeout_s]
        for p in silent:
            self.peers.remove(p)
            del self.heard[p]
            self.gone.append(p)
        return silent


@dataclass(frozen=True, slots=True)
class Framed:
    """One piece of a datagram: a whole, CRC-checked packet (`message` set), or bytes that are not."""

    data: bytes
    message: mavlink2.MAVLink_message | None


class Framer:
    """Splits a datagram into MAVLink 2 / 1 packets, checking each CRC; resynchronises on garbage.

    Each datagram is framed on its own (no packet spans two datagrams on a UDP link). Packets of
    message ids outside the common dialect cannot be CRC-checked and come back as unknown."""

    def __init__(self) -> None:
        self._parser = mavlink2.MAVLink(None)

    def split(self, data: bytes) -> Iterator[Framed]:
        i, n, junk_start = 0, len(data), None
        while i < n:
            length = _packet_length(data, i)
            if length is not None and i + length <= n:
                try:
                    message = self._parser.decode(bytearray(data[i:i + length]))
                except mavlink2.MAVError:
                    message = None
                if message is not None:
                    if junk_start is not None:
                        yield Framed(data[junk_start:i], None)
                        junk_start = None
                    yield Framed(data[i:i + length], message)
                    i += length
                    continue
            if junk_start is None:
                junk_start = i
            i += 1
        if junk_start is not None:
            yield Framed(data[junk_start:], None)


def _packet_length(data: bytes, i: int) -> int | None:
    marker = data[i]
    if marker == mavlink2.PROTOCOL_MARKER_V2 and i + 3 <= len(data):
        signed = data[i + 2] & mavlink2.MAVLINK_IFLAG_SIGNED
        return mavlink2.HEADER_LEN_V2 + data[i + 1] + 2 + (mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
    if marker == mavlink2.PROTOCOL_MARKER_V1 and i + 2 <= len(data):
        return mavlink2.HEADER_LEN_V1 + data[i + 1] + 2
    return None


def is_unknown(message: mavlink2.MAVLink_message) -> bool:
    return isinstance(message, mavlink2.MAVLink_unknown)

"""An in-process MAVLink link: a broadcast medium carrying real MAVLink 2 packets.

Every packet is timestamped with simulated time, written to the tlog, decoded once with pymavlink
(CRC checked) and handed to every endpoint but its sender that reads its message type (as on a
shared radio link). Endpoints filter by target themselves, as real MAVLink nodes do.

The seam to the world outside the process (rvzcli.live.transport): an optional `tap` sees every packet an
attached endpoint transmits, and `inject` carries packets that came from (or go only to) a peer
beyond the process: logged and delivered like the rest, but not handed back to the tap.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.link.tlog import TlogWriter, tlog_timestamp_us


class Endpoint(Protocol):
    system_id: int
    wants: frozenset[int]  # message ids this endpoint reads; the rest it ignores unread

    def receive(self, message: mavlink2.MAVLink_message) -> None: ...


PacketTap = Callable[[bytes, float], None]
"""Called with each transmitted packet and the simulated time [s] it was sent at."""


class Link:
    def __init__(self, epoch_us: int, tlog: TlogWriter | None = None, tap: PacketTap | None = None) -> None:
        self.epoch_us = epoch_us
        self.tlog = tlog
        self.tap = tap
        self.endpoints: list[Endpoint] = []
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.packets = 0
        self.decode_errors = 0

    def attach(self, endpoint: Endpoint) -> None:
        self.endpoints.append(endpoint)

    def transmit(self, sender: Endpoint, packets: Iterable[bytes], time_s: float) -> None:
        self._carry(sender, packets, time_s, self.tap)

    def inject(self, packets: Iterable[bytes], time_s: float) -> None:
        """Packets from beyond the process: logged and delivered to every reader, not tapped."""
        self._carry(None, packets, time_s, None)

    def _carry(self, sender: Endpoint | None, packets: Iterable[bytes], time_s: float,
               tap: PacketTap | None) -> None:
        stamp = tlog_timestamp_us(self.epoch_us, time_s)
        for packet in packets:
            self.packets += 1
            if self.tlog is not None:
                self.tlog.write(stamp, packet)
            if tap is not None:
                tap(packet, time_s)
            msg_id = message_id(packet)
            readers = [e for e in self.endpoints if e is not sender and msg_id in e.wants]
            if not readers:
                continue
            try:
                message = self._parser.decode(bytearray(packet))
            except mavlink2.MAVError:
                self.decode_errors += 1
                continue
            for endpoint in readers:
                endpoint.receive(message)


def message_id(packet: bytes) -> int:
    """The message id in a MAVLink 2 (0xFD) or MAVLink 1 (0xFE) packet header."""
    if packet[0] == mavlink2.PROTOCOL_MARKER_V2:
        return packet[7] | packet[8] << 8 | packet[9] << 16
    return packet[5]

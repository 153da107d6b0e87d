"""One controller per vehicle: the first source whose setpoint a vehicle obeys owns its control.

A source is the UDP address a setpoint came from and, on a signed link, the MAVLink 2 signature's
link id (so two controllers behind one address, each with its own link id, are told apart). Setpoints
for an owned vehicle from any other source, even with a system id the vehicle obeys, are refused by
the link before the vehicle sees them (`competing source`: logged, counted, never obeyed); the caller
warns once per vehicle and source. An owner's control is released
when its address is dropped from the peers for silence (rvzcli.live.udp), so a restarted controller
(a new address) can take over after that.
"""

from __future__ import annotations

from collections import Counter

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.live.udp import Peer

Source = tuple[str, int, int | None]  # host, port, signature link id (None: unsigned)


def source_of(packet: bytes, peer: Peer) -> Source:
    """The source of a received packet: its peer address and, if signed, the signature's link id."""
    signed = packet[0] == mavlink2.PROTOCOL_MARKER_V2 and packet[2] & mavlink2.MAVLINK_IFLAG_SIGNED
    return peer[0], peer[1], packet[-mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN] if signed else None


def describe(source: Source) -> str:
    host, port, link_id = source
    return f"{host}:{port}" + (f" (link id {link_id})" if link_id is not None else "")


class Owners:
    """Which source commands each vehicle (by system id)."""

    def __init__(self) -> None:
        self.owner: dict[int, Source] = {}
        self.refused: Counter[int] = Counter()  # by vehicle system id
        self._warned: set[tuple[int, Source]] = set()

    def competing(self, vehicle: int, source: Source) -> bool:
        """Whether `source` competes with the vehicle's owner (the refusal is counted)."""
        owner = self.owner.get(vehicle)
        if owner is None or owner == source:
            return False
        self.refused[vehicle] += 1
        return True

    def first_refusal(self, vehicle: int, source: Source) -> bool:
        """True once per (vehicle, source): the time to warn."""
        key = (vehicle, source)
        if key in self._warned:
            return False
        self._warned.add(key)
        return True

    def obeyed(self, vehicle: int, source: Source) -> None:
        self.owner.setdefault(vehicle, source)

    def release(self, peer: Peer) -> list[int]:
        """Give up the vehicles `peer` commanded (it went silent); their system ids."""
        freed = [v for v, (host, port, _) in self.owner.items() if (host, port) == peer]
        for v in freed:
            del self.owner[v]
        return freed

"""One UDP endpoint per vehicle (`rvz serve --link uav=udpin:HOST:PORT --link ugv=udpin:HOST:PORT`), as a
SITL fleet has: each vehicle's packets go only to the peers of its own endpoint, so a MAVSDK instance
or a MAVROS node per vehicle sees only its vehicle. What any endpoint receives is handled as on a
single link (a command or setpoint names its target system), and an answer goes back through the
endpoint the request came in on.

`VehiclePorts` is a `UdpPort` to the transport: the same receive / send / peers, plus `peers_of(system)`.
"""

from __future__ import annotations

import re
import select
from dataclasses import dataclass

from rvzcli.live.udp import Direction, LinkAddress, LinkAddressError, Peer, UdpPort, parse_link_address

_NAMED = re.compile(r"^(uav|ugv)(\d*)=(.+)$")


@dataclass(frozen=True, slots=True)
class EndpointSet:
    """The addresses of a VehiclePorts, as the transport prints and waits on them."""

    named: tuple[tuple[str, LinkAddress], ...]

    @property
    def direction(self) -> Direction:
        """IN if any endpoint listens (the run waits for a first packet), else OUT."""
        return Direction.IN if any(a.direction is Direction.IN for _, a in self.named) else Direction.OUT

    def __str__(self) -> str:
        return ",".join(f"{name}={address}" for name, address in self.named)


def split_links(links: list[str]) -> tuple[str | None, list[tuple[str, int, str]]]:
    """`--link` values: one plain address, or `uav=ADDR` / `ugv=ADDR` (`uavN=` / `ugvN=`: pair N's)
    as (name, pair index, address text). Mixing both is an error."""
    named, plain = [], []
    for text in links:
        m = _NAMED.match(text)
        if m is None:
            plain.append(text)
            continue
        pair = int(m.group(2) or "1")
        if pair < 1:
            raise LinkAddressError(f"--link {text!r}: pairs are numbered from 1")
        named.append((f"{m.group(1)}{m.group(2)}", pair - 1, m.group(3)))
    if (plain and named) or len(plain) > 1:
        raise LinkAddressError("--link: give one address for all vehicles, or one uav=ADDRESS / ugv=ADDRESS per "
                               f"vehicle, not both (got {', '.join(links)})")
    return (plain[0] if plain else None), named


class VehiclePorts:
    """One UdpPort per vehicle, seen by the transport as one port."""

    def __init__(self, endpoints: list[tuple[str, int, LinkAddress]]) -> None:
        """`endpoints`: (name, vehicle system id, address) each."""
        self.ports: list[UdpPort] = []
        self._by_system: dict[int, UdpPort] = {}
        self._owner: dict[Peer, UdpPort] = {}
        try:
            for _, system_id, address in endpoints:
                port = UdpPort(address)
                self.ports.append(port)
                self._by_system[system_id] = port
        except LinkAddressError:
            self.close()
            raise
        self.address = EndpointSet(tuple((name, address) for name, _, address in endpoints))

    @property
    def peers(self) -> list[Peer]:
        return [peer for port in self.ports for peer in port.peers]

    def peers_of(self, system_id: int) -> list[Peer]:
        """The peers a vehicle's packets go to: those of its own endpoint."""
        port = self._by_system.get(system_id)
        return list(port.peers) if port is not None else []

    @property
    def gone(self) -> list[Peer]:
        return [peer for port in self.ports for peer in port.gone]

    @property
    def heard(self) -> dict[Peer, float]:
        return {peer: t for port in self.ports for peer, t in port.heard.items()}

    def drop_silent(self, timeout_s: float) -> list[Peer]:
        """Each endpoint's silent peers (rvzcli.live.udp.UdpPort.drop_silent)."""
        return [peer for port in self.ports for peer in port.drop_silent(timeout_s)]

    @property
    def datagrams_sent(self) -> int:
        return sum(p.datagrams_sent for p in self.ports)

    @property
    def datagrams_received(self) -> int:
        return sum(p.datagrams_received for p in self.ports)

    @property
    def local(self) -> Peer:
        return self.ports[0].local

    def local_of(self, system_id: int) -> Peer:
        return self._by_system[system_id].local

    def send(self, packet: bytes, peer: Peer) -> None:
        port = self._owner.get(peer)
        if port is None:
            port = next((p for p in self.ports if peer in p.peers), self.ports[0])
        port.send(packet, peer)

    def receive(self, timeout_s: float) -> list[tuple[bytes, Peer]]:
        """Every datagram waiting on any endpoint, after waiting at most `timeout_s` for the first."""
        ready, _, _ = select.select([p.sock for p in self.ports], [], [], max(timeout_s, 0.0))
        out: list[tuple[bytes, Peer]] = []
        for port in self.ports:
            if port.sock in ready:
                for data, peer in port.receive(0.0):
                    self._owner[peer] = port
                    out.append((data, peer))
        return out

    def close(self) -> None:
        for port in self.ports:
            port.close()

    def __enter__(self) -> VehiclePorts:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def open_link(links: list[str], vehicles: list[tuple[str, int, int]]) -> UdpPort | VehiclePorts:
    """The port(s) for `--link` values; `vehicles`: (kind "uav"/"ugv", pair index, system id) of the run."""
    plain, named = split_links(links)
    if plain is not None:
        return UdpPort(parse_link_address(plain))
    ids = {(kind, pair): system_id for kind, pair, system_id in vehicles}
    chosen: dict[int, tuple[str, int, LinkAddress]] = {}
    for name, pair, text in named:
        key = (name[:3], pair)
        if key not in ids:
            raise LinkAddressError(f"--link {name}={text}: the experiment has no {name[:3].upper()} of pair {pair + 1}")
        if ids[key] in chosen:
            raise LinkAddressError(f"--link {name}=...: given twice")
        chosen[ids[key]] = (name, ids[key], parse_link_address(text))
    missing = [f"{kind}{pair + 1 if pair else ''}" for kind, pair, sid in vehicles if sid not in chosen]
    if missing:
        raise LinkAddressError(f"--link: every vehicle needs its endpoint; missing {', '.join(missing)}=ADDRESS")
    return VehiclePorts([chosen[sid] for _, _, sid in vehicles])

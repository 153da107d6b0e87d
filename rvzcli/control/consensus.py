"""The distributed consensus controllers, eq. (16)-(18): one per vehicle.

Only the UGV's controller knows the rendezvous point p_r; each controller knows its own vehicle and
the other one only from the telemetry it receives.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from rvzcli.control.base import Command, UavChannel, UgvChannel
from rvzcli.core.signals import Telemetry


@dataclass(frozen=True, slots=True)
class ConsensusGains:
    k1: float  # UGV toward the UAV [1/s]
    k2: float  # UGV toward p_r [1/s]
    k3: float  # UAV toward the UGV [1/s^2]
    k4: float  # UAV velocity damping [1/s]


class UgvConsensusController:
    """u_g = K1 (p_a - p_g) + K2 (p_r - p_g), eq. (16), plus u_oa (eq. 18)."""

    name = "consensus-ugv"

    def __init__(
        self, system_id: int, uav_id: int, gains: ConsensusGains,
        rendezvous_xy: tuple[float, float], channel: UgvChannel,
    ) -> None:
        self.system_id = system_id
        self.uav_id = uav_id
        self.gains = gains
        self.rendezvous_xy = rendezvous_xy
        self.channel = channel

    def update(self, time_s: float, known: Mapping[int, Telemetry]) -> list[Command]:
        own, uav = known.get(self.channel.system_id), known.get(self.uav_id)
        if own is None or uav is None:
            return []
        g, (xr, yr) = self.gains, self.rendezvous_xy
        pg, pa = own.position_m, uav.position_m
        u = (
            g.k1 * (pa[0] - pg[0]) + g.k2 * (xr - pg[0]),
            g.k1 * (pa[1] - pg[1]) + g.k2 * (yr - pg[1]),
        )
        return [self.channel.command(own, u)]

    @property
    def descent_started_s(self) -> float | None:
        return None


class UavConsensusController:
    """u_a = K3 (p_g - p_a) - K4 pdot_a, eq. (17), plus the descent PD and u_oa (eq. 18)."""

    name = "consensus-uav"

    def __init__(
        self, system_id: int, ugv_id: int, gains: ConsensusGains, channel: UavChannel
    ) -> None:
        self.system_id = system_id
        self.ugv_id = ugv_id
        self.gains = gains
        self.channel = channel

    def update(self, time_s: float, known: Mapping[int, Telemetry]) -> list[Command]:
        own, ugv = known.get(self.channel.system_id), known.get(self.ugv_id)
        if own is None or ugv is None:
            return []
        g = self.gains
        pa, va, pg = own.position_m, own.velocity_m_s, ugv.position_m
        u = (
            g.k3 * (pg[0] - pa[0]) - g.k4 * va[0],
            g.k3 * (pg[1] - pa[1]) - g.k4 * va[1],
        )
        return [self.channel.command(time_s, own, ugv, u)]

    @property
    def descent_started_s(self) -> float | None:
        return self.channel.descent.started_s

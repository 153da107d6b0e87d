"""What an autopilot does when its setpoints stop: after `[link] lost_link_timeout_s` without an
obeyed setpoint it holds, the UAV braking to a hover (virtual acceleration -k v, k =
`[link] lost_link_brake_1_s`, recomputed from its own state every link tick) and the UGV stopping
(zero velocity). The first setpoint obeyed again ends the hold. Only an external link can go
silent; the in-process link delivers every setpoint, so `rvz simulate` never needs this.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rvzcli.core.signals import Setpoint, SetpointKind
from rvzcli.link.endpoints import VehicleEndpoint


@dataclass(slots=True)
class LostLinkEpisode:
    start_s: float  # simulated time the hold began
    end_s: float | None = None  # when a setpoint was obeyed again (None: still holding at the end)


@dataclass(slots=True)
class LostLinkFailsafe:
    endpoint: VehicleEndpoint
    timeout_s: float
    brake_1_s: float
    episodes: list[LostLinkEpisode] = field(default_factory=list)
    _heard_s: float = 0.0  # last time a setpoint was obeyed (the run's start counts as heard)
    _accepted: int = 0

    @property
    def holding(self) -> bool:
        return bool(self.episodes) and self.episodes[-1].end_s is None

    def update(self, time_s: float) -> Setpoint | None:
        """Call once per link tick after the setpoints arrived; the hold setpoint, if holding."""
        if self.endpoint.setpoints_accepted != self._accepted:
            self._accepted = self.endpoint.setpoints_accepted
            self._heard_s = time_s
            if self.holding:
                self.episodes[-1].end_s = time_s
            return None
        if not self.holding and time_s - self._heard_s < self.timeout_s - 1e-9:
            return None
        if not self.holding:
            self.episodes.append(LostLinkEpisode(time_s))
        vehicle = self.endpoint.vehicle
        if vehicle.accepts is SetpointKind.ACCELERATION:
            v = vehicle.telemetry(time_s).velocity_m_s
            hold = Setpoint(SetpointKind.ACCELERATION, (-self.brake_1_s * v[0], -self.brake_1_s * v[1],
                                                        -self.brake_1_s * v[2]))
        else:
            hold = Setpoint(SetpointKind.VELOCITY, (0.0, 0.0, 0.0))
        vehicle.hold(hold)
        return hold

    def held_s(self, end_s: float) -> float:
        """Total simulated time spent holding up to `end_s`."""
        return sum((e.end_s if e.end_s is not None else end_s) - e.start_s for e in self.episodes)

"""The controller interface and the two vehicle channels both rendezvous controllers share.

A channel turns a controller's feedback term into a full command for one vehicle: it adds the
virtual force of eq. (12) (eq. 15 / 18) and, for the UAV, the altitude PD descent.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from rvzcli.control.avoidance import virtual_force
from rvzcli.control.descent import Descent
from rvzcli.core.signals import SetpointKind, Telemetry, Vec3
from rvzcli.core.world import AvoidanceParams, Obstacle


@dataclass(frozen=True, slots=True)
class Command:
    """One setpoint for one vehicle, with its parts kept apart for logging and metrics.

    `feedback` is the controller's own term (u_g / u_a of eq. 16-17, v_g,e / v_a of eq. 13-14; for
    the UAV its z is the descent PD), `avoidance` is u_oa of eq. (12). The vehicle receives the sum.
    """

    target_system: int
    kind: SetpointKind
    feedback: Vec3
    avoidance: Vec3

    @property
    def total(self) -> Vec3:
        f, a = self.feedback, self.avoidance
        return (f[0] + a[0], f[1] + a[1], f[2] + a[2])


class Controller(Protocol):
    """A rendezvous controller: one MAVLink system that commands one or more vehicles."""

    name: str
    system_id: int

    def update(self, time_s: float, known: Mapping[int, Telemetry]) -> list[Command]:
        """Commands for this tick, from the latest telemetry received per vehicle system id."""
        ...

    @property
    def descent_started_s(self) -> float | None:
        """When this controller started the UAV's descent, if it commands the UAV and has."""
        ...


def horizontal_distance(a: Vec3, b: Vec3) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


@dataclass(slots=True)
class UgvChannel:
    """Builds the UGV's velocity command: feedback plus the planar virtual force (UGV at z = 0)."""

    system_id: int
    obstacles: Sequence[Obstacle]
    avoidance: AvoidanceParams

    def command(self, own: Telemetry, feedback_xy: tuple[float, float]) -> Command:
        x, y = own.position_m[0], own.position_m[1]
        fx, fy, _ = virtual_force((x, y, 0.0), self.obstacles, self.avoidance)
        return Command(
            self.system_id, SetpointKind.VELOCITY, (feedback_xy[0], feedback_xy[1], 0.0),
            (fx, fy, 0.0),
        )


@dataclass(slots=True)
class UavChannel:
    """Builds the UAV's acceleration command: horizontal feedback, descent PD, 3-D virtual force."""

    system_id: int
    obstacles: Sequence[Obstacle]
    avoidance: AvoidanceParams
    descent: Descent

    def command(
        self, time_s: float, own: Telemetry, ugv: Telemetry, feedback_xy: tuple[float, float]
    ) -> Command:
        separation = horizontal_distance(own.position_m, ugv.position_m)
        vertical = self.descent.vertical_acceleration(time_s, own, separation)
        force = virtual_force(own.position_m, self.obstacles, self.avoidance)
        return Command(
            self.system_id, SetpointKind.ACCELERATION, (feedback_xy[0], feedback_xy[1], vertical),
            force,
        )

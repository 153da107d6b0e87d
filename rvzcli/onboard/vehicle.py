"""The interface every simulated vehicle offers to the simulation loop and to its link endpoint."""

from __future__ import annotations

from typing import Protocol

from rvzcli.core.signals import Setpoint, SetpointKind, Telemetry, Vec3, VehicleKind


class Vehicle(Protocol):
    kind: VehicleKind
    accepts: SetpointKind

    def hold(self, setpoint: Setpoint) -> None:
        """Latch a new setpoint; it is obeyed until the next one arrives."""

    def step(self, dt_s: float) -> None:
        """Advance the plant by one integration step with the held setpoint."""

    def telemetry(self, time_s: float) -> Telemetry:
        """The vehicle's own report of its state (what LOCAL_POSITION_NED and ATTITUDE carry)."""

    @property
    def position_m(self) -> Vec3:
        """True position, paper frame. Read only by the loop and the metrics, never by controllers."""

    def is_finite(self) -> bool: ...

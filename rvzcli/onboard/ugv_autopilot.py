"""The skid-steer vehicle's autopilot: input-output feedback linearisation, eq. (9).

The setpoint is the virtual velocity v_g of eq. (10) in the paper frame. The autopilot inverts the
kinematics with its constant approximation x0 of the ICR; the plant moves with its own x_icr. When
the two are equal the point (x, y) is an exact single integrator, dx/dt = v_g.

The heading is the internal (zero) dynamics: dpsi/dt = |v_g| / x0 * sin(psi - angle(v_g)). With
x0 < 0 (the ICR behind the tracked point) the heading turns into the direction of travel and the
vehicle drives forward; with x0 > 0 it settles pointing backwards and the vehicle reverses.
"""

from __future__ import annotations

import math

from rvzcli.core.signals import Setpoint, SetpointKind, Telemetry, Vec3, VehicleKind
from rvzcli.models import skid_steer as ss
from rvzcli.models.integrate import rk4_step


def autopilot_inputs(heading_rad: float, velocity: Vec3, x0_m: float) -> tuple[float, float]:
    """Eq. (9): (v_x, w) for the virtual velocity (v_g1, v_g2)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return c * velocity[0] + s * velocity[1], (s * velocity[0] - c * velocity[1]) / x0_m


class SkidSteerVehicle:
    """Skid-steer plant plus eq. (9) autopilot; obeys planar velocity setpoints."""

    kind = VehicleKind.UGV
    accepts = SetpointKind.VELOCITY

    def __init__(
        self, params: ss.SkidSteerParams, x0_m: float, position_m: tuple[float, float],
        heading_rad: float,
    ) -> None:
        self.params = params
        self.x0_m = x0_m
        self.state = ss.initial_state(position_m, heading_rad)
        self.velocity_setpoint: Vec3 = (0.0, 0.0, 0.0)
        self._last_velocity: Vec3 = (0.0, 0.0, 0.0)

    def hold(self, setpoint: Setpoint) -> None:
        self.velocity_setpoint = setpoint.vector

    def closed_loop(self, s: list[float]) -> list[float]:
        """Plant plus eq. (9) as one ODE (a continuous-time inner loop, evaluated at every stage)."""
        v_x, w = autopilot_inputs(s[ss.PSI], self.velocity_setpoint, self.x0_m)
        return ss.derivative(s, v_x, w, self.params)

    def step(self, dt_s: float) -> None:
        self.state = rk4_step(self.closed_loop, self.state, dt_s)
        d = self.closed_loop(self.state)
        self._last_velocity = (d[ss.X], d[ss.Y], 0.0)

    def telemetry(self, time_s: float) -> Telemetry:
        x, y, psi = self.state
        return Telemetry(
            time_s=time_s, position_m=(x, y, 0.0), velocity_m_s=self._last_velocity, yaw_rad=psi
        )

    @property
    def position_m(self) -> Vec3:
        return (self.state[ss.X], self.state[ss.Y], 0.0)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in self.state)

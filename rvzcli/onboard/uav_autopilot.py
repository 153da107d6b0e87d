"""The quadrotor's autopilot: altitude feedback linearisation, eq. (7) and an inner PD attitude loop.

The setpoint is the virtual acceleration [v_a,1, v_a,2, v_z] of eq. (4)/(6) in the paper frame.
Eq. (5) as printed divides by cos(phi) sin(theta), which is singular at hover; the feedback
linearising thrust is U1 = m (v_z + g) / (cos(phi) cos(theta)), used here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rvzcli.core.signals import Setpoint, SetpointKind, Telemetry, Vec3, VehicleKind
from rvzcli.models import quadrotor as quad
from rvzcli.models.integrate import rk4_step

# Beyond this tilt the altitude linearisation loses authority; cap the commanded angles (and the
# thrust divisor) so a wild setpoint cannot flip the vehicle. Far above anything the paper's gains ask.
MAX_TILT_RAD = math.radians(35.0)


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """PD gains of the inner loop, as angular-acceleration gains: torque = I/l * (kp e - kd rate)."""

    kp_1_s2: float
    kd_1_s: float
    yaw_kp_1_s2: float
    yaw_kd_1_s: float


def autopilot_inputs(
    s: list[float], accel: Vec3, yaw_setpoint_rad: float, p: quad.QuadrotorParams, g: AttitudeGains
) -> tuple[float, float, float, float]:
    """U1..U4 for state `s` and virtual accelerations `accel` = (v_a1, v_a2, v_z)."""
    phi, theta, psi = s[quad.PHI], s[quad.THETA], s[quad.PSI]
    tilt = max(math.cos(phi) * math.cos(theta), math.cos(MAX_TILT_RAD))
    u1 = max(p.mass_kg * (accel[2] + p.gravity_m_s2) / tilt, 0.0)
    # Eq. (7): [theta_d, phi_d] = m/U1 [[c, s], [s, -c]] v_a. Use the hover thrust if U1 is ~0.
    scale = p.mass_kg / max(u1, 1e-3 * p.mass_kg * p.gravity_m_s2)
    c, sn = math.cos(psi), math.sin(psi)
    theta_d = _clamp(scale * (c * accel[0] + sn * accel[1]), MAX_TILT_RAD)
    phi_d = _clamp(scale * (sn * accel[0] - c * accel[1]), MAX_TILT_RAD)
    arm = p.arm_length_m
    u2 = p.inertia_x_kg_m2 / arm * (g.kp_1_s2 * (phi_d - phi) - g.kd_1_s * s[quad.PHID])
    u3 = p.inertia_y_kg_m2 / arm * (g.kp_1_s2 * (theta_d - theta) - g.kd_1_s * s[quad.THETAD])
    yaw_error = math.remainder(yaw_setpoint_rad - psi, math.tau)
    u4 = p.inertia_z_kg_m2 / arm * (g.yaw_kp_1_s2 * yaw_error - g.yaw_kd_1_s * s[quad.PSID])
    return u1, u2, u3, u4


def _clamp(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


class QuadrotorVehicle:
    """Quadrotor plant plus autopilot; obeys acceleration setpoints, holds its initial heading."""

    kind = VehicleKind.UAV
    accepts = SetpointKind.ACCELERATION

    def __init__(
        self,
        params: quad.QuadrotorParams,
        gains: AttitudeGains,
        position_m: Vec3,
        yaw_rad: float,
    ) -> None:
        self.params = params
        self.gains = gains
        self.state = quad.initial_state(position_m, yaw_rad)
        self.yaw_setpoint_rad = yaw_rad
        # Until a first setpoint arrives: hover (zero virtual acceleration).
        self.accel_setpoint: Vec3 = (0.0, 0.0, 0.0)

    def hold(self, setpoint: Setpoint) -> None:
        self.accel_setpoint = setpoint.vector

    def closed_loop(self, s: list[float]) -> list[float]:
        """Plant plus autopilot as one ODE: the autopilot is a continuous-time inner loop, so it
        is evaluated at every Runge-Kutta stage (far faster than the link, as on a real autopilot)."""
        accel, params = self.accel_setpoint, self.params
        u1, u2, u3, u4 = autopilot_inputs(s, accel, self.yaw_setpoint_rad, params, self.gains)
        return quad.derivative(s, u1, u2, u3, u4, params)

    def step(self, dt_s: float) -> None:
        self.state = rk4_step(self.closed_loop, self.state, dt_s)

    def telemetry(self, time_s: float) -> Telemetry:
        s = self.state
        return Telemetry(
            time_s=time_s,
            position_m=(s[quad.X], s[quad.Y], s[quad.Z]),
            velocity_m_s=(s[quad.XD], s[quad.YD], s[quad.ZD]),
            roll_rad=s[quad.PHI],
            pitch_rad=s[quad.THETA],
            yaw_rad=s[quad.PSI],
        )

    @property
    def position_m(self) -> Vec3:
        s = self.state
        return (s[quad.X], s[quad.Y], s[quad.Z])

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in self.state)

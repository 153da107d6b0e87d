"""The quadrotor's autopilot: altitude feedback linearisation, eq. (7) and an inner PD attitude loop.

The setpoint is the virtual acceleration [v_a,1, v_a,2, v_z] of eq. (4)/(6) in the paper frame.
Eq. (5) as printed divides by cos(phi) sin(theta), which is singular at hover; the feedback
linearising thrust is U1 = m (v_z + g) / (cos(phi) cos(theta)), used here. Plant plus autopilot are
one ODE: the autopilot is a continuous inner loop, evaluated at every Runge-Kutta stage.

A vehicle's parameter row holds the plant's constants (models.quadrotor.Params) followed by the
autopilot's (`Params` below), its actuator limits (rvzcli.onboard.limits: +inf for none), the UAV's
linear drag and the air's velocity at it (wind), and the motors' thrust (the state of the first-order
thrust lag when `motor_time_constant_s` > 0).

Limits ([uav] keys): the total thrust U1 <= max_thrust_to_weight m g; the desired tilt
sqrt(theta_d^2 + phi_d^2) <= max_tilt_rad (a cap on the tilt, not on each angle); the attitude PD
as a rate loop whose desired rate is capped at max_body_rate_rad_s (each of roll, pitch, yaw, on
the Euler-angle rates eq. (2) integrates); the motors' thrust follows U1 with the time constant
motor_time_constant_s. Drag: the force -c (v - w) on the UAV [N], linear in the air-relative velocity
(rotor drag), c = drag_coefficient_kg_s, w the wind (rvzcli.models.wind).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.core.layout import end, layout
from rvzcli.core.numerics import remainder
from rvzcli.models import quadrotor as quad
from rvzcli.onboard import limits

Params = layout("UavAutopilotParams", [
    "attitude_kp_1_s2", "attitude_kd_1_s",  # PD gains as angular-acceleration gains: torque = I/l (kp e - kd rate)
    "yaw_kp_1_s2", "yaw_kd_1_s",
    "yaw_setpoint_rad",  # the heading held (the initial one)
    "cos_max_tilt", "max_tilt_rad",  # beyond this tilt the altitude linearisation loses authority: cap it
    "max_thrust_n", "max_body_rate_rad_s", "motor_time_constant_s",  # limits: +inf (0 for the lag) = none
    "drag_kg_s", "wind_x_m_s", "wind_y_m_s", "wind_z_m_s",  # linear drag -c (v - wind); the wind, set per step
    "thrust_n",  # the motors' thrust: the lag's state (unused without a lag)
], start=end(quad.Params))
PARAMS_SIZE = end(Params)

# Far above anything the paper's gains ask; a wild setpoint cannot flip the vehicle.
MAX_TILT_RAD = math.radians(35.0)
TAU = 2.0 * math.pi

f8 = nt.float64
F8 = nt.float64[::1]
T12, T6, T4 = nt.UniTuple(f8, 12), nt.UniTuple(f8, 6), nt.UniTuple(f8, 4)


def params_row(mass_kg: float, inertia_kg_m2: tuple[float, float, float], arm_length_m: float,
               gravity_m_s2: float, gains: tuple[float, float, float, float], yaw_rad: float, *,
               max_tilt_rad: float = MAX_TILT_RAD, max_thrust_to_weight: float = math.inf,
               max_body_rate_rad_s: float = math.inf, motor_time_constant_s: float = 0.0,
               drag_kg_s: float = 0.0) -> np.ndarray:
    """The vehicle's parameter row: plant constants, then the autopilot's, its limits (inf: none) and
    drag; the motors start at the hover thrust."""
    row = np.zeros(PARAMS_SIZE)
    row[quad.Params.mass_kg], row[quad.Params.arm_length_m], row[quad.Params.gravity_m_s2] = \
        mass_kg, arm_length_m, gravity_m_s2
    row[quad.Params.inertia_x_kg_m2], row[quad.Params.inertia_y_kg_m2], row[quad.Params.inertia_z_kg_m2] = \
        inertia_kg_m2
    row[Params.attitude_kp_1_s2], row[Params.attitude_kd_1_s], row[Params.yaw_kp_1_s2], row[Params.yaw_kd_1_s] = \
        gains
    row[Params.yaw_setpoint_rad] = yaw_rad
    row[Params.cos_max_tilt], row[Params.max_tilt_rad] = math.cos(max_tilt_rad), max_tilt_rad
    row[Params.max_thrust_n] = max_thrust_to_weight * mass_kg * gravity_m_s2
    row[Params.max_body_rate_rad_s], row[Params.motor_time_constant_s] = max_body_rate_rad_s, motor_time_constant_s
    row[Params.drag_kg_s], row[Params.thrust_n] = drag_kg_s, mass_kg * gravity_m_s2
    return row


@njit(cache=True, _nrt=False, inline="always")
def limited_inputs(s: tuple, trig: tuple, accel: np.ndarray, p: np.ndarray) -> tuple:
    """U1..U4 for state `s` and virtual accelerations `accel` = (v_a1, v_a2, v_z), and the limits
    that were active (rvzcli.onboard.limits bits)."""
    cphi, _, cth, _, cpsi, spsi = trig
    mass, g = p[quad.Params.mass_kg], p[quad.Params.gravity_m_s2]
    tilt = max(cphi * cth, p[Params.cos_max_tilt])
    u1 = max(mass * (accel[2] + g) / tilt, 0.0)
    flags = 0
    if u1 > p[Params.max_thrust_n]:
        u1, flags = p[Params.max_thrust_n], limits.THRUST
    # Eq. (7): [theta_d, phi_d] = m/U1 [[c, s], [s, -c]] v_a, with U1 floored at 1e-3 of the hover thrust
    # (a free-fall command would divide by zero; the tilt cap then bounds the angles).
    scale = mass / max(u1, 1e-3 * mass * g)
    theta_d, phi_d, capped = limits.tilt(scale * (cpsi * accel[0] + spsi * accel[1]),
                                         scale * (spsi * accel[0] - cpsi * accel[1]), p[Params.max_tilt_rad])
    arm, kp, kd = p[quad.Params.arm_length_m], p[Params.attitude_kp_1_s2], p[Params.attitude_kd_1_s]
    rate = p[Params.max_body_rate_rad_s]
    roll, r1 = limits.rate_pd(kp, kd, phi_d - s[6], s[7], rate)
    pitch, r2 = limits.rate_pd(kp, kd, theta_d - s[8], s[9], rate)
    yaw_error = remainder(p[Params.yaw_setpoint_rad] - s[10], TAU)
    yaw, r3 = limits.rate_pd(p[Params.yaw_kp_1_s2], p[Params.yaw_kd_1_s], yaw_error, s[11], rate)
    u2 = p[quad.Params.inertia_x_kg_m2] / arm * roll
    u3 = p[quad.Params.inertia_y_kg_m2] / arm * pitch
    u4 = p[quad.Params.inertia_z_kg_m2] / arm * yaw
    flags |= (limits.TILT if capped else 0) | (limits.BODY_RATE if r1 or r2 or r3 else 0)
    return u1, u2, u3, u4, flags


@njit(cache=True, _nrt=False)
def inputs(s: tuple, trig: tuple, accel: np.ndarray, p: np.ndarray) -> tuple:
    """U1..U4 for state `s` and virtual accelerations `accel` = (v_a1, v_a2, v_z)."""
    u1, u2, u3, u4, _ = limited_inputs(s, trig, accel, p)
    return u1, u2, u3, u4


@njit(cache=True, _nrt=False, inline="always")
def lagged_loop(s: tuple, thrust: float, accel: np.ndarray, p: np.ndarray) -> tuple:
    """Plant plus autopilot as one ODE, with the motors' thrust `thrust` as a 13th state when there is
    a lag: (the 12 derivatives, d thrust / dt, the active limits' flags)."""
    trig = quad.attitude_trig(s)
    u1, u2, u3, u4, flags = limited_inputs(s, trig, accel, p)
    tau, d_thrust = p[Params.motor_time_constant_s], 0.0
    if tau > 0.0:
        u1, d_thrust = thrust, (u1 - thrust) / tau
    d = quad.derivative(s, trig, u1, u2, u3, u4, p)
    c = p[Params.drag_kg_s]
    if c != 0.0:
        k = c / p[quad.Params.mass_kg]
        d = (d[0], d[1] - k * (s[1] - p[Params.wind_x_m_s]), d[2], d[3] - k * (s[3] - p[Params.wind_y_m_s]),
             d[4], d[5] - k * (s[5] - p[Params.wind_z_m_s]), d[6], d[7], d[8], d[9], d[10], d[11])
    return d, d_thrust, flags


@njit(cache=True, _nrt=False)
def closed_loop(s: tuple, accel: np.ndarray, p: np.ndarray) -> tuple:
    """Plant plus autopilot as one ODE (the motors' thrust from the parameter row when lagged)."""
    return lagged_loop(s, p[Params.thrust_n], accel, p)[0]


@njit(cache=True, _nrt=False, inline="always")
def _stage(s: tuple, h: float, k: tuple) -> tuple:
    """s + h k, element-wise (RK4's stage state)."""
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4],
            s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7], s[8] + h * k[8], s[9] + h * k[9],
            s[10] + h * k[10], s[11] + h * k[11])


@njit(cache=True, _nrt=False)
def step(state: np.ndarray, dt: float, accel: np.ndarray, p: np.ndarray) -> int:
    """One classical RK4 step of plant plus autopilot (and the motors' lag), in place, the setpoint
    held over the step. Returns the limits active at the step's start (rvzcli.onboard.limits bits)."""
    s = state
    x = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11])
    f0 = p[Params.thrust_n]
    k1, t1, flags = lagged_loop(x, f0, accel, p)
    k2, t2, _ = lagged_loop(_stage(x, 0.5 * dt, k1), f0 + 0.5 * dt * t1, accel, p)
    k3, t3, _ = lagged_loop(_stage(x, 0.5 * dt, k2), f0 + 0.5 * dt * t2, accel, p)
    k4, t4, _ = lagged_loop(_stage(x, dt, k3), f0 + dt * t3, accel, p)
    sixth = dt / 6.0
    for i in range(12):
        s[i] = x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    p[Params.thrust_n] = f0 + sixth * (t1 + 2.0 * t2 + 2.0 * t3 + t4)
    return flags


@njit(cache=True, _nrt=False)
def report(state: np.ndarray) -> tuple:
    """What the vehicle reports of itself (paper frame): position, velocity, roll, pitch, yaw."""
    s = state
    return (s[0], s[2], s[4], s[1], s[3], s[5], s[6], s[8], s[10])

"""The quadrotor's autopilot: altitude feedback linearisation, eq. (7) and an inner PD attitude loop.

The setpoint is the virtual acceleration [v_a,1, v_a,2, v_z] of eq. (4)/(6) in the paper frame.
Eq. (5) as printed divides by cos(phi) sin(theta), which is singular at hover; the feedback
linearising thrust is U1 = m (v_z + g) / (cos(phi) cos(theta)), used here. Plant plus autopilot are
one ODE: the autopilot is a continuous inner loop, evaluated at every Runge-Kutta stage.

A vehicle's parameter row holds the plant's constants (models.quadrotor.Params) followed by the
autopilot's (`Params` below).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.core.layout import end, layout
from rvzcli.core.numerics import remainder
from rvzcli.models import quadrotor as quad

Params = layout("UavAutopilotParams", [
    "attitude_kp_1_s2", "attitude_kd_1_s",  # PD gains as angular-acceleration gains: torque = I/l (kp e - kd rate)
    "yaw_kp_1_s2", "yaw_kd_1_s",
    "yaw_setpoint_rad",  # the heading held (the initial one)
    "cos_max_tilt", "max_tilt_rad",  # beyond this tilt the altitude linearisation loses authority: cap it
], start=end(quad.Params))
PARAMS_SIZE = end(Params)

# Far above anything the paper's gains ask; a wild setpoint cannot flip the vehicle.
MAX_TILT_RAD = math.radians(35.0)
TAU = 2.0 * math.pi

f8 = nt.float64
F8 = nt.float64[::1]
T12, T6, T4 = nt.UniTuple(f8, 12), nt.UniTuple(f8, 6), nt.UniTuple(f8, 4)


def params_row(mass_kg: float, inertia_kg_m2: tuple[float, float, float], arm_length_m: float,
               gravity_m_s2: float, gains: tuple[float, float, float, float], yaw_rad: float) -> np.ndarray:
    """The vehicle's parameter row: plant constants, then the autopilot's."""
    row = np.zeros(PARAMS_SIZE)
    row[quad.Params.mass_kg], row[quad.Params.arm_length_m], row[quad.Params.gravity_m_s2] = \
        mass_kg, arm_length_m, gravity_m_s2
    row[quad.Params.inertia_x_kg_m2], row[quad.Params.inertia_y_kg_m2], row[quad.Params.inertia_z_kg_m2] = \
        inertia_kg_m2
    row[Params.attitude_kp_1_s2], row[Params.attitude_kd_1_s], row[Params.yaw_kp_1_s2], row[Params.yaw_kd_1_s] = \
        gains
    row[Params.yaw_setpoint_rad] = yaw_rad
    row[Params.cos_max_tilt], row[Params.max_tilt_rad] = math.cos(MAX_TILT_RAD), MAX_TILT_RAD
    return row


@njit(cache=True, _nrt=False)
def inputs(s: tuple, trig: tuple, accel: np.ndarray, p: np.ndarray) -> tuple:
    """U1..U4 for state `s` and virtual accelerations `accel` = (v_a1, v_a2, v_z)."""
    cphi, _, cth, _, cpsi, spsi = trig
    mass, g = p[quad.Params.mass_kg], p[quad.Params.gravity_m_s2]
    max_tilt = p[Params.max_tilt_rad]
    tilt = max(cphi * cth, p[Params.cos_max_tilt])
    u1 = max(mass * (accel[2] + g) / tilt, 0.0)
    # Eq. (7): [theta_d, phi_d] = m/U1 [[c, s], [s, -c]] v_a, with U1 floored at 1e-3 of the hover thrust
    # (a free-fall command would divide by zero; the tilt cap then bounds the angles).
    scale = mass / max(u1, 1e-3 * mass * g)
    theta_d = min(max(scale * (cpsi * accel[0] + spsi * accel[1]), -max_tilt), max_tilt)
    phi_d = min(max(scale * (spsi * accel[0] - cpsi * accel[1]), -max_tilt), max_tilt)
    arm, kp, kd = p[quad.Params.arm_length_m], p[Params.attitude_kp_1_s2], p[Params.attitude_kd_1_s]
    u2 = p[quad.Params.inertia_x_kg_m2] / arm * (kp * (phi_d - s[6]) - kd * s[7])
    u3 = p[quad.Params.inertia_y_kg_m2] / arm * (kp * (theta_d - s[8]) - kd * s[9])
    yaw_error = remainder(p[Params.yaw_setpoint_rad] - s[10], TAU)
    u4 = p[quad.Params.inertia_z_kg_m2] / arm * (p[Params.yaw_kp_1_s2] * yaw_error - p[Params.yaw_kd_1_s] * s[11])
    return u1, u2, u3, u4


@njit(cache=True, _nrt=False)
def closed_loop(s: tuple, accel: np.ndarray, p: np.ndarray) -> tuple:
    """Plant plus autopilot as one ODE."""
    trig = quad.attitude_trig(s)
    u1, u2, u3, u4 = inputs(s, trig, accel, p)
    return quad.derivative(s, trig, u1, u2, u3, u4, p)


@njit(cache=True, _nrt=False)
def _stage(s: tuple, h: float, k: tuple) -> tuple:
    """s + h k, element-wise (RK4's stage state)."""
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4],
            s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7], s[8] + h * k[8], s[9] + h * k[9],
            s[10] + h * k[10], s[11] + h * k[11])


@njit(cache=True, _nrt=False)
def step(state: np.ndarray, dt: float, accel: np.ndarray, p: np.ndarray) -> None:
    """One classical RK4 step of plant plus autopilot, in place, the setpoint held over the step."""
    s = state
    x = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11])
    k1 = closed_loop(x, accel, p)
    k2 = closed_loop(_stage(x, 0.5 * dt, k1), accel, p)
    k3 = closed_loop(_stage(x, 0.5 * dt, k2), accel, p)
    k4 = closed_loop(_stage(x, dt, k3), accel, p)
    sixth = dt / 6.0
    for i in range(12):
        s[i] = x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True, _nrt=False)
def report(state: np.ndarray) -> tuple:
    """What the vehicle reports of itself (paper frame): position, velocity, roll, pitch, yaw."""
    s = state
    return (s[0], s[2], s[4], s[1], s[3], s[5], s[6], s[8], s[10])

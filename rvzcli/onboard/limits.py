"""Actuator limits, each a saturation written once and used by the autopilots (uav_autopilot,
ugv_autopilot). An unlimited value is +inf: every comparison with it is false, so a vehicle without
limits computes exactly what it computed before limits existed (the golden tlogs hold).

Each function returns the limited value(s) and whether the limit was active (the metrics count the
time each limit is active: `LIMITED_*` bits)."""

from __future__ import annotations

import math

from numba import njit

# bits of the flags an autopilot step returns; bit i counts into VehicleFloats.limited_<i>_s
THRUST, TILT, BODY_RATE = 1, 2, 4  # UAV
SPEED, ACCEL, YAW_RATE = 1, 2, 4  # UGV
UAV_LIMITS = ("thrust", "tilt", "body_rate")
UGV_LIMITS = ("speed", "accel", "yaw_rate")


@njit(cache=True, _nrt=False, inline="always")
def tilt(theta_d: float, phi_d: float, max_tilt: float) -> tuple:
    """(theta_d, phi_d) scaled so that sqrt(theta_d^2 + phi_d^2) <= max_tilt [rad], and whether it was.
    The tilt of the Euler angles (phi, theta), acos(cos phi cos theta), is at most sqrt(phi^2 + theta^2)
    (a right spherical triangle's hypotenuse is shorter than the flat one's), so the desired tilt is
    at most max_tilt."""
    square = theta_d * theta_d + phi_d * phi_d
    if square <= max_tilt * max_tilt:
        return theta_d, phi_d, False
    k = max_tilt / math.sqrt(square)
    return theta_d * k, phi_d * k, True


@njit(cache=True, _nrt=False, inline="always")
def rate_pd(kp: float, kd: float, error: float, rate: float, max_rate: float) -> tuple:
    """An attitude PD's angular acceleration kp e - kd w, written as a rate loop kd (w_d - w) on the
    desired rate w_d = (kp / kd) e [rad/s]; with |w_d| above max_rate it tracks +-max_rate instead."""
    if abs(kp * error) <= kd * max_rate:
        return kp * error - kd * rate, False
    return kd * (math.copysign(max_rate, error) - rate), True


@njit(cache=True, _nrt=False, inline="always")
def planar_velocity(vx: float, vy: float, prev_x: float, prev_y: float, max_speed: float, max_step: float) -> tuple:
    """A ground vehicle's commanded velocity (paper frame) limited to |v| <= max_speed [m/s] and to a
    change of at most max_step [m/s] (max_accel * step) from the velocity it applied last step.
    Returns (vx, vy, flags)."""
    flags = 0
    square = vx * vx + vy * vy
    if square > max_speed * max_speed:
        k = max_speed / math.sqrt(square)
        vx, vy = vx * k, vy * k
        flags |= SPEED
    dx, dy = vx - prev_x, vy - prev_y
    square = dx * dx + dy * dy
    if square > max_step * max_step:
        k = max_step / math.sqrt(square)
        vx, vy = prev_x + dx * k, prev_y + dy * k
        flags |= ACCEL
    return vx, vy, flags

"""The skid-steer vehicle's autopilot: input-output feedback linearisation, eq. (9).

The setpoint is the virtual velocity v_g of eq. (10) in the paper frame. The autopilot inverts the
kinematics with its constant approximation x0 of the ICR; the plant moves with its own x_icr. When
the two are equal the point (x, y) is an exact single integrator, dx/dt = v_g.

The heading is the internal (zero) dynamics: dpsi/dt = |v_g| / x0 * sin(psi - angle(v_g)). With
x0 < 0 (the ICR behind the tracked point) the heading turns into the direction of travel and the
vehicle drives forward; with x0 > 0 it settles pointing backwards and the vehicle reverses.
A vehicle's parameter row holds models.skid_steer.Params, then `Params` below. The vehicle reports
as its velocity the derivative after its last step (`velocity` in its state row's extra slots).

Limits ([ugv] keys, rvzcli.onboard.limits; +inf = none): the velocity the autopilot applies is the
setpoint v_g with |v_g| <= max_speed_m_s, changed by at most max_accel_m_s2 * step from the one it
applied the step before (a vector rate limit on the tracked point's velocity, once per plant step;
`applied_*` in the parameter row), and eq. (9)'s yaw rate w is clipped to +-max_yaw_rate_rad_s (at
every RK4 stage; the point then no longer moves with v_g, which is what the saturation costs).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.core.layout import end, layout
from rvzcli.models import skid_steer as ss
from rvzcli.onboard import limits

Params = layout("UgvAutopilotParams", [
    "x0_m",
    "max_speed_m_s", "max_accel_m_s2", "max_yaw_rate_rad_s",  # limits: +inf = none
    "applied_vx", "applied_vy",  # the velocity applied in the last step (the acceleration limit's memory)
], start=end(ss.Params))
PARAMS_SIZE = end(Params)
Extra = layout("UgvReportedVelocity", ["vx", "vy"], start=ss.STATE_SIZE)
"""Slots after the plant state: the velocity the vehicle reports (the derivative after its last step)."""
STATE_SIZE = end(Extra)

f8 = nt.float64
F8 = nt.float64[::1]
T3 = nt.UniTuple(f8, 3)


def params_row(x_icr_m: float, x0_m: float, *, max_speed_m_s: float = math.inf, max_accel_m_s2: float = math.inf,
               max_yaw_rate_rad_s: float = math.inf) -> np.ndarray:
    row = np.zeros(PARAMS_SIZE)
    row[ss.Params.x_icr_m], row[Params.x0_m] = x_icr_m, x0_m
    row[Params.max_speed_m_s], row[Params.max_accel_m_s2] = max_speed_m_s, max_accel_m_s2
    row[Params.max_yaw_rate_rad_s] = max_yaw_rate_rad_s
    return row


@njit(cache=True, _nrt=False, inline="always")
def body_rates(s: tuple, velocity: np.ndarray, p: np.ndarray) -> tuple:
    """Eq. (9): cos psi, sin psi, the forward speed v_x and the yaw rate w (clipped to the limit) that
    move the tracked point with `velocity`, and whether the clip was active."""
    c, sn = math.cos(s[2]), math.sin(s[2])
    v_x = c * velocity[0] + sn * velocity[1]
    w = (sn * velocity[0] - c * velocity[1]) / p[Params.x0_m]
    limit = p[Params.max_yaw_rate_rad_s]
    if abs(w) > limit:
        return c, sn, v_x, math.copysign(limit, w), True
    return c, sn, v_x, w, False


@njit(cache=True, _nrt=False, inline="always")
def closed_loop(s: tuple, velocity: np.ndarray, p: np.ndarray) -> tuple:
    """Plant plus eq. (9) as one ODE (a continuous-time inner loop, evaluated at every stage)."""
    c, sn, v_x, w, _ = body_rates(s, velocity, p)
    return ss.derivative(c, sn, v_x, w, p)


@njit(cache=True, _nrt=False)
def step(state: np.ndarray, dt: float, setpoint: np.ndarray, p: np.ndarray) -> int:
    """One classical RK4 step, in place, with the setpoint limited (speed, acceleration) once for the
    step. Returns the limits active at the step's start (rvzcli.onboard.limits bits)."""
    vx, vy, flags = limits.planar_velocity(setpoint[0], setpoint[1], p[Params.applied_vx], p[Params.applied_vy],
                                           p[Params.max_speed_m_s], p[Params.max_accel_m_s2] * dt)
    p[Params.applied_vx], p[Params.applied_vy] = vx, vy
    velocity = (vx, vy)
    x = (state[0], state[1], state[2])
    if body_rates(x, velocity, p)[4]:
        flags |= limits.YAW_RATE
    k1 = closed_loop(x, velocity, p)
    h = 0.5 * dt
    k2 = closed_loop((x[0] + h * k1[0], x[1] + h * k1[1], x[2] + h * k1[2]), velocity, p)
    k3 = closed_loop((x[0] + h * k2[0], x[1] + h * k2[1], x[2] + h * k2[2]), velocity, p)
    k4 = closed_loop((x[0] + dt * k3[0], x[1] + dt * k3[1], x[2] + dt * k3[2]), velocity, p)
    sixth = dt / 6.0
    for i in range(3):
        state[i] = x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return flags


@njit(cache=True, _nrt=False)
def note_velocity(state: np.ndarray, velocity: np.ndarray, p: np.ndarray) -> None:
    """Keep the derivative at the current state, with the velocity applied last, as the velocity the
    vehicle reports (`velocity`, the setpoint, is what was applied when no limit changed it)."""
    d = closed_loop((state[0], state[1], state[2]), (p[Params.applied_vx], p[Params.applied_vy]), p)
    state[Extra.vx] = d[0]
    state[Extra.vy] = d[1]


@njit(cache=True, _nrt=False)
def report(state: np.ndarray) -> tuple:
    """Position (z = 0), the reported velocity, roll 0, pitch 0, heading."""
    return (state[0], state[1], 0.0, state[Extra.vx], state[Extra.vy], 0.0, 0.0, 0.0, state[2])

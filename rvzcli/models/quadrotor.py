"""The 12-state quadrotor of eq. (1)-(3).

State (paper order, eq. 1), z-up paper frame, SI units:
    [x, xdot, y, ydot, z, zdot, phi, phidot, theta, thetadot, psi, psidot]
Inputs: U1 total thrust [N], U2 / U3 / U4 torques about roll / pitch / yaw [N m] (as printed in
eq. 2 the torques are multiplied by the arm length l, so U2..U4 are forces at the arm [N]).
Compiled with numba; runs as plain Python under NUMBA_DISABLE_JIT=1 with the same results.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.core.layout import end, layout

State = layout("QuadrotorState", ["x", "xd", "y", "yd", "z", "zd", "phi", "phid", "theta", "thetad",
                                  "psi", "psid"])
STATE_SIZE = end(State)
Params = layout("QuadrotorParams", ["mass_kg", "inertia_x_kg_m2", "inertia_y_kg_m2", "inertia_z_kg_m2",
                                    "arm_length_m", "gravity_m_s2"])
"""Physical constants (experiments/*.toml says where the values come from)."""

f8 = nt.float64
T12, T6 = nt.UniTuple(f8, 12), nt.UniTuple(f8, 6)


def initial_state(position_m: tuple[float, float, float], yaw_rad: float) -> np.ndarray:
    """A quadrotor at rest at `position_m` (paper frame) with heading `yaw_rad`, level."""
    state = np.zeros(STATE_SIZE)
    state[State.x], state[State.y], state[State.z] = position_m
    state[State.psi] = yaw_rad
    return state


@njit(cache=True, _nrt=False, inline="always")
def attitude_trig(s: tuple) -> tuple:
    """cos and sin of phi, theta, psi: computed once per evaluation, shared with the autopilot."""
    phi, theta, psi = s[6], s[8], s[10]
    return (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi))


@njit(cache=True, _nrt=False, inline="always")
def derivative(s: tuple, trig: tuple, u1: float, u2: float, u3: float, u4: float, p: np.ndarray) -> tuple:
    """Time derivative of the state, eq. (2)-(3), with the inputs held constant."""
    cphi, sphi, cth, sth, cpsi, spsi = trig
    phid, thetad, psid = s[7], s[9], s[11]
    mass, g = p[Params.mass_kg], p[Params.gravity_m_s2]
    ix, iy, iz = p[Params.inertia_x_kg_m2], p[Params.inertia_y_kg_m2], p[Params.inertia_z_kg_m2]
    arm = p[Params.arm_length_m]
    thrust_acc = u1 / mass
    ux = cphi * sth * cpsi + sphi * spsi  # eq. (3a)
    uy = cphi * sth * spsi - sphi * cpsi  # eq. (3b)
    return (s[1], ux * thrust_acc, s[3], uy * thrust_acc, s[5], cphi * cth * thrust_acc - g,
            phid, thetad * psid * (iy - iz) / ix + arm / ix * u2,
            thetad, phid * psid * (iz - ix) / iy + arm / iy * u3,
            psid, thetad * phid * (ix - iy) / iz + arm / iz * u4)

"""The 12-state quadrotor of eq. (1)-(3).

State (paper order, eq. 1), z-up paper frame, SI units:
    [x, xdot, y, ydot, z, zdot, phi, phidot, theta, thetadot, psi, psidot]
Inputs: U1 total thrust [N], U2 / U3 / U4 torques about roll / pitch / yaw [N m] (as printed in
eq. 2 the torques are multiplied by the arm length l, so U2..U4 are forces at the arm [N]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

X, XD, Y, YD, Z, ZD, PHI, PHID, THETA, THETAD, PSI, PSID = range(12)
STATE_SIZE = 12


@dataclass(frozen=True, slots=True)
class QuadrotorParams:
    """Physical constants of the quadrotor (see experiments/*.toml for where the values come from)."""

    mass_kg: float
    inertia_x_kg_m2: float
    inertia_y_kg_m2: float
    inertia_z_kg_m2: float
    arm_length_m: float
    gravity_m_s2: float


def initial_state(position_m: tuple[float, float, float], yaw_rad: float) -> list[float]:
    """A quadrotor at rest at `position_m` (paper frame) with heading `yaw_rad`, level."""
    state = [0.0] * STATE_SIZE
    state[X], state[Y], state[Z] = position_m
    state[PSI] = yaw_rad
    return state


def derivative(
    state: list[float], u1: float, u2: float, u3: float, u4: float, p: QuadrotorParams
) -> list[float]:
    """Time derivative of the state, eq. (2)-(3), with the inputs held constant."""
    phi, phid = state[PHI], state[PHID]
    theta, thetad = state[THETA], state[THETAD]
    psi, psid = state[PSI], state[PSID]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    thrust_acc = u1 / p.mass_kg
    ux = cphi * sth * cpsi + sphi * spsi  # eq. (3a)
    uy = cphi * sth * spsi - sphi * cpsi  # eq. (3b)
    ix, iy, iz, arm = p.inertia_x_kg_m2, p.inertia_y_kg_m2, p.inertia_z_kg_m2, p.arm_length_m
    return [
        state[XD],
        ux * thrust_acc,
        state[YD],
        uy * thrust_acc,
        state[ZD],
        cphi * cth * thrust_acc - p.gravity_m_s2,
        phid,
        thetad * psid * (iy - iz) / ix + arm / ix * u2,
        thetad,
        phid * psid * (iz - ix) / iy + arm / iy * u3,
        psid,
        thetad * phid * (ix - iy) / iz + arm / iz * u4,
    ]

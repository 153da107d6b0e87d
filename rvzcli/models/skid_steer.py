"""Skid-steered ground vehicle kinematics, eq. (8).

State: [x, y, psi] in the paper frame (x east, y north) [m, m, rad], psi measured from +x.
Inputs: v_x forward speed of the body frame [m/s], w yaw rate [rad/s].
x_icr is the x coordinate of the instantaneous centre of rotation in the body frame [m]; it is a
property of the plant (terrain, tyres) and need not equal the controller's approximation x0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

X, Y, PSI = range(3)
STATE_SIZE = 3


@dataclass(frozen=True, slots=True)
class SkidSteerParams:
    x_icr_m: float


def initial_state(position_m: tuple[float, float], heading_rad: float) -> list[float]:
    return [position_m[0], position_m[1], heading_rad]


def derivative(state: list[float], v_x: float, w: float, p: SkidSteerParams) -> list[float]:
    """Eq. (8)."""
    c, s = math.cos(state[PSI]), math.sin(state[PSI])
    return [c * v_x + p.x_icr_m * s * w, s * v_x - p.x_icr_m * c * w, w]

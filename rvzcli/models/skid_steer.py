"""Skid-steered ground vehicle kinematics, eq. (8).

State: [x, y, psi] in the paper frame (x east, y north) [m, m, rad], psi measured from +x.
Inputs: v_x forward speed of the body frame [m/s], w yaw rate [rad/s].
x_icr is the x coordinate of the instantaneous centre of rotation in the body frame [m]; it is a
property of the plant (terrain, tyres) and need not equal the controller's approximation x0.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.core.layout import end, layout

State = layout("SkidSteerState", ["x", "y", "psi"])
STATE_SIZE = end(State)
Params = layout("SkidSteerParams", ["x_icr_m"])

f8 = nt.float64
T3 = nt.UniTuple(f8, 3)


def initial_state(position_m: tuple[float, float], heading_rad: float) -> np.ndarray:
    return np.array([position_m[0], position_m[1], heading_rad])


@njit(cache=True, _nrt=False, inline="always")
def derivative(c: float, s: float, v_x: float, w: float, p: np.ndarray) -> tuple:
    """Eq. (8), given c = cos(psi) and s = sin(psi) (the autopilot computes them once for both)."""
    x_icr = p[Params.x_icr_m]
    return (c * v_x + x_icr * s * w, s * v_x - x_icr * c * w, w)

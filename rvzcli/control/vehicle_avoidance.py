"""The other vehicles as moving obstacles: eq. (12)'s virtual force from what a controller heard of them.

Every vehicle's body is a sphere of `vehicle_radius_m`; two bodies touch when their centres are
2 r apart, so the clearance is d = |p_i - p_k| - 2 r (the geometric clearance: the paper's r^2 form
is for its fixed obstacles). The force acts while 0 < d < q (q = [avoidance] vehicle_safe_distance_m)
with the same factor as the obstacles' (rvzcli.control.avoidance.repulsion_gain). Positions are the
`Known` rows the controller received (paper frame; a UGV reports z = 0): UAV-UAV and UAV-UGV in 3-D,
UGV-UGV in the plane (both at z = 0); a UGV keeps the x, y part of its force.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rvzcli.control.avoidance import repulsion_gain

X, Y, Z = 1, 2, 3  # Known's x_m, y_m, z_m (rvzcli.control.base.Known; that module imports this one)


@njit(cache=True, _nrt=False)
def one_vehicle_force(dx: float, dy: float, dz: float, fcr: float, q: float, body: float) -> tuple[float, float, float]:
    """u_oa from one vehicle at offset (dx, dy, dz) = p_i - p_k [m]; `body` = 2 vehicle_radius_m."""
    if abs(dx) >= q + body:  # d >= |dx| - 2 r >= q: out of range
        return 0.0, 0.0, 0.0
    d = math.sqrt(dx * dx + dy * dy + dz * dz) - body
    if not 0.0 < d < q:
        return 0.0, 0.0, 0.0
    gain = repulsion_gain(d, fcr, q)
    return gain * dx, gain * dy, gain * dz


@njit(cache=True, _nrt=False)
def vehicle_force(x: float, y: float, z: float, known: np.ndarray, first: int, count: int, fcr: float, q: float,
                  radius_m: float) -> tuple[float, float, float]:
    """u_oa at (x, y, z) [m] from the vehicles in known[first:first + count], summed."""
    fx = fy = fz = 0.0
    for i in range(first, first + count):
        gx, gy, gz = one_vehicle_force(x - known[i, X], y - known[i, Y], z - known[i, Z], fcr, q, 2.0 * radius_m)
        fx += gx
        fy += gy
        fz += gz
    return fx, fy, fz

"""A box (a wall, a building): centre c, edges size_m = (s_x, s_y, s_z) along its own axes, turned by
yaw_rad about z (counter-clockwise from east).

Signed distance, in the box's frame l = R(-yaw) (p - c) with q = |l| - s/2 per axis: outside,
d = |max(q, 0)| (to the nearest face, edge or corner); inside, d = max(q_x, q_y, q_z) (negative).
The gradient is the unit vector from the nearest point of the box (outside) or the normal of the
nearest face (inside), turned back to the paper frame."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rvzcli.core.shapes.row import ObstacleColumns as C


@njit(cache=True, _nrt=False)
def distance(row: np.ndarray, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """(d [m], and the unit gradient of d: nx, ny, nz) at the point (x, y, z) [m], paper frame."""
    c, s = row[C.cos_yaw], row[C.sin_yaw]
    dx, dy, dz = x - row[C.x_m], y - row[C.y_m], z - row[C.z_m]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    sx, sy, sz = (1.0 if lx >= 0.0 else -1.0), (1.0 if ly >= 0.0 else -1.0), (1.0 if dz >= 0.0 else -1.0)
    qx, qy, qz = abs(lx) - row[C.half_x_m], abs(ly) - row[C.half_y_m], abs(dz) - row[C.half_z_m]
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    outside = math.sqrt(ox * ox + oy * oy + oz * oz)
    if outside > 0.0:
        gx, gy, gz = sx * ox / outside, sy * oy / outside, sz * oz / outside
        d = outside
    elif qx >= qy and qx >= qz:
        gx, gy, gz, d = sx, 0.0, 0.0, qx
    elif qy >= qz:
        gx, gy, gz, d = 0.0, sy, 0.0, qy
    else:
        gx, gy, gz, d = 0.0, 0.0, sz, qz
    return d, c * gx - s * gy, s * gx + c * gy, gz

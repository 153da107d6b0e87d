"""A vertical cylinder (a tree, a post): axis through the centre (x, y) along z, radius r, from
z - h/2 to z + h/2 (h: height_m; a cylinder standing on the ground has its centre at z = h/2).

Signed distance: with rho the horizontal distance from the axis, a = rho - r, b = |z - z_c| - h/2:
outside the rim (a > 0 and b > 0) d = sqrt(a^2 + b^2); otherwise d = max(a, b) (beside the side
wall, above the top, or inside, negative). The gradient is the unit vector of the nearest feature."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rvzcli.core.shapes.row import ObstacleColumns as C


@njit(cache=True, _nrt=False)
def distance(row: np.ndarray, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """(d [m], and the unit gradient of d: nx, ny, nz) at the point (x, y, z) [m], paper frame."""
    dx, dy, dz = x - row[C.x_m], y - row[C.y_m], z - row[C.z_m]
    rho = math.sqrt(dx * dx + dy * dy)
    ux, uy = (dx / rho, dy / rho) if rho > 0.0 else (1.0, 0.0)
    sz = 1.0 if dz >= 0.0 else -1.0
    a, b = rho - row[C.radius_m], abs(dz) - row[C.half_height_m]
    if a > 0.0 and b > 0.0:
        d = math.sqrt(a * a + b * b)
        return d, a / d * ux, a / d * uy, b / d * sz
    if a >= b:
        return a, ux, uy, 0.0
    return b, 0.0, 0.0, sz

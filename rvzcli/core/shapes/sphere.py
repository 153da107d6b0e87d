"""A sphere: centre c, radius r. Signed distance d(p) = |p - c| - r (negative inside); gradient
(p - c) / |p - c| (any unit vector at the centre: (1, 0, 0))."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rvzcli.core.shapes.row import ObstacleColumns as C


@njit(cache=True, _nrt=False)
def distance(row: np.ndarray, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """(d [m], and the unit gradient of d: nx, ny, nz) at the point (x, y, z) [m], paper frame."""
    dx, dy, dz = x - row[C.x_m], y - row[C.y_m], z - row[C.z_m]
    centre = math.sqrt(dx * dx + dy * dy + dz * dz)
    if centre == 0.0:
        return -row[C.radius_m], 1.0, 0.0, 0.0
    return centre - row[C.radius_m], dx / centre, dy / centre, dz / centre

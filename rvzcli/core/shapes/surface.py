"""The distance to an obstacle's surface, whatever its shape: the shape file's function, chosen by
the row's shape code (rvzcli.core.shapes.row). A new shape is its own file plus one line here."""

from __future__ import annotations

import numpy as np
from numba import njit

from rvzcli.core.shapes import box, cylinder, sphere
from rvzcli.core.shapes.row import BOX, CYLINDER, ObstacleColumns


@njit(cache=True, _nrt=False)
def distance(row: np.ndarray, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """(signed distance d [m] from (x, y, z) to the obstacle's surface, negative inside; the unit
    gradient of d, nx, ny, nz), paper frame."""
    shape = row[ObstacleColumns.shape]
    if shape == CYLINDER:
        return cylinder.distance(row, x, y, z)
    if shape == BOX:
        return box.distance(row, x, y, z)
    return sphere.distance(row, x, y, z)

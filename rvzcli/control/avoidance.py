"""The virtual force method, eq. (11)-(12), summed over every obstacle in range.

Eq. (11) as printed subtracts r^2 from the centre distance (`Clearance.PAPER`); the geometric
clearance |p - p_o| - r is offered as `Clearance.RADIUS`. The force acts while 0 < d < q: the factor
(1/d - 1/q) vanishes at d = q, which is what keeps it from chattering at the boundary. Inside
d <= 0 (the vehicle is in the obstacle, or within r^2 of its centre with the paper's clearance) the
force is off: eq. (12) is singular at d = 0 and reverses sign below it; a vehicle that gets there has
collided (the engine ends the run), so no force is defined for it.
Positions are in the paper frame; a ground vehicle is evaluated at z = 0 and keeps only the x, y part.
Obstacles are rows of `ObstacleColumns` (x, y, z [m], radius [m]).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from rvzcli.core.layout import layout
from rvzcli.core.world import Obstacle

ObstacleColumns = layout("ObstacleColumns", ["x_m", "y_m", "z_m", "radius_m"])


def obstacle_rows(obstacles: Sequence[Obstacle]) -> np.ndarray:
    """The obstacles as the engine holds them: one row of ObstacleColumns each."""
    rows = np.zeros((len(obstacles), len(ObstacleColumns)))
    for i, o in enumerate(obstacles):
        rows[i] = (*o.position_m, o.radius_m)
    return rows


@njit(cache=True, _nrt=False)
def clearance(dx: float, dy: float, dz: float, radius_m: float, paper_clearance: bool) -> float:
    """d_io of eq. (11) for the offset (dx, dy, dz) = p_i - p_o (or the surface distance)."""
    centre = math.sqrt(dx * dx + dy * dy + dz * dz)
    return centre - (radius_m * radius_m if paper_clearance else radius_m)


@njit(cache=True, _nrt=False)
def repulsion_gain(d: float, fcr: float, q: float) -> float:
    """Eq. (12)'s factor for a clearance d in (0, q): u_oa = gain * (p_i - p_o)."""
    return fcr / (d * d) * (1.0 / d - 1.0 / q) / d


@njit(cache=True, _nrt=False)
def virtual_force(x: float, y: float, z: float, obstacles: np.ndarray, fcr: float, q: float,
                  paper_clearance: bool) -> tuple[float, float, float]:
    """u_oa of eq. (12) at (x, y, z), summed over the obstacles whose clearance d is in (0, q)."""
    fx = fy = fz = 0.0
    for i in range(obstacles.shape[0]):
        ox, oy, oz, r = obstacles[i, 0], obstacles[i, 1], obstacles[i, 2], obstacles[i, 3]
        if abs(x - ox) >= q + max(r, r * r):  # d >= |x - x_o| - max(r, r^2) >= q: out of range (exact)
            continue
        d = clearance(x - ox, y - oy, z - oz, r, paper_clearance)  # eq. (11)
        if not 0.0 < d < q:
            continue
        gain = repulsion_gain(d, fcr, q)
        fx += gain * (x - ox)
        fy += gain * (y - oy)
        fz += gain * (z - oz)
    return fx, fy, fz

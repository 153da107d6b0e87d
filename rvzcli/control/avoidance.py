"""The virtual force method, eq. (11)-(12), summed over every obstacle in range.

Eq. (11) as printed subtracts r^2 from the centre distance (`Clearance.PAPER`); the geometric
clearance |p - p_o| - r is offered as `Clearance.RADIUS`. The force acts while 0 < d < q: the factor
(1/d - 1/q) vanishes at d = q, which is what keeps it from chattering at the boundary. Inside
d <= 0 (the vehicle is in the obstacle, or within r^2 of its centre with the paper's clearance) the
force is off: eq. (12) is singular at d = 0 and reverses sign below it; a vehicle that gets there has
collided (the engine ends the run), so no force is defined for it.
Positions are in the paper frame; a ground vehicle is evaluated at z = 0 and keeps only the x, y part.
Obstacles are rows of `ObstacleColumns` (rvzcli.core.shapes.row: x, y, z [m], radius [m], shape, ...).

Cylinders and boxes: d is the signed distance to the surface (rvzcli.core.shapes) and p_o in eq. (12)
the surface's nearest point, so the force is F_cr / d^2 (1/d - 1/q) n with n the distance's unit
gradient (away from the surface); for a sphere with `Clearance.RADIUS` the two readings differ by
the factor |p - p_o| / d of eq. (12) as printed, which spheres keep.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rvzcli.core.shapes import surface
from rvzcli.core.shapes.row import SPHERE, ObstacleColumns, first_at_or_after, obstacle_rows

__all__ = ["ObstacleColumns", "clearance", "obstacle_force", "obstacle_rows", "virtual_force"]


@njit(cache=True, _nrt=False)
def clearance(dx: float, dy: float, dz: float, radius_m: float, paper_clearance: bool) -> float:
    """d_io of eq. (11) for the offset (dx, dy, dz) = p_i - p_o (or the surface distance)."""
    centre = math.sqrt(dx * dx + dy * dy + dz * dz)
    return centre - (radius_m * radius_m if paper_clearance else radius_m)


@njit(cache=True, _nrt=False)
def repulsion_gain(d: float, fcr: float, q: float) -> float:
    """Eq. (12)'s factor for a centre-distance clearance d in (0, q): u_oa = gain * (p_i - p_o)."""
    return fcr / (d * d) * (1.0 / d - 1.0 / q) / d


WINDOWED_FROM = 16  # obstacles from which virtual_force looks only at those near in x


@njit(cache=True, _nrt=False)
def virtual_force(x: float, y: float, z: float, obstacles: np.ndarray, fcr: float, q: float,
                  paper_clearance: bool) -> tuple[float, float, float]:
    """u_oa of eq. (12) at (x, y, z), summed over the obstacles whose clearance d is in (0, q), in
    the obstacles' order. Many standing obstacles (a fleet's): only those whose x lies within q plus
    the largest force reach (ObstacleColumns.force_reach_m) can act, found by bisection on the rows'
    index by x; the sum is the same to the bit (a term that does not act is +0.0, and two acting
    terms add in either order alike; with a third acting, the sum is taken again in order)."""
    n = obstacles.shape[0]
    if n < WINDOWED_FROM or obstacles[0, ObstacleColumns.indexed] == 0.0:
        return ordered_force(x, y, z, obstacles, fcr, q, paper_clearance)
    half = (q + obstacles[0, ObstacleColumns.force_reach_m]) * (1.0 + 1e-12) + 1e-9
    k = first_at_or_after(obstacles, x - half)
    fx = fy = fz = 0.0
    acting = 0
    while k < n and obstacles[k, ObstacleColumns.sorted_x_m] <= x + half:
        gx, gy, gz = obstacle_force(obstacles[int(obstacles[k, ObstacleColumns.by_x])], x, y, z, fcr, q,
                                    paper_clearance)
        if gx != 0.0 or gy != 0.0 or gz != 0.0:
            acting += 1
            if acting > 2:
                return ordered_force(x, y, z, obstacles, fcr, q, paper_clearance)
            fx += gx
            fy += gy
            fz += gz
        k += 1
    return fx, fy, fz


@njit(cache=True, _nrt=False)
def ordered_force(x: float, y: float, z: float, obstacles: np.ndarray, fcr: float, q: float,
                  paper_clearance: bool) -> tuple[float, float, float]:
    """Eq. (12) summed over every obstacle in the obstacles' order."""
    fx = fy = fz = 0.0
    for i in range(obstacles.shape[0]):
        gx, gy, gz = obstacle_force(obstacles[i], x, y, z, fcr, q, paper_clearance)
        fx += gx
        fy += gy
        fz += gz
    return fx, fy, fz


@njit(cache=True, _nrt=False)
def obstacle_force(row: np.ndarray, x: float, y: float, z: float, fcr: float, q: float,
                   paper_clearance: bool) -> tuple[float, float, float]:
    """One obstacle's (a row of ObstacleColumns) term of eq. (12) at (x, y, z); 0 outside (0 < d < q)."""
    ox, oy, oz, r = row[0], row[1], row[2], row[3]
    if row[ObstacleColumns.shape] != SPHERE:
        if abs(x - ox) >= q + row[ObstacleColumns.reach_m]:  # d >= |x - x_o| - reach >= q: out of range
            return 0.0, 0.0, 0.0
        d, nx, ny, nz = surface.distance(row, x, y, z)
        if not 0.0 < d < q:
            return 0.0, 0.0, 0.0
        gain = fcr / (d * d) * (1.0 / d - 1.0 / q)
        return gain * nx, gain * ny, gain * nz
    if abs(x - ox) >= q + max(r, r * r):  # d >= |x - x_o| - max(r, r^2) >= q: out of range (exact)
        return 0.0, 0.0, 0.0
    d = clearance(x - ox, y - oy, z - oz, r, paper_clearance)  # eq. (11)
    if not 0.0 < d < q:
        return 0.0, 0.0, 0.0
    gain = repulsion_gain(d, fcr, q)
    return gain * (x - ox), gain * (y - oy), gain * (z - oz)

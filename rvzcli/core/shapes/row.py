"""An obstacle as the engine holds it: one float64 row of `ObstacleColumns`, the same for every shape.

x, y, z: the centre now (paper frame, m; moved by `place` for a moving obstacle); radius_m: a sphere's
or a cylinder's radius (0 for a box); reach_m: the radius of the smallest sphere about the centre that
holds the whole shape (no point of it is farther: used to rule obstacles out cheaply); shape: the
shape's code (SPHERE 0, CYLINDER 1, BOX 2); half_*: half the cylinder's height, half the box's edges;
cos_yaw, sin_yaw: the box's rotation about z (counter-clockwise from east); vx, vy, vz: the constant
velocity [m/s]; x0_m, y0_m, z0_m: the centre at t = 0; cbf_*: the constraint the safety filter
(rvzcli.control.safety_filter) derived from this obstacle for the command it is filtering.
by_x, sorted_x_m, force_reach_m, indexed: an index of the rows by x, in the rows themselves (so that a
plug-in's `obstacles` carries it): row k's by_x is the index of the k-th obstacle in x order and
sorted_x_m its x; force_reach_m (every row) the largest distance beyond a centre at which eq. (12)
can act past the detection distance q (a sphere's max(r, r^2), a shape's reach); indexed (every row)
1 when the obstacles stand still (a moving obstacle's x changes: no index). Searched by
`first_at_or_after`: rvzcli.control.avoidance.virtual_force, rvzcli.engine.tick.check_any_clearance.
Columns 0-3 are those a plug-in written before shapes existed reads (x, y, z, radius).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from rvzcli.core.layout import end, layout
from rvzcli.core.world import Obstacle, Shape

ObstacleColumns = layout("ObstacleColumns", [
    "x_m", "y_m", "z_m", "radius_m", "reach_m", "shape", "half_height_m", "half_x_m", "half_y_m", "half_z_m",
    "cos_yaw", "sin_yaw", "vx_m_s", "vy_m_s", "vz_m_s", "x0_m", "y0_m", "z0_m",
    "cbf_ax", "cbf_ay", "cbf_az", "cbf_b",  # the safety filter's constraint A u >= b (its scratch)
    "by_x", "sorted_x_m", "force_reach_m", "indexed",  # the rows sorted by x (the near ones found by bisection)
])
OBSTACLE_COLUMNS = end(ObstacleColumns)
SPHERE, CYLINDER, BOX = 0, 1, 2
SHAPE_CODE = {Shape.SPHERE: SPHERE, Shape.CYLINDER: CYLINDER, Shape.BOX: BOX}


def obstacle_rows(obstacles: Sequence[Obstacle]) -> np.ndarray:
    """The obstacles as the engine holds them: one row of ObstacleColumns each."""
    c = ObstacleColumns
    rows = np.zeros((len(obstacles), OBSTACLE_COLUMNS))
    for i, o in enumerate(obstacles):
        row = rows[i]
        row[c.x_m:c.z_m + 1] = row[c.x0_m:c.z0_m + 1] = o.position_m
        row[c.vx_m_s:c.vz_m_s + 1] = o.velocity_m_s
        row[c.shape] = SHAPE_CODE[o.shape]
        row[c.reach_m] = o.reach_m
        if o.shape is not Shape.BOX:
            row[c.radius_m] = o.radius_m
        if o.shape is Shape.CYLINDER:
            row[c.half_height_m] = 0.5 * o.height_m  # type: ignore[operator]
        if o.shape is Shape.BOX:
            row[c.half_x_m:c.half_z_m + 1] = [0.5 * s for s in o.size_m]  # type: ignore[union-attr]
            row[c.cos_yaw], row[c.sin_yaw] = math.cos(o.yaw_rad), math.sin(o.yaw_rad)
    index_by_x(rows)
    return rows


def index_by_x(rows: np.ndarray) -> None:
    """The rows' index by x (the columns by_x, sorted_x_m, force_reach_m, indexed), in place."""
    c = ObstacleColumns
    if len(rows) == 0:
        return
    order = np.argsort(rows[:, c.x_m], kind="stable")
    rows[:, c.by_x], rows[:, c.sorted_x_m] = order, rows[order, c.x_m]
    spheres = rows[:, c.shape] == SPHERE
    radius = rows[:, c.radius_m]
    rows[:, c.force_reach_m] = np.max(np.where(spheres, np.maximum(radius, radius * radius), rows[:, c.reach_m]))
    rows[:, c.indexed] = 0.0 if moving(rows) else 1.0


@njit(cache=True, _nrt=False)
def first_at_or_after(obstacles: np.ndarray, x: float) -> int:
    """The first position k of the index by x whose obstacle's x is >= x (bisection)."""
    lo, hi = 0, obstacles.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if obstacles[mid, ObstacleColumns.sorted_x_m] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


def moving(rows: np.ndarray) -> bool:
    """Whether any obstacle has a non-zero velocity."""
    return bool(np.any(rows[:, ObstacleColumns.vx_m_s:ObstacleColumns.vz_m_s + 1] != 0.0))


@njit(cache=True, _nrt=False)
def place(rows: np.ndarray, t: float) -> None:
    """Every obstacle's centre at time t [s]: p(t) = p(0) + v t (constant velocity), in place."""
    c = ObstacleColumns
    for i in range(rows.shape[0]):
        r = rows[i]
        r[c.x_m] = r[c.x0_m] + r[c.vx_m_s] * t
        r[c.y_m] = r[c.y0_m] + r[c.vy_m_s] * t
        r[c.z_m] = r[c.z0_m] + r[c.vz_m_s] * t

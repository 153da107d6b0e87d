"""The virtual force method, eq. (11)-(12), summed over every obstacle in range.

Eq. (11) as printed subtracts r^2 from the centre distance (`Clearance.PAPER`); the geometric
clearance |p - p_o| - r is offered as `Clearance.RADIUS`. The force acts while 0 < d < q: the factor
(1/d - 1/q) vanishes at d = q, which is what keeps it from chattering at the boundary.
Positions are in the paper frame; a ground vehicle is evaluated at z = 0 and keeps only the x, y part.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from rvzcli.core.signals import Vec3
from rvzcli.core.world import AvoidanceParams, Clearance, Obstacle

# The value types live in rvzcli.core.world; they are re-exported here for the modules that still
# import them from this one (rvzcli/engine, tests/test_avoidance.py).
__all__ = ["AvoidanceParams", "Clearance", "Obstacle", "clearance", "virtual_force"]


def clearance(position: Vec3, obstacle: Obstacle, mode: Clearance) -> float:
    """d_io of eq. (11) (or the surface distance) for one obstacle."""
    dx = position[0] - obstacle.position_m[0]
    dy = position[1] - obstacle.position_m[1]
    dz = position[2] - obstacle.position_m[2]
    centre = math.sqrt(dx * dx + dy * dy + dz * dz)
    r = obstacle.radius_m
    return centre - (r * r if mode is Clearance.PAPER else r)


def virtual_force(position: Vec3, obstacles: Sequence[Obstacle], p: AvoidanceParams) -> Vec3:
    """u_oa of eq. (12), summed over the obstacles whose clearance is in (0, q)."""
    fx = fy = fz = 0.0
    q = p.safe_distance_m
    for obstacle in obstacles:
        d = clearance(position, obstacle, p.clearance)
        if not 0.0 < d < q:
            continue
        gain = p.fcr / (d * d) * (1.0 / d - 1.0 / q) / d
        fx += gain * (position[0] - obstacle.position_m[0])
        fy += gain * (position[1] - obstacle.position_m[1])
        fz += gain * (position[2] - obstacle.position_m[2])
    return (fx, fy, fz)

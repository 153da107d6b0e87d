"""What the world holds, as plain values: obstacles and the virtual-force parameters (eq. 11-12).

Shared by the experiment files (rvzcli.config) and the controllers (rvzcli.control), so neither has
to import the other. Positions are in the paper frame (x east, y north, z up), metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from rvzcli.core.signals import Vec3


class Clearance(Enum):
    PAPER = "paper"  # d = |p - p_o| - r^2, eq. (11) as printed
    RADIUS = "radius"  # d = |p - p_o| - r, the distance to the obstacle's surface


@dataclass(frozen=True, slots=True)
class Obstacle:
    position_m: Vec3  # centre, paper frame [m]
    radius_m: float  # r [m]


@dataclass(frozen=True, slots=True)
class AvoidanceParams:
    fcr: float  # repelling force constant F_cr [m^4/s or m^4/s^2: the unit of the channel it adds to]
    safe_distance_m: float  # q [m]
    clearance: Clearance
    vehicle_radius_m: float = 0.0  # every vehicle's body radius [m] (0: points)
    vehicle_safe_distance_m: float = 0.0  # q for the other vehicles as moving obstacles [m] (0: off)

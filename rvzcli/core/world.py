"""What the world holds, as plain values: obstacles and the virtual-force parameters (eq. 11-12).

Shared by the experiment files (rvzcli.config) and the controllers (rvzcli.control), so neither has
to import the other. Positions are in the paper frame (x east, y north, z up), metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from rvzcli.core.signals import Vec3


class Clearance(Enum):
    PAPER = "paper"  # d = |p - p_o| - r^2, eq. (11) as printed
    RADIUS = "radius"  # d = |p - p_o| - r, the distance to the obstacle's surface


class Shape(Enum):
    SPHERE = "sphere"  # centre and radius_m (the paper's)
    CYLINDER = "cylinder"  # vertical: centre, radius_m, height_m (from z - h/2 to z + h/2)
    BOX = "box"  # centre, size_m (edges along its own axes), yaw_rad about z


@dataclass(frozen=True, slots=True)
class Obstacle:
    position_m: Vec3  # centre, paper frame [m] (at t = 0 for a moving obstacle)
    radius_m: float | None  # r [m] of a sphere or cylinder; None for a box
    shape: Shape = Shape.SPHERE
    height_m: float | None = None  # a cylinder's [m]
    size_m: Vec3 | None = None  # a box's edges (x, y, z along its own axes) [m]
    yaw_rad: float = 0.0  # a box's rotation about z, counter-clockwise from east
    velocity_m_s: Vec3 = (0.0, 0.0, 0.0)  # constant velocity, paper frame [m/s]

    @property
    def reach_m(self) -> float:
        """The radius of the smallest sphere about the centre that holds the whole shape [m]."""
        if self.shape is Shape.BOX:
            return 0.5 * math.sqrt(sum(s * s for s in self.size_m))  # type: ignore[union-attr]
        if self.shape is Shape.CYLINDER:
            return math.hypot(self.radius_m, 0.5 * self.height_m)  # type: ignore[arg-type]
        return self.radius_m  # type: ignore[return-value]


class AvoidanceMethod(Enum):
    VIRTUAL_FORCE = "virtual_force"  # eq. (12) added to the command (the paper's)
    CBF = "cbf"  # the controller's own command through the safety filter
    VIRTUAL_FORCE_CBF = "virtual_force+cbf"  # the command with the virtual force, then the filter


@dataclass(frozen=True, slots=True)
class AvoidanceParams:
    fcr: float  # repelling force constant F_cr [m^4/s or m^4/s^2: the unit of the channel it adds to]
    safe_distance_m: float  # q [m]
    clearance: Clearance
    method: AvoidanceMethod = AvoidanceMethod.VIRTUAL_FORCE
    cbf_margin_m: float = 0.2  # h = d - margin [m]
    cbf_ugv_gain_1_s: float = 1.0  # alpha of dh/dt >= -alpha h [1/s]
    cbf_uav_gains_1_s: tuple[float, float] = (1.0, 2.0)  # alpha_1, alpha_2 of the exponential CBF [1/s]
    cbf_brake_1_s: float = 2.0  # infeasible: a = -k v (UAV), stop (UGV) [1/s]


class FieldPreset(Enum):
    """A generated obstacle field's layout ([field] preset; rvzcli.config.fields)."""

    FOREST = "forest"
    CORRIDOR = "corridor"
    WALL_WITH_GAP = "wall-with-gap"

"""Value types that cross the boundary between vehicles, the link and the controllers.

Everything here is in the paper frame (x east, y north, z up; ENU). The MAVLink wire uses NED; the
conversion happens only in `rvzcli.core.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

Vec3 = tuple[float, float, float]


class VehicleKind(Enum):
    UAV = "uav"
    UGV = "ugv"


class SetpointKind(Enum):
    """Which part of SET_POSITION_TARGET_LOCAL_NED a vehicle obeys."""

    ACCELERATION = "acceleration"  # the UAV: afx, afy, afz (type_mask 3135)
    VELOCITY = "velocity"  # the UGV: vx, vy (type_mask 3527)


@dataclass(frozen=True, slots=True)
class Telemetry:
    """What a vehicle reports about itself: LOCAL_POSITION_NED and ATTITUDE, in the paper frame."""

    time_s: float
    position_m: Vec3
    velocity_m_s: Vec3
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A command as the vehicle understands it: acceleration [m/s^2] or velocity [m/s], paper frame."""

    kind: SetpointKind
    vector: Vec3

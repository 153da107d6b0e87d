"""Paper frame (ENU: x east, y north, z up) <-> MAVLink local frame (NED: x north, y east, z down).

This module is the single place the two frames meet: N = y, E = x, D = -z. Headings: the paper's
psi is measured counter-clockwise from east; MAVLink's yaw clockwise from north. Attitude: the
paper's theta tilts the thrust toward +x_body (nose down in FRD terms), so pitch_ned = -theta.
"""

from __future__ import annotations

import math

from rvzcli.signals import Vec3


def enu_to_ned(v: Vec3) -> Vec3:
    return (v[1], v[0], -v[2])


def ned_to_enu(v: Vec3) -> Vec3:
    return (v[1], v[0], -v[2])


def heading_enu_to_ned(psi_rad: float) -> float:
    """ENU heading (CCW from east) to NED yaw (CW from north), wrapped to (-pi, pi]."""
    return math.remainder(math.pi / 2.0 - psi_rad, math.tau)


def heading_ned_to_enu(yaw_rad: float) -> float:
    return math.remainder(math.pi / 2.0 - yaw_rad, math.tau)


def attitude_enu_to_ned(roll: float, pitch: float, yaw: float) -> Vec3:
    """(phi, theta, psi) of the paper's model to MAVLink ATTITUDE (roll, pitch, yaw)."""
    return (roll, -pitch, heading_enu_to_ned(yaw))

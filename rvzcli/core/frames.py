"""Paper frame (ENU: x east, y north, z up) <-> MAVLink local frame (NED: x north, y east, z down).

This module is the single place the two frames meet: N = y, E = x, D = -z. Headings: the paper's
psi is measured counter-clockwise from east; MAVLink's yaw clockwise from north. Attitude: the
paper's theta tilts the thrust toward +x_body (nose down in FRD terms), so pitch_ned = -theta.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from rvzcli.core.layout import layout
from rvzcli.core.signals import Vec3
from rvzcli.core.wgs84 import WGS84_A_M, WGS84_E2


def enu_to_ned(v: Vec3) -> Vec3:
    return (v[1], v[0], -v[2])


def ned_to_enu(v: Vec3) -> Vec3:
    return (v[1], v[0], -v[2])


def heading_enu_to_ned(psi_rad: float) -> float:
    """ENU heading (CCW from east) to NED yaw (CW from north), wrapped to (-pi, pi]."""
    from rvzcli.core import frames_compiled  # numba, imported only when a conversion is wanted

    return frames_compiled.heading_enu_to_ned(psi_rad)


def heading_ned_to_enu(yaw_rad: float) -> float:
    return math.remainder(math.pi / 2.0 - yaw_rad, math.tau)


def attitude_enu_to_ned(roll: float, pitch: float, yaw: float) -> Vec3:
    """(phi, theta, psi) of the paper's model to MAVLink ATTITUDE (roll, pitch, yaw)."""
    return (roll, -pitch, heading_enu_to_ned(yaw))


# ------------------------------------------------------------------------- local ENU <-> geodetic
#
# Ground stations draw vehicles on a map from GLOBAL_POSITION_INT (WGS-84 latitude/longitude). The
# paper's frame is a local tangent plane: its origin is the experiment's home ([home] in the
# experiment file), x east, y north, z up. The conversion is the exact one, through Earth-centred
# Earth-fixed (ECEF) coordinates on the WGS-84 ellipsoid; the home's altitude is used as its
# ellipsoidal height (the geoid undulation is constant over a scene of metres, so heights above
# home are exact and absolute altitudes carry the usual AMSL offset).



@dataclass(frozen=True, slots=True)
class Geodetic:
    """A WGS-84 position: latitude and longitude [deg], altitude [m]."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float


def _geodetic_to_ecef(p: Geodetic) -> Vec3:
    lat, lon = math.radians(p.latitude_deg), math.radians(p.longitude_deg)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)  # prime-vertical radius
    r = (n + p.altitude_m) * math.cos(lat)
    return (r * math.cos(lon), r * math.sin(lon), (n * (1.0 - WGS84_E2) + p.altitude_m) * math.sin(lat))


@cache
def _tangent_plane(home: Geodetic) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    """The home's ECEF position and the east, north and up unit vectors there (computed once)."""
    lat, lon = math.radians(home.latitude_deg), math.radians(home.longitude_deg)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return _geodetic_to_ecef(home), (-so, co, 0.0), (-sl * co, -sl * so, cl), (cl * co, cl * so, sl)


TangentPlane = layout("TangentPlane", ["x0", "y0", "z0", "ex", "ey", "ez", "nx", "ny", "nz", "ux", "uy", "uz"])


def tangent_plane(home: Geodetic) -> np.ndarray:
    """The home's tangent plane as the compiled conversion takes it (TangentPlane layout)."""
    (x0, y0, z0), e, n, u = _tangent_plane(home)
    return np.array([x0, y0, z0, *e, *n, *u])


def enu_to_geodetic(position_m: Vec3, home: Geodetic) -> Geodetic:
    """A point of the paper frame (ENU [m] from `home`) to WGS-84 latitude, longitude, altitude."""
    from rvzcli.core import frames_compiled  # numba, imported only when a conversion is wanted

    lat, lon, h = frames_compiled.enu_to_geodetic_deg(position_m[0], position_m[1], position_m[2],
                                                      tangent_plane(home), 2.0)
    return Geodetic(lat, lon, h)


def geodetic_to_enu(point: Geodetic, home: Geodetic) -> Vec3:
    """The inverse of `enu_to_geodetic`: WGS-84 to the paper frame (ENU [m] from `home`)."""
    x, y, z = _geodetic_to_ecef(point)
    (x0, y0, z0), e, n, u = _tangent_plane(home)
    d = (x - x0, y - y0, z - z0)
    return (sum(a * b for a, b in zip(e, d, strict=True)), sum(a * b for a, b in zip(n, d, strict=True)),
            sum(a * b for a, b in zip(u, d, strict=True)))

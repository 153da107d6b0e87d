"""The frame conversions the engine computes, compiled (numba): the one implementation of each,
which rvzcli.core.frames' Python functions call as well.

GLOBAL_POSITION_INT needs WGS-84 from a point of the paper frame (ENU from the home): ECEF =
ECEF(home) + x east + y north + z up (the home's tangent plane, frames.tangent_plane), then ECEF to
latitude, longitude and height by Bowring-style fixed-point iteration on the ellipsoid.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rvzcli.core.numerics import hypot2, remainder
from rvzcli.core.wgs84 import RAD_TO_DEG, WGS84_A_M, WGS84_E2


@njit(cache=True, _nrt=False)
def heading_enu_to_ned(psi_rad: float) -> float:
    """ENU heading (CCW from east) to NED yaw (CW from north), wrapped to (-pi, pi]."""
    return remainder(math.pi / 2.0 - psi_rad, 2.0 * math.pi)


@njit(cache=True, _nrt=False)
def _ecef_to_geodetic_deg(x: float, y: float, z: float, two: float) -> tuple[float, float, float]:
    """Bowring-style fixed-point iteration; 6 rounds reach float precision anywhere near the surface.
    A round whose latitude equals its input's is a fixed point (n and h depend on the latitude only),
    so the rounds left would repeat it: the loop stops there with the same bits (about 3 rounds).
    Latitude and longitude [deg] (math.degrees' factor), height [m]. `two` is 2.0, passed at run time
    so that `sin(lat) ** two` stays libm's pow, as CPython's `** 2` is (a constant would be folded
    into a product by the compiler, which rounds differently)."""
    p = hypot2(x, y)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    h = 0.0
    for _ in range(6):
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** two)
        h = p / math.cos(lat) - n
        previous, lat = lat, math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
        if lat == previous:  # a fixed point: every later round would compute this same n, h and lat
            break
    return lat * RAD_TO_DEG, math.atan2(y, x) * RAD_TO_DEG, h


@njit(cache=True, _nrt=False)
def enu_to_geodetic_deg(de: float, dn: float, du: float, plane: np.ndarray, two: float
                        ) -> tuple[float, float, float]:
    """A point of the paper frame (ENU [m] from the home of `plane`) to latitude, longitude [deg] and
    height [m] on WGS-84 (`two` = 2.0, see _ecef_to_geodetic_deg)."""
    x = plane[0] + de * plane[3] + dn * plane[6] + du * plane[9]
    y = plane[1] + de * plane[4] + dn * plane[7] + du * plane[10]
    z = plane[2] + de * plane[5] + dn * plane[8] + du * plane[11]
    return _ecef_to_geodetic_deg(x, y, z, two)



"""The WGS-84 ellipsoid, and math.degrees' factor."""

import math

WGS84_A_M = 6378137.0  # semi-major axis
WGS84_F = 1.0 / 298.257223563  # flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
RAD_TO_DEG = 180.0 / math.pi  # math.degrees' factor

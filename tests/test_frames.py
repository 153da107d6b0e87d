"""The one frame module: ENU <-> NED, and the paper frame placed on the Earth (WGS-84)."""

from __future__ import annotations

import math

import pytest

from rvzcli.core import frames

HOME = frames.Geodetic(47.397742, 8.545594, 488.0)


def radii_of_curvature(latitude_deg: float) -> tuple[float, float]:
    """Meridian radius M and prime-vertical radius N of the WGS-84 ellipsoid (textbook formulas)."""
    a, e2 = 6378137.0, 6.69437999014e-3
    s2 = math.sin(math.radians(latitude_deg)) ** 2
    return a * (1 - e2) / (1 - e2 * s2) ** 1.5, a / math.sqrt(1 - e2 * s2)


def test_enu_ned_swap_is_its_own_inverse():
    v = (1.0, 2.0, 3.0)
    assert frames.enu_to_ned(v) == (2.0, 1.0, -3.0)
    assert frames.ned_to_enu(frames.enu_to_ned(v)) == v


def test_home_is_the_origin_of_the_paper_frame():
    p = frames.enu_to_geodetic((0.0, 0.0, 0.0), HOME)
    assert (p.latitude_deg, p.longitude_deg) == pytest.approx((HOME.latitude_deg, HOME.longitude_deg), abs=1e-12)
    assert p.altitude_m == pytest.approx(HOME.altitude_m, abs=1e-6)


@pytest.mark.parametrize("latitude_deg", [47.397742, -35.363261, 0.0, 80.0])
def test_small_steps_move_latitude_and_longitude_by_the_radii_of_curvature(latitude_deg):
    home = frames.Geodetic(latitude_deg, 8.545594, 100.0)
    m, n = radii_of_curvature(latitude_deg)
    north = frames.enu_to_geodetic((0.0, 1.0, 0.0), home)
    east = frames.enu_to_geodetic((1.0, 0.0, 0.0), home)
    up = frames.enu_to_geodetic((0.0, 0.0, 1.0), home)
    # 1 m along a tangent at height h is an arc of 1 / (R + h) rad, to the tangent plane's 1e-7 m drop
    assert math.radians(north.latitude_deg - latitude_deg) == pytest.approx(1.0 / (m + 100.0), rel=1e-6)
    assert math.radians(east.longitude_deg - 8.545594) == pytest.approx(
        1.0 / ((n + 100.0) * math.cos(math.radians(latitude_deg))), rel=1e-6)
    assert east.latitude_deg == pytest.approx(latitude_deg, abs=1e-9)  # east stays on the parallel
    assert up.altitude_m - 100.0 == pytest.approx(1.0, abs=1e-9)
    assert (up.latitude_deg, up.longitude_deg) == pytest.approx((latitude_deg, 8.545594), abs=1e-12)


def test_tangent_plane_falls_below_the_ellipsoid_as_distance_grows():
    """1 km east along the tangent plane is d^2 / (2 R) = about 7.8 cm above the ellipsoid."""
    far = frames.enu_to_geodetic((1000.0, 0.0, 0.0), HOME)
    _, n = radii_of_curvature(HOME.latitude_deg)
    assert far.altitude_m - HOME.altitude_m == pytest.approx(1000.0**2 / (2 * n), rel=0.01)


@pytest.mark.parametrize("point", [(5.0, 4.0, 5.0), (-120.0, 30.5, 0.0), (3.5, 3.0, 5.6), (1e4, -2e4, 300.0)])
def test_geodetic_round_trip_is_exact_to_a_micrometre(point):
    there = frames.enu_to_geodetic(point, HOME)
    assert frames.geodetic_to_enu(there, HOME) == pytest.approx(point, abs=1e-6)

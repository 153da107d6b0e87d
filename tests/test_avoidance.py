"""The virtual force of eq. (11)-(12)."""

from __future__ import annotations

import math

import pytest

from rvzcli.control.avoidance import AvoidanceParams, Clearance, Obstacle, clearance, virtual_force

OBSTACLE = Obstacle((1.0, 2.0, 0.0), 0.2)
PAPER = AvoidanceParams(0.03, 1.0, Clearance.PAPER)


def test_clearance_as_printed_subtracts_r_squared_and_radius_mode_subtracts_r():
    p = (1.5, 2.0, 0.0)
    assert clearance(p, OBSTACLE, Clearance.PAPER) == pytest.approx(0.5 - 0.04)
    assert clearance(p, OBSTACLE, Clearance.RADIUS) == pytest.approx(0.5 - 0.2)


def test_force_matches_eq_12_inside_the_zone_and_points_away():
    p = (1.3, 2.4, 0.0)
    d = math.dist(p, OBSTACLE.position_m) - 0.04
    magnitude = 0.03 / d**2 * (1 / d - 1) * math.dist(p, OBSTACLE.position_m) / d
    f = virtual_force(p, [OBSTACLE], PAPER)
    assert math.hypot(*f) == pytest.approx(magnitude, rel=1e-12)
    away = [a - b for a, b in zip(p, OBSTACLE.position_m, strict=True)]
    assert sum(fa * a for fa, a in zip(f, away, strict=True)) > 0


@pytest.mark.parametrize("distance", [1.04, 1.2, 5.0])
def test_force_vanishes_at_and_beyond_the_safe_distance(distance):
    p = (1.0 + distance, 2.0, 0.0)
    assert virtual_force(p, [OBSTACLE], PAPER) == (0.0, 0.0, 0.0)


def test_force_is_continuous_at_the_zone_boundary():
    just_inside = virtual_force((1.0 + 1.04 - 1e-7, 2.0, 0.0), [OBSTACLE], PAPER)
    assert math.hypot(*just_inside) < 1e-6


def test_forces_of_several_obstacles_add_up():
    other = Obstacle((2.0, 2.0, 0.0), 0.2)
    p = (1.5, 2.3, 0.1)
    both = virtual_force(p, [OBSTACLE, other], PAPER)
    single = [virtual_force(p, [o], PAPER) for o in (OBSTACLE, other)]
    assert both == pytest.approx(tuple(a + b for a, b in zip(*single, strict=True)))
    assert both[1] > 0 and both[2] > 0  # pushed up and north away from both

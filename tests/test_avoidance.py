"""The virtual force of eq. (11)-(12), as the engine computes it (rvzcli.control.avoidance)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rvzcli.control.avoidance import ObstacleColumns, clearance, obstacle_rows, virtual_force
from rvzcli.core.world import Obstacle

OBSTACLE = Obstacle((1.0, 2.0, 0.0), 0.2)
FCR, Q = 0.03, 1.0


def force(p: tuple[float, float, float], *obstacles: Obstacle, paper: bool = True) -> tuple[float, float, float]:
    return virtual_force(*p, np.ascontiguousarray(obstacle_rows(obstacles or (OBSTACLE,))), FCR, Q, paper)


def test_clearance_as_printed_subtracts_r_squared_and_radius_mode_subtracts_r():
    assert clearance(0.5, 0.0, 0.0, 0.2, True) == pytest.approx(0.5 - 0.04)
    assert clearance(0.5, 0.0, 0.0, 0.2, False) == pytest.approx(0.5 - 0.2)
    assert clearance(0.3, 0.4, 0.0, 0.2, True) == pytest.approx(0.5 - 0.04)  # Euclidean in 3-D


def test_force_matches_eq_12_inside_the_zone_and_points_away():
    p = (1.3, 2.4, 0.0)
    d = math.dist(p, OBSTACLE.position_m) - 0.04
    magnitude = 0.03 / d**2 * (1 / d - 1) * math.dist(p, OBSTACLE.position_m) / d
    f = force(p)
    assert math.hypot(*f) == pytest.approx(magnitude, rel=1e-12)
    away = [a - b for a, b in zip(p, OBSTACLE.position_m, strict=True)]
    assert sum(fa * a for fa, a in zip(f, away, strict=True)) > 0


@pytest.mark.parametrize("distance", [1.04, 1.2, 5.0])
def test_force_vanishes_at_and_beyond_the_safe_distance(distance):
    assert force((1.0 + distance, 2.0, 0.0)) == (0.0, 0.0, 0.0)


def test_force_is_continuous_at_the_zone_boundary():
    just_inside = force((1.0 + 1.04 - 1e-7, 2.0, 0.0))
    assert math.hypot(*just_inside) < 1e-6


def test_forces_of_several_obstacles_add_up():
    other = Obstacle((2.0, 2.0, 0.0), 0.2)
    p = (1.5, 2.3, 0.1)
    both = force(p, OBSTACLE, other)
    single = [force(p, o) for o in (OBSTACLE, other)]
    assert both == pytest.approx(tuple(a + b for a, b in zip(*single, strict=True)))
    assert both[1] > 0 and both[2] > 0  # pushed up and north away from both


@pytest.mark.parametrize("offset", [0.0, 0.03, 0.1, 0.19])
def test_the_force_is_off_inside_an_obstacle(offset):
    """d <= 0 (inside the obstacle, or within r^2 of its centre as eq. 11 is printed): eq. (12) would
    be singular at d = 0 and attract below it, so no force is defined; the engine ends such a run as a
    collision instead (radius clearance: inside the sphere)."""
    p = (1.0 + offset, 2.0, 0.0)
    expected_paper_off = offset - 0.04 <= 0.0
    assert (force(p, paper=True) == (0.0, 0.0, 0.0)) == expected_paper_off
    assert force(p, paper=False) == (0.0, 0.0, 0.0)  # inside the 0.2 m sphere


def test_the_radius_clearance_acts_from_the_surface():
    """Eq. (12) as printed scales (p_i - p_o) by 1/d, not by 1/|p_i - p_o|: with the radius clearance the
    'direction' factor is 0.7 / 0.5 here, not 1."""
    p = (1.0 + 0.2 + 0.5, 2.0, 0.0)  # 0.5 m from the surface, 0.7 m from the centre
    d = 0.5
    assert force(p, paper=False)[0] == pytest.approx(FCR / d**2 * (1 / d - 1 / Q) * 0.7 / d, rel=1e-12)


@pytest.mark.parametrize("paper", [True, False])
def test_many_standing_obstacles_give_the_sum_over_all_of_them_to_the_bit(paper: bool):
    """With WINDOWED_FROM or more obstacles that stand still, virtual_force looks only at those near
    in x (the rows' index by x): its sum is the in-order sum over every obstacle, bit for bit, for
    points near none, one, two and many (shapes too, and spheres of radius > 1, whose paper clearance
    reaches r^2)."""
    from rvzcli.control.avoidance import WINDOWED_FROM, ordered_force
    from rvzcli.core.world import Shape

    rng = np.random.default_rng(3)
    obstacles = [Obstacle(tuple(rng.uniform(-8, 8, 3)), float(rng.uniform(0.1, 1.4))) for _ in range(40)]
    obstacles += [Obstacle((2.0, 2.0, 1.0), 0.5, Shape.CYLINDER, height_m=2.0),
                  Obstacle((-3.0, 1.0, 0.5), None, Shape.BOX, size_m=(1.0, 2.0, 1.0), yaw_rad=0.4)]
    rows = np.ascontiguousarray(obstacle_rows(obstacles))
    assert len(obstacles) >= WINDOWED_FROM and rows[0, ObstacleColumns.indexed] == 1.0
    acting = []
    for p in rng.uniform(-9, 9, (3000, 3)):
        x, y, z = map(float, p)
        windowed, every = virtual_force(x, y, z, rows, FCR, 2.0, paper), ordered_force(x, y, z, rows, FCR, 2.0, paper)
        assert [repr(c) for c in windowed] == [repr(c) for c in every]
        acting.append(sum(any(c != 0.0 for c in ordered_force(x, y, z, rows[i:i + 1], FCR, 2.0, paper))
                          for i in range(len(obstacles))))
    assert {0, 1, 2} <= set(acting) and max(acting) >= 3  # every case met


def test_a_moving_obstacle_leaves_the_rows_unindexed():
    rows = obstacle_rows([Obstacle((float(i), 0.0, 0.0), 0.2, velocity_m_s=(0.1 * (i == 3), 0.0, 0.0))
                          for i in range(20)])
    assert rows[0, ObstacleColumns.indexed] == 0.0  # virtual_force then sums over every obstacle, as they move

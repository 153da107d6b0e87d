"""Obstacle shapes (rvzcli/core/shapes), moving obstacles, generated fields and deadlock detection,
checked on numbers: distances against brute force, gradients against finite differences, the
engine's clearance metric against the run's own positions, the stuck rule against its definition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import EXPERIMENTS
from rvzcli.config.experiment import ExperimentError, load_raw, parse_experiment, parse_experiment_data, to_toml
from rvzcli.control.avoidance import obstacle_force
from rvzcli.core.shapes import surface
from rvzcli.core.shapes.row import obstacle_rows
from rvzcli.core.world import Obstacle, Shape
from rvzcli.engine.loop import simulate
from rvzcli.engine.metrics import Termination

CYLINDER = Obstacle((1.0, -0.5, 1.5), 0.4, Shape.CYLINDER, height_m=3.0)
BOX = Obstacle((-0.3, 0.7, 1.0), None, Shape.BOX, size_m=(2.0, 0.6, 1.2), yaw_rad=0.7)
SPHERE = Obstacle((0.2, 0.1, 0.9), 0.5)


def surface_points(o: Obstacle, n: int = 90) -> np.ndarray:
    """A dense sample of the obstacle's surface (paper frame)."""
    c = np.array(o.position_m)
    if o.shape is Shape.SPHERE:
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n))
        return c + o.radius_m * np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], -1).reshape(-1, 3)
    if o.shape is Shape.CYLINDER:
        a, z = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(-o.height_m / 2, o.height_m / 2, n))
        side = np.stack([o.radius_m * np.cos(a), o.radius_m * np.sin(a), z], -1).reshape(-1, 3)
        rr, a = np.meshgrid(np.linspace(0, o.radius_m, n // 2), np.linspace(0, 2 * np.pi, n))
        caps = [np.stack([rr * np.cos(a), rr * np.sin(a), np.full_like(rr, s * o.height_m / 2)], -1).reshape(-1, 3)
                for s in (-1, 1)]
        return c + np.concatenate([side, *caps])
    h = np.array(o.size_m) / 2
    g = np.linspace(-1, 1, n // 2)
    faces = []
    for axis in range(3):
        p, q = np.meshgrid(g, g)
        for s in (-1.0, 1.0):
            f = np.zeros((p.size, 3))
            f[:, axis] = s
            f[:, (axis + 1) % 3], f[:, (axis + 2) % 3] = p.ravel(), q.ravel()
            faces.append(f * h)
    local = np.concatenate(faces)
    cy, sy = math.cos(o.yaw_rad), math.sin(o.yaw_rad)
    turned = np.stack([cy * local[:, 0] - sy * local[:, 1], sy * local[:, 0] + cy * local[:, 1], local[:, 2]], -1)
    return c + turned


@pytest.mark.parametrize("obstacle", [SPHERE, CYLINDER, BOX], ids=lambda o: o.shape.value)
def test_distance_is_the_distance_to_the_surface_and_its_gradient(obstacle: Obstacle):
    row = obstacle_rows([obstacle])[0]
    cloud = surface_points(obstacle)
    spacing = 2.2 * max(obstacle.reach_m, 1.0) / 40  # the sample's resolution
    rng = np.random.default_rng(5)
    inside = 0
    for p in np.array(obstacle.position_m) + rng.uniform(-2.5, 2.5, size=(150, 3)):
        d, nx, ny, nz = surface.distance(row, *p)
        nearest = np.min(np.linalg.norm(cloud - p, axis=1))
        assert abs(abs(d) - nearest) < spacing, (p, d, nearest)
        assert math.isclose(nx * nx + ny * ny + nz * nz, 1.0, rel_tol=1e-12)
        eps = 1e-6
        grad = [(surface.distance(row, *(p + eps * e))[0] - surface.distance(row, *(p - eps * e))[0]) / (2 * eps)
                for e in np.eye(3)]
        if d > 0.05:  # outside, the distance is differentiable: its gradient is the unit vector returned
            assert np.allclose(grad, (nx, ny, nz), atol=1e-5)
        inside += d < 0
    assert inside > 0  # the sample also crossed the inside, where d < 0


def test_a_sphere_row_gives_the_clearance_formula():
    row = obstacle_rows([SPHERE])[0]
    p = (1.3, -0.4, 2.0)
    assert surface.distance(row, *p)[0] == pytest.approx(math.dist(p, SPHERE.position_m) - 0.5, abs=1e-15)


def test_virtual_force_for_a_cylinder_is_eq_12_along_the_surface_normal():
    row = obstacle_rows([CYLINDER])[0]
    fcr, q = 0.5, 1.0
    for d in (0.1, 0.4, 0.9):
        x, y, z = 1.0 + 0.4 + d, -0.5, 0.0  # beside the side wall, at the ground
        fx, fy, fz = obstacle_force(row, x, y, z, fcr, q, True)
        assert (fx, fy, fz) == pytest.approx((fcr / d**2 * (1 / d - 1 / q), 0.0, 0.0), rel=1e-12, abs=1e-15)
    assert obstacle_force(row, 1.0 + 0.4 + 1.01, -0.5, 0.0, fcr, q, True) == (0.0, 0.0, 0.0)  # d > q: off


def with_obstacles(text: str) -> str:
    base = (EXPERIMENTS / "scenario1.toml").read_text()
    return base.split("[[obstacles]]")[0] + text + "\n[avoidance]" + base.split("[avoidance]")[1]


@pytest.mark.parametrize(("entry", "message"), [
    ('shape = "box"\nposition_m = [3, 1, 1]\nradius_m = 1.0\nsize_m = [1, 1, 1]', "a box has no radius_m"),
    ('shape = "cylinder"\nposition_m = [3, 1, 1]\nradius_m = 0.3', "height_m: missing key"),
    ('position_m = [3, 1, 1]\nradius_m = 0.3\nyaw_rad = 0.2', "only a box does"),
    ('shape = "box"\nposition_m = [0, 1, 0.5]\nsize_m = [1, 1, 1]', "already contains the UGV's start"),
])
def test_shape_keys_are_checked(entry: str, message: str):
    with pytest.raises(ExperimentError, match=message):
        parse_experiment(with_obstacles("[[obstacles]]\n" + entry + "\n"), "f.toml")


def test_resolved_file_reloads_shapes_and_stays_as_it_was_without_them():
    text = with_obstacles('[[obstacles]]\nshape = "box"\nposition_m = [3, 1, 1]\nsize_m = [0.4, 2, 2]\nyaw_rad = 0.3\n'
                          'velocity_m_s = [0, 0.1, 0]\n')
    exp = parse_experiment(text, "f.toml")
    assert parse_experiment(to_toml(exp)).obstacles == exp.obstacles
    plain = to_toml(parse_experiment((EXPERIMENTS / "scenario1.toml").read_text()))
    assert not any(k in plain for k in ("shape", "velocity_m_s", "stuck_after_s", "method", "cbf_"))


def field_experiment(preset: str, seed: int, **keys: object) -> object:
    raw = load_raw((EXPERIMENTS / "scenario1.toml").read_text())
    raw.pop("obstacles")
    raw["field"] = {"preset": preset, "seed": seed, **keys}
    return parse_experiment_data(raw, "field.toml")


@pytest.mark.parametrize("preset", ["forest", "corridor", "wall-with-gap"])
def test_generated_fields_keep_their_rules_and_reload_exactly(preset: str):
    exp = field_experiment(preset, 4, density_per_m2=0.3)
    again = field_experiment(preset, 4, density_per_m2=0.3)
    assert exp.obstacles == again.obstacles and len(exp.obstacles) >= 2  # the seed decides
    assert field_experiment(preset, 5, density_per_m2=0.3).obstacles != exp.obstacles
    assert parse_experiment(to_toml(exp)).obstacles == exp.obstacles  # experiment.toml lists them
    keep = [exp.uav.position_m[:2], exp.ugv.position_m, exp.ugv.rendezvous_point_m[:2]]
    trees = [o for o in exp.obstacles if o.shape is Shape.CYLINDER]
    for t in trees:
        assert t.position_m[2] == pytest.approx(t.height_m / 2)  # standing on the ground
        assert all(math.dist(t.position_m[:2], k) - t.radius_m >= 1.0 for k in keep)  # clear_radius_m
        assert 0.15 <= t.radius_m <= 0.4 and 3.0 <= t.height_m <= 8.0
    for a in trees:
        for b in trees:
            if a is not b:
                assert math.dist(a.position_m[:2], b.position_m[:2]) - a.radius_m - b.radius_m >= 0.5
    if preset == "wall-with-gap":  # two pieces of one wall, a 1.2 m gap between them
        a, b = exp.obstacles
        gap = math.dist(a.position_m[:2], b.position_m[:2]) - (a.size_m[0] + b.size_m[0]) / 2
        assert gap == pytest.approx(1.2)


def stuck_experiment(method: str = "virtual_force", stuck_after_s: float = 5.0) -> object:
    text = with_obstacles('[[obstacles]]\nshape = "box"\nposition_m = [2.5, 1.5, 1.0]\nsize_m = [0.3, 3.0, 2.0]\n')
    text = text.replace("divergence_distance_m", f"stuck_after_s = {stuck_after_s}\ndivergence_distance_m")
    return parse_experiment(text.replace("duration_s = 400.0", "duration_s = 60.0")
                            .replace("[avoidance]", f'[avoidance]\nmethod = "{method}"'), "wall.toml")


def test_a_wall_across_the_path_is_a_deadlock_and_the_stuck_rule_holds_on_the_run():
    exp = stuck_experiment()
    result = simulate(exp, "consensus")
    m = result.metrics
    assert m.termination is Termination.STUCK and "ugv" in m.detail
    ts = np.asarray(result.timeseries)
    last = ts[ts[:, 0] >= m.end_time_s - 5.0 + 0.02]  # the ticks of the final stuck_after_s
    xy = last[:, 4:6]
    assert np.max(np.linalg.norm(xy - xy[0], axis=1)) < 2 * 0.1  # within the stuck radius of one point
    assert np.min(np.linalg.norm(last[:, 9:11], axis=1)) > 1.0  # far from p_r: e_r = p_r - p_g
    assert simulate(stuck_experiment(stuck_after_s=0.0), "consensus").metrics.termination is Termination.TIME_LIMIT


def test_clearance_metric_of_moving_shapes_is_the_least_distance_over_the_run():
    text = with_obstacles(
        '[[obstacles]]\nshape = "cylinder"\nposition_m = [2.5, -1.0, 1.5]\nradius_m = 0.3\nheight_m = 3.0\n'
        'velocity_m_s = [0.0, 0.05, 0.0]\n\n[[obstacles]]\nshape = "box"\nposition_m = [4.0, 3.2, 4.0]\n'
        'size_m = [0.5, 0.5, 0.5]\nyaw_rad = 0.4\nvelocity_m_s = [0.02, 0.0, 0.0]\n')
    exp = parse_experiment(text.replace("duration_s = 400.0", "duration_s = 60.0"), "moving.toml")
    result = simulate(exp, "consensus")
    ts = np.asarray(result.timeseries)
    m = result.metrics
    for i, o in enumerate(exp.obstacles):
        row = obstacle_rows([o])[0]
        ugv, uav = [], []
        for r in ts:
            moved = row.copy()
            moved[0:3] = np.array(o.position_m) + np.array(o.velocity_m_s) * r[0]
            ugv.append(surface.distance(moved, r[4], r[5], 0.0)[0])
            uav.append(surface.distance(moved, r[1], r[2], r[3])[0])
        step = 0.02 * 1.0  # one tick at the vehicles' speeds (< 1 m/s) bounds what the ticks miss
        assert min(ugv) - step <= m.min_clearance_ugv_m[i] <= min(ugv) + 1e-12
        assert min(uav) - step <= m.min_clearance_uav_m[i] <= min(uav) + 1e-12

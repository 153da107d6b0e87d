"""Generated obstacle fields ([field]): a preset, a seed and sizes in, a list of obstacles out.

The field is resolved when the experiment is read: its obstacles follow the file's [[obstacles]],
and the resolved experiment.toml a run writes lists them all as [[obstacles]] (without [field]), so a
run reloads exactly. Positions in the paper frame; heights from the ground (z = 0). Presets:

- "forest": `count` vertical cylinders (trees) standing on the ground, placed uniformly at random in
  `region_m`, radius and height uniform in their ranges, no two closer than `min_gap_m` (surface to
  surface), none within `clear_radius_m` of a vehicle's start or a rendezvous point (rejection
  sampling: a tree that does not fit is drawn again, up to 200 draws per tree; fewer trees if the
  region is full);
- "corridor": two walls (boxes, `wall_thickness_m` x `wall_height_m`) along the first UGV's straight
  path from its start to its rendezvous point, `corridor_width_m` apart, and trees as in a forest
  inside the corridor (its area sets their number with `density_per_m2`);
- "wall-with-gap": a wall `wall_length_m` long across the first UGV's straight path at its middle,
  with one gap `gap_width_m` wide at a random offset along it (two boxes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rvzcli.core.world import FieldPreset as Preset
from rvzcli.core.world import Obstacle, Shape

TRIES_PER_OBSTACLE = 200


@dataclass(frozen=True, slots=True)
class FieldSpec:
    preset: Preset
    seed: int
    region_m: tuple[float, float, float, float] | None  # x_min, y_min, x_max, y_max; None: around the vehicles
    count: int | None  # None: from the density
    density_per_m2: float
    radius_range_m: tuple[float, float]
    height_range_m: tuple[float, float]
    min_gap_m: float
    clear_radius_m: float
    corridor_width_m: float
    gap_width_m: float
    wall_length_m: float
    wall_height_m: float
    wall_thickness_m: float


def generate(spec: FieldSpec, starts: Sequence[tuple[float, float]], points: Sequence[tuple[float, float]],
             path: tuple[tuple[float, float], tuple[float, float]]) -> list[Obstacle]:
    """The field's obstacles. `starts`, `points`: every vehicle's start and every rendezvous point
    (x, y), kept clear; `path`: the first UGV's start and rendezvous point."""
    rng = np.random.default_rng(spec.seed)
    keep = [*starts, *points]
    if spec.preset is Preset.FOREST:
        region = spec.region_m or _around(keep, 1.0)
        return _trees(rng, spec, region, _count(spec, region), keep, [])
    (x0, y0), (x1, y1) = path
    length = math.hypot(x1 - x0, y1 - y0)
    ux, uy = ((x1 - x0) / length, (y1 - y0) / length) if length > 0 else (1.0, 0.0)
    if spec.preset is Preset.CORRIDOR:
        return _corridor(rng, spec, (x0, y0), (ux, uy), length, keep)
    return _wall_with_gap(rng, spec, ((x0 + x1) / 2, (y0 + y1) / 2), (ux, uy))


def _around(points: Sequence[tuple[float, float]], pad: float) -> tuple[float, float, float, float]:
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    return min(xs) - pad, min(ys) - pad, max(xs) + pad, max(ys) + pad


def _count(spec: FieldSpec, region: tuple[float, float, float, float]) -> int:
    if spec.count is not None:
        return spec.count
    return round(spec.density_per_m2 * (region[2] - region[0]) * (region[3] - region[1]))


def _tree(rng: np.random.Generator, spec: FieldSpec, x: float, y: float) -> Obstacle:
    r = float(rng.uniform(*spec.radius_range_m))
    h = float(rng.uniform(*spec.height_range_m))
    return Obstacle((x, y, h / 2), r, Shape.CYLINDER, height_m=h)


def _fits(o: Obstacle, keep: Sequence[tuple[float, float]], placed: Sequence[Obstacle], spec: FieldSpec) -> bool:
    """Horizontally: clear_radius_m from every kept point, min_gap_m from every tree placed."""
    x, y, r = o.position_m[0], o.position_m[1], o.radius_m or 0.0
    if any(math.hypot(x - px, y - py) - r < spec.clear_radius_m for px, py in keep):
        return False
    return all(math.hypot(x - q.position_m[0], y - q.position_m[1]) - r - (q.radius_m or 0.0) >= spec.min_gap_m
               for q in placed if q.shape is Shape.CYLINDER)


def _trees(rng: np.random.Generator, spec: FieldSpec, region: tuple[float, float, float, float], count: int,
           keep: Sequence[tuple[float, float]], placed: list[Obstacle],
           frame: tuple[tuple[float, float], tuple[float, float]] | None = None) -> list[Obstacle]:
    """`count` trees uniform in `region` (in `frame`'s coordinates: origin and x axis, if given)."""
    out: list[Obstacle] = []
    for _ in range(count):
        for _ in range(TRIES_PER_OBSTACLE):
            a, b = float(rng.uniform(region[0], region[2])), float(rng.uniform(region[1], region[3]))
            if frame is not None:
                (ox, oy), (ux, uy) = frame
                a, b = ox + a * ux - b * uy, oy + a * uy + b * ux
            tree = _tree(rng, spec, a, b)
            if _fits(tree, keep, placed + out, spec):
                out.append(tree)
                break
    return out


def _wall(cx: float, cy: float, ux: float, uy: float, length: float, spec: FieldSpec) -> Obstacle:
    """A box `length` long along (ux, uy), centred at (cx, cy), standing on the ground."""
    size = (length, spec.wall_thickness_m, spec.wall_height_m)
    return Obstacle((cx, cy, spec.wall_height_m / 2), None, Shape.BOX, size_m=size, yaw_rad=math.atan2(uy, ux))


def _corridor(rng: np.random.Generator, spec: FieldSpec, start: tuple[float, float], u: tuple[float, float],
              length: float, keep: Sequence[tuple[float, float]]) -> list[Obstacle]:
    (x0, y0), (ux, uy) = start, u
    half = spec.corridor_width_m / 2 + spec.wall_thickness_m / 2
    mx, my = x0 + ux * length / 2, y0 + uy * length / 2
    walls = [_wall(mx - s * half * uy, my + s * half * ux, ux, uy, length, spec) for s in (1.0, -1.0)]
    inner = spec.corridor_width_m / 2
    region = (0.0, -inner, length, inner)
    count = spec.count if spec.count is not None else round(spec.density_per_m2 * length * spec.corridor_width_m)
    return walls + _trees(rng, spec, region, count, keep, walls, frame=(start, u))


def _wall_with_gap(rng: np.random.Generator, spec: FieldSpec, middle: tuple[float, float],
                   u: tuple[float, float]) -> list[Obstacle]:
    (mx, my), (ux, uy) = middle, u
    ax, ay = -uy, ux  # along the wall
    half, gap = spec.wall_length_m / 2, spec.gap_width_m
    room = max(0.0, half - gap / 2 - 0.5)
    centre = float(rng.uniform(-room, room))  # the gap's centre along the wall
    pieces = []
    for lo, hi in ((-half, centre - gap / 2), (centre + gap / 2, half)):
        if hi - lo > 1e-9:
            c = (lo + hi) / 2
            pieces.append(_wall(mx + c * ax, my + c * ay, ax, ay, hi - lo, spec))
    return pieces

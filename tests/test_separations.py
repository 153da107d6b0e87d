"""The vehicles' separations (tick.check_separations, a sweep over the vehicles sorted by x) against
the rule it replaced, written out here as it was: every two vehicles i < j (a UAV and the UGV it lands
on apart) measured at every tick in index order, each pair's least kept, the run stopping at the
first pair that touches; the run's least separation is the closest pair's (the first in index order
on a tie) and when it first came that close. Random positions on a coarse grid, so that many
distances tie exactly, and bodies that touch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import EXPERIMENTS
from rvzcli.config.experiment import load_experiment
from rvzcli.config.scenarios import scenario_path
from rvzcli.control import registry
from rvzcli.engine import tick as T
from rvzcli.engine.layout import COLLISION, RUNNING, GlobalInts, Globals, PairInts
from rvzcli.engine.world import build_world
from rvzcli.onboard.state import KIND_UAV, VehicleInts
from rvzcli.studies.fleets import independent_pairs


def reference(positions: list[np.ndarray], excluded: set[tuple[int, int]], touch: float, dt: float):
    """The old rule over the ticks: (the run's least, its pair, when), each vehicle's (least, partner,
    when), and the first pair that touched with its tick (or None)."""
    n = len(positions[0])
    least = {(i, j): math.inf for i in range(n) for j in range(i + 1, n) if (i, j) not in excluded}
    first = dict.fromkeys(least, math.nan)
    own = [(math.inf, -1, math.nan)] * n
    for k, p in enumerate(positions):
        for (i, j) in least:
            d = math.hypot(*(p[i] - p[j]))
            if d < least[(i, j)]:
                least[(i, j)], first[(i, j)] = d, k * dt
            for v, other in ((i, j), (j, i)):
                if d < own[v][0]:
                    own[v] = (d, other, k * dt)
            if d < touch:
                closest = min(least, key=lambda pair: least[pair])  # the first in index order on a tie
                return (least[closest], closest, first[closest]), own, ((i, j), k)
    closest = min(least, key=lambda pair: least[pair])
    return (least[closest], closest, first[closest]), own, None


def place(w, positions: np.ndarray) -> None:
    for v, (x, y, z) in enumerate(positions):
        if w.vi[v, VehicleInts.kind] == KIND_UAV:
            w.vf[v, 0], w.vf[v, 2], w.vf[v, 4] = x, y, z
        else:
            w.vf[v, 0], w.vf[v, 1] = x, y


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("fleet", ["independent", "two-on-one"])
def test_the_sweep_finds_what_measuring_every_pair_found(seed: int, fleet: str):
    exp = independent_pairs(scenario_path(1), 9) if fleet == "independent" else \
        load_experiment(EXPERIMENTS / "fleet-2-uavs-1-ugv.toml")
    world, vehicles = build_world(exp, registry.get("consensus"), ticks_per_call=1, write_tlog=False)
    n = len(vehicles)
    excluded = {(min(p, int(world.pi[p, PairInts.ugv])), max(p, int(world.pi[p, PairInts.ugv])))
                for p in range(world.pi.shape[0])}
    rng = np.random.default_rng(seed)
    touch = 0.3 if seed % 2 else 0.0
    world.g[Globals.vehicle_radius_m] = touch / 2
    start = rng.integers(-20, 21, (n, 3)) * 0.5
    ticks = [start + np.cumsum(rng.integers(-1, 2, (40, n, 3)) * 0.5, axis=0)[k] * (1.0 - 0.02 * k) for k in range(40)]
    for p in ticks:  # UGVs at z = 0 (as the engine measures them); UAVs kept off their UGVs' plane
        for v in range(n):
            p[v, 2] = 0.0 if vehicles[v].name == "ugv" else abs(p[v, 2]) + 0.5
    (run_d, run_pair, run_t), own, touched = reference(ticks, excluded, touch, 0.02)
    code = RUNNING
    for k, p in enumerate(ticks):
        place(world, p)
        code = T.check_separations(world, k * 0.02)
        if code != RUNNING:
            break
    assert (code == COLLISION) == (touched is not None)
    if touched is not None:
        (i, j), k = touched
        assert (world.gi[GlobalInts.who], world.gi[GlobalInts.other], world.g[Globals.end_s]) == (i, j, k * 0.02)
    assert (world.sep[n, 0], (world.sep_who[n, 0], world.sep_who[n, 1]), world.sep[n, 1]) == (run_d, run_pair, run_t)
    for v in range(n):  # each vehicle's least, partner and time (a UGV whose only partners land on it: none)
        assert same((world.sep[v, 0], world.sep_who[v, 0], world.sep[v, 1]), own[v])
    assert math.isfinite(run_d) and run_d == min(d for d, _, _ in own)


def same(a: tuple, b: tuple) -> bool:
    """Equal to the bit, NaN equal to NaN."""
    return [repr(float(x)) for x in a] == [repr(float(x)) for x in b]


@pytest.mark.parametrize("same_tick", [False, True])
def test_of_two_pairs_equally_close_the_first_in_index_order_is_the_runs_least(same_tick: bool):
    """UGV 2 and UGV 4 come 1 m apart first; UAV 1 and UAV 3 exactly as close later (or in the same
    tick): the run's least is UAV 1 - UAV 3, when they first were that close."""
    world, vehicles = build_world(independent_pairs(scenario_path(1), 2), registry.get("consensus"),
                                  ticks_per_call=1, write_tlog=False)
    assert [v.name for v in vehicles] == ["uav", "uav", "ugv", "ugv"]
    far = np.array([[50.0, 0.0, 0.5], [-50.0, 0.0, 0.5], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    close = np.array([[10.0, 0.0, 0.5], [11.0, 0.0, 0.5], [0.0, 0.0, 0.0], [1.0 if same_tick else 3.0, 0.0, 0.0]])
    ticks = [far, close, far]
    expected, own, _ = reference(ticks, {(0, 2), (1, 3)}, 0.0, 0.02)
    for k, p in enumerate(ticks):
        place(world, p)
        assert T.check_separations(world, k * 0.02) == RUNNING
    assert expected == (1.0, (0, 1), 0.02)
    assert (world.sep[4, 0], (world.sep_who[4, 0], world.sep_who[4, 1]), world.sep[4, 1]) == expected
    assert all(same((world.sep[v, 0], world.sep_who[v, 0], world.sep[v, 1]), own[v]) for v in range(4))

"""`rvz scale`: the paper's scalability claim (Sec. V: consensus "provides better scalability")
measured on fleets of N = 1, 2, 4, ... pairs, both controllers.

The fleet is generated from scenario 1 (Sec. IV-B): N UGVs whose places p_r + d_j lie on a square
grid `spacing_m` apart, centred on p_r; UGV j starts where scenario 1's UGV starts relative to p_r
(p_g0 - p_r = [-5, -1]) but from its own place and turned about it by p times the golden angle
(so that the pairs differ and the graph's formation term acts), its UAV likewise ([0, 2] and 5 m
up). Every UGV
knows p_r (b_j = 1, as in the paper's pair); the UGVs form a ring on [consensus] ugv_graph (a path
for N = 2), so each consensus controller hears its vehicle, its UAV / UGV and two neighbours. No
obstacles; the vehicles' virtual force is off (with it on, every controller would hear every
vehicle, README "Fleets"), their least separation is measured all the same. The controllers run
onboard (`[link] controller_placement = "onboard"`: the 255 system ids carry 127 pairs; the joint
controller is one system, on UGV 1's companion computer).

Per N and controller: the last UAV's landing time, effort per vehicle (eq. 24, mean over the UGVs
and over the UAVs), least separation, packets per tick the busiest MAVLink node handles (a
controller: the LOCAL_POSITION_NED it decodes plus the setpoints it sends; a vehicle: its four
reports plus the setpoints it receives; HEARTBEATs at 1 Hz left out), bytes per second on the link
(every packet, from a short run's tlog), and wall time per simulated second.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rvzcli.config.experiment import Experiment, load_raw, parse_experiment_data, read_experiment_text
from rvzcli.config.scenarios import scenario_path
from rvzcli.control import registry
from rvzcli.core.errors import RvzError
from rvzcli.engine.layout import ControllerInts
from rvzcli.engine.loop import simulate
from rvzcli.engine.world import build_world
from rvzcli.link.tlog import TlogWriter

MAX_PAIRS = 127  # onboard controllers: 254 vehicle ids on one link
REPORTS_PER_TICK = 3  # LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT (HEARTBEAT at 1 Hz apart)
BYTES_RUN_S = 2.0  # the short run whose tlog gives the link's bytes per second
GOLDEN_ANGLE_RAD = math.pi * (3.0 - math.sqrt(5.0))  # pair p's start is scenario 1's turned by p times this

COLUMNS = ("pairs", "controller", "termination", "landing_time_last_s", "effort_ugv_mean", "effort_uav_mean",
           "least_separation_m", "busiest_node_packets_per_tick", "busiest_node", "link_packets_per_tick",
           "link_bytes_per_s", "wall_s", "simulated_s", "wall_ms_per_simulated_s")


@dataclass(frozen=True, slots=True)
class ScaleRow:
    pairs: int
    controller: str
    termination: str
    landing_time_last_s: float
    effort_ugv_mean: float
    effort_uav_mean: float
    least_separation_m: float
    busiest_node_packets_per_tick: int
    busiest_node: str
    link_packets_per_tick: float
    link_bytes_per_s: float
    wall_s: float
    simulated_s: float

    @property
    def wall_ms_per_simulated_s(self) -> float:
        return 1000.0 * self.wall_s / self.simulated_s

    def values(self) -> tuple[Any, ...]:
        return (*dataclasses.astuple(self), self.wall_ms_per_simulated_s)


def generated_fleet(pairs: int, spacing_m: float = 8.0) -> Experiment:
    """N pairs of scenario 1 in a square formation on a ring graph (the module's docstring); one UAV
    per UGV, so the per-pair efforts count every UGV once."""
    if not 1 <= pairs <= MAX_PAIRS:
        raise RvzError(f"pairs must be between 1 and {MAX_PAIRS} (a MAVLink link has 255 system ids), got {pairs}")
    path = scenario_path(1)
    base = load_raw(read_experiment_text(path), str(path))
    data = copy.deepcopy(base)
    uav, ugv = base["uav"], base["ugv"]
    pr = base["rendezvous"]["point_m"]
    side = math.ceil(math.sqrt(pairs))
    data["uav"], data["ugv"], data["obstacles"] = [], [], []
    for p in range(pairs):
        dx, dy = spacing_m * (p % side - (side - 1) / 2), spacing_m * (p // side - (side - 1) / 2)
        turn = p * GOLDEN_ANGLE_RAD  # each pair's start turned about its place, so that the pairs differ
        start_g = _turned(ugv["position_m"], pr, turn, dx, dy)
        start_a = [*_turned(uav["position_m"], pr, turn, dx, dy), uav["position_m"][2]]
        data["uav"].append({**uav, "position_m": start_a, "system_id": 2 * p + 1, "lands_on": 2 * p + 2})
        data["ugv"].append({**ugv, "position_m": start_g, "system_id": 2 * p + 2, "formation_offset_m": [dx, dy]})
    ring = [[2 * p + 2, 2 * ((p + 1) % pairs) + 2] for p in range(pairs)] if pairs > 2 else \
        ([[2, 4]] if pairs == 2 else [])
    data["consensus"]["ugv_graph"] = ring
    data["link"]["controller_placement"] = "onboard"
    data["experiment"]["name"] = f"scale-{pairs}"
    return parse_experiment_data(data, f"{path} as a formation of {pairs} pairs")


def _turned(start: Sequence[float], pr: Sequence[float], turn: float, dx: float, dy: float) -> list[float]:
    """Scenario 1's start relative to p_r, turned by `turn` [rad], from the place p_r + [dx, dy]."""
    rx, ry = start[0] - pr[0], start[1] - pr[1]
    c, s = math.cos(turn), math.sin(turn)
    return [pr[0] + dx + c * rx - s * ry, pr[1] + dy + s * rx + c * ry]


def busiest_node(exp: Experiment, controller: str) -> tuple[int, str]:
    """Packets per tick the busiest node handles, and which node (the world's wiring: who hears and
    commands whom), HEARTBEATs apart."""
    world, vehicles = build_world(exp, registry.get(controller), ticks_per_call=1, write_tlog=False)
    load = {f"{v.name.upper()} {v.system_id}": REPORTS_PER_TICK for v in vehicles}
    for c in range(world.ci.shape[0]):
        ci = world.ci[c]
        name = f"{controller} controller {c + 1} (system {ci[ControllerInts.system_id]})"
        load[name] = int(ci[ControllerInts.n_heard] + ci[ControllerInts.n_commands])
        for j in range(ci[ControllerInts.n_commands]):
            v = vehicles[int(world.targets[c, j])]
            load[f"{v.name.upper()} {v.system_id}"] += 1
    node = max(load, key=lambda k: load[k])
    return load[node], node


def link_bytes_per_s(exp: Experiment, controller: str) -> float:
    """Bytes per simulated second of every packet on the link (tlog stamps apart), from a short run."""
    short = dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, duration_s=BYTES_RUN_S))
    with tempfile.TemporaryDirectory(prefix="rvz-scale-") as tmp:
        path = Path(tmp) / "run.tlog"
        with TlogWriter(path) as tlog:
            result = simulate(short, controller, tlog)
            records = tlog.records
        return (path.stat().st_size - 8 * records) / result.metrics.end_time_s


def measure(pairs: int, controller: str) -> ScaleRow:
    exp = generated_fleet(pairs)
    simulate(dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, duration_s=0.1)), controller)  # compile/load
    start = time.perf_counter()
    result = simulate(exp, controller)
    wall = time.perf_counter() - start
    m = result.metrics
    per_pair = m.pairs or (m,)
    packets, node = busiest_node(exp, controller)
    ticks = m.end_time_s * exp.link.rate_hz
    least = min((s.distance_m for s in m.separations), default=math.nan)
    return ScaleRow(pairs, controller, m.termination.name.lower(),
                    m.landing_time_s if m.landing_time_s is not None else math.nan,
                    sum(p.effort_ugv_total for p in per_pair) / len(per_pair),
                    sum(p.effort_uav_total for p in per_pair) / len(per_pair),
                    least, packets, node, result.packets / ticks, link_bytes_per_s(exp, controller), wall,
                    m.end_time_s)


def scale_study(pair_counts: Sequence[int], controllers: Sequence[str] = ("consensus", "joint"),
                say: Callable[[str], None] | None = None) -> list[ScaleRow]:
    rows = []
    for n in pair_counts:
        for c in controllers:
            if say is not None:
                say(f"{n} pairs, {c}")
            rows.append(measure(n, c))
    return rows


def write_csv(rows: Sequence[ScaleRow], path: Path) -> None:
    with path.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(COLUMNS)
        for row in rows:
            out.writerow(row.values())


def figure(rows: Sequence[ScaleRow], path: Path) -> None:
    """Four panels against N (log 2; the last three log-log): last landing time, busiest node's
    packets per tick, link bytes per second, wall ms per simulated second; one line per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (("landing_time_last_s", "last UAV's landing time [s]"),
              ("busiest_node_packets_per_tick", "packets per tick, busiest node"),
              ("link_bytes_per_s", "bytes per second on the link"),
              ("wall_ms_per_simulated_s", "wall ms per simulated second"))
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    for ax, (key, label) in zip(axes.flat, panels, strict=True):
        for c in dict.fromkeys(r.controller for r in rows):
            mine = [r for r in rows if r.controller == c]
            ax.plot([r.pairs for r in mine], [getattr(r, key) for r in mine], "o-", label=c)
        ax.set_xscale("log", base=2)
        if key != "landing_time_last_s":  # log-log: a line of slope 1 is growth in proportion to N
            ax.set_yscale("log", base=2)
        ax.set_xlabel("pairs N")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle("rvz scale: generated formations of N scenario-1 pairs, ring graph")
    fig.savefig(path, dpi=110)
    plt.close(fig)

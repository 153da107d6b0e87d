"""Experiments of many independent pairs, made from a one-pair experiment file: pair p (from 0) is
the file's pair moved onto a square grid of `spacing_m` (column p mod n, row p // n, n the grid's
side), with its own copies of the obstacles and its own rendezvous point. The controllers run
onboard (`[link] controller_placement = "onboard"`), so the 255 system ids of a link carry up to
127 pairs (UAV 2p + 1, UGV 2p + 2)."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

from rvzcli.config.experiment import Experiment, load_raw, parse_experiment_data, read_experiment_text
from rvzcli.core.errors import RvzError

MAX_PAIRS = 127  # 254 vehicle ids


def independent_pairs(experiment_file: Path, pairs: int, spacing_m: float = 100.0) -> Experiment:
    """`pairs` copies of the file's single pair on a square grid `spacing_m` apart (paper frame)."""
    if not 1 <= pairs <= MAX_PAIRS:
        raise RvzError(f"pairs must be between 1 and {MAX_PAIRS} (a MAVLink link has 255 system ids), got {pairs}")
    base = load_raw(read_experiment_text(experiment_file), str(experiment_file))
    data = copy.deepcopy(base)
    uav, ugv = base["uav"], base["ugv"]
    point = base["rendezvous"]["point_m"]
    data["uav"], data["ugv"], data["obstacles"] = [], [], []
    side = math.ceil(math.sqrt(pairs))
    for p in range(pairs):
        dx, dy = spacing_m * (p % side), spacing_m * (p // side)
        data["uav"].append({**uav, "position_m": _moved(uav["position_m"], dx, dy), "system_id": 2 * p + 1,
                            "lands_on": 2 * p + 2})
        data["ugv"].append({**ugv, "position_m": _moved(ugv["position_m"], dx, dy), "system_id": 2 * p + 2,
                            "rendezvous_point_m": _moved(point, dx, dy)})
        data["obstacles"] += [{**o, "position_m": _moved(o["position_m"], dx, dy)}
                              for o in base.get("obstacles", [])]
    data["link"]["controller_placement"] = "onboard"
    data["experiment"]["name"] = f"{base['experiment']['name']}-{pairs}-pairs"
    return parse_experiment_data(data, f"{experiment_file} x {pairs} pairs")


def _moved(position: list[Any], dx: float, dy: float) -> list[float]:
    return [float(position[0]) + dx, float(position[1]) + dy, *map(float, position[2:])]

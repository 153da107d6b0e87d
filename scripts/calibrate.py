"""Reproduce the three calibrations rvz makes against the paper (README, "Calibration").

Each open parameter is fitted to exactly one number of the paper, by bisection, in this order
(later fits use the earlier results); every other number rvz reports is a prediction:

1. [descent] trigger_distance_m  <- Table I, consensus landing time (159.88 s)
2. [joint] lqr_r = rho * [1, w]  <- Table I, joint landing time (159.72 s). Q = I; the ratio w
   is Bryson's rule with the paper's own consensus commands at t = 0 as the acceptable input
   sizes, w = (|u_g(0)| / |u_a(0)|)^2, so only the overall scale rho is fitted
3. third obstacle height z3      <- Table II, consensus landing time (176.19 s); its x, y are the
   midpoint of the two controllers' scenario-1 UAV paths at that height, so it lies "on the UAV
   path right before it fully lands" (Sec. IV-C) for both controllers

Run: .venv/bin/python scripts/calibrate.py   (a few seconds with the compiled engine; prints each step and the results)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

from rvzcli.config.experiment import Experiment, load_experiment
from rvzcli.core.world import Obstacle
from rvzcli.engine.loop import ControllerChoice, simulate

ROOT = Path(__file__).resolve().parents[1]


def bisect(f: Callable[[float], float], target: float, lo: float, hi: float, tol: float,
           label: str) -> float:
    """Find x in [lo, hi] with f(x) = target, assuming f is monotonic on the bracket."""
    f_lo, f_hi = f(lo) - target, f(hi) - target
    print(f"  {label}: f({lo:g}) - target = {f_lo:+.4f}, f({hi:g}) - target = {f_hi:+.4f}")
    if f_lo * f_hi > 0:
        raise SystemExit(f"{label}: target not bracketed")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        f_mid = f(mid) - target
        print(f"  {label}: x = {mid:.6g}, f - target = {f_mid:+.4f}")
        if f_mid * f_lo > 0:
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def landing_time(exp: Experiment, choice: ControllerChoice) -> float:
    t = simulate(exp, choice).metrics.landing_time_s
    return math.inf if t is None else t


def with_trigger(exp: Experiment, distance: float) -> Experiment:
    return dataclasses.replace(exp, descent=dataclasses.replace(exp.descent, trigger_distance_m=distance))


def bryson_ratio(exp: Experiment) -> float:
    """(|u_g(0)| / |u_a(0)|)^2 for the consensus controllers of eq. (16)-(17) at the start."""
    c, (xa, ya, _), (xg, yg), (xr, yr, _) = (exp.consensus, exp.uav.position_m, exp.ugv.position_m,
                                            exp.rendezvous.point_m)
    u_g = math.hypot(c.k1 * (xa - xg) + c.k2 * (xr - xg), c.k1 * (ya - yg) + c.k2 * (yr - yg))
    u_a = math.hypot(c.k3 * (xg - xa), c.k3 * (yg - ya))
    return (u_g / u_a) ** 2


def with_rho(exp: Experiment, rho: float) -> Experiment:
    r = (round(rho, 2), round(rho * bryson_ratio(exp), 2))
    return dataclasses.replace(exp, joint=dataclasses.replace(exp.joint, lqr_r=r))


Path3 = tuple[list[float], list[float], list[float]]


def descent_path(exp: Experiment, choice: ControllerChoice) -> Path3:
    """The UAV's (z, x, y) after its descent starts, in increasing z (for interpolation)."""
    result = simulate(exp, choice)
    start = result.metrics.descent_start_s or 0.0
    rows = [r for r in result.timeseries if r[0] > start][::-1]
    return [r[3] for r in rows], [r[1] for r in rows], [r[2] for r in rows]


def third_obstacle_at(paths: list[Path3], z3: float) -> Obstacle:
    """Midpoint of the UAV paths at height z3, rounded to the cm, radius r = 0.2 m."""
    import numpy as np

    xs = [float(np.interp(z3, z, x)) for z, x, _ in paths]
    ys = [float(np.interp(z3, z, y)) for z, _, y in paths]
    position = (round(sum(xs) / len(xs), 2), round(sum(ys) / len(ys), 2), z3)
    return Obstacle(position, 0.2)


def with_third_obstacle(exp: Experiment, obstacle: Obstacle) -> Experiment:
    return dataclasses.replace(exp, obstacles=(*exp.obstacles[:2], obstacle))


def main() -> None:
    s1 = load_experiment(ROOT / "experiments" / "scenario1.toml")
    s2 = load_experiment(ROOT / "experiments" / "scenario2.toml")
    print("1. trigger distance on Table I consensus landing time 159.88 s")
    trigger = bisect(lambda d: landing_time(with_trigger(s1, d), ControllerChoice.CONSENSUS),
                     159.88, 0.10, 0.16, 1e-4, "trigger_distance_m")
    print(f"   trigger_distance_m = {trigger:.4f}")
    s1, s2 = with_trigger(s1, trigger), with_trigger(s2, trigger)
    print(f"2. joint LQR input scale rho on Table I joint landing time 159.72 s "
          f"(w = {bryson_ratio(s1):.4f})")
    rho = bisect(lambda r: landing_time(with_rho(s1, r), ControllerChoice.JOINT),
                 159.72, 60.0, 68.0, 0.02, "rho")
    s1, s2 = with_rho(s1, rho), with_rho(s2, rho)
    print(f"   lqr_r = {list(s1.joint.lqr_r)}")
    print("3. third obstacle height on Table II consensus landing time 176.19 s")
    paths = [descent_path(s1, c) for c in ControllerChoice]
    z3 = bisect(lambda z: -landing_time(with_third_obstacle(s2, third_obstacle_at(paths, z)),
                                        ControllerChoice.CONSENSUS),
                -176.19, 1.6, 4.0, 1e-3, "z3")
    z3 = round(z3, 2)
    print(f"   third obstacle position_m = {list(third_obstacle_at(paths, z3).position_m)}")


if __name__ == "__main__":
    main()

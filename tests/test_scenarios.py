"""Full runs of the paper's scenarios: landing, clearance, rendezvous point, step convergence."""

from __future__ import annotations

import dataclasses
import math

import pytest

from conftest import scenario
from rvzcli.engine.loop import ControllerChoice, simulate
from rvzcli.engine.metrics import Termination

RUNS = [(n, c.value) for n in (1, 2) for c in ControllerChoice]


@pytest.mark.parametrize("key", RUNS, ids=[f"scenario{n}-{c}" for n, c in RUNS])
def test_both_controllers_land_at_the_rendezvous_point_clear_of_obstacles(full_runs, key):
    m = full_runs[key].metrics
    assert m.termination is Termination.LANDED
    assert m.landing_time_s is not None and m.descent_start_s is not None
    assert m.descent_start_s < m.landing_time_s
    assert m.final_separation_m < 0.01
    assert abs(m.final_uav_altitude_m - 0.5) < 0.05
    assert m.final_uav_to_rendezvous_m < 0.1
    # neither vehicle ever within r of an obstacle centre (clearance = distance - r > 0)
    assert min(m.min_clearance_uav_m) > 0.0
    assert min(m.min_clearance_ugv_m) > 0.0


def descent_pd_landing_delay_s(exp) -> float:
    """Time for the descent PD z'' = kp (z_land - z) - kd z' (overdamped) to bring the UAV from rest at its
    starting altitude to within the landing tolerance of z_land, solved here in closed form and by bisection."""
    kp, kd = exp.descent.kp, exp.descent.kd
    root = math.sqrt(kd * kd - 4 * kp)
    slow, fast = (-kd + root) / 2, (-kd - root) / 2
    height = exp.uav.position_m[2] - exp.rendezvous.landing_altitude_m

    def error(t: float) -> float:
        return height * (fast * math.exp(slow * t) - slow * math.exp(fast * t)) / (fast - slow)

    lo, hi = 0.0, 1000.0
    for _ in range(60):
        lo, hi = ((lo + hi) / 2, hi) if error((lo + hi) / 2) > exp.rendezvous.landing_altitude_tolerance_m \
            else (lo, (lo + hi) / 2)
    return lo


@pytest.mark.parametrize("controller", ["joint", "consensus"])
def test_scenario1_lands_when_the_descent_pd_says_after_the_trigger(full_runs, controller):
    """Scenario 1: from the trigger on, the landing is the descent PD's own response (100.06 s with the
    paper's kp 0.02, kd 0.48 from 5 m to within 5 cm of 0.5 m), up to the attitude loop's lag."""
    m = full_runs[(1, controller)].metrics
    delay = descent_pd_landing_delay_s(scenario(1))
    assert delay == pytest.approx(100.06, abs=0.01)
    assert m.landing_time_s - m.descent_start_s == pytest.approx(delay, abs=0.25)


@pytest.mark.parametrize("controller", ["joint", "consensus"])
def test_scenario2s_third_obstacle_delays_the_landing(full_runs, controller):
    """Scenario 2 differs from 1 only by the third obstacle on the descent path: same trigger time, a landing
    delayed beyond the PD's response by the detour, and the UAV inside that obstacle's detection zone."""
    one, two = full_runs[(1, controller)].metrics, full_runs[(2, controller)].metrics
    assert two.descent_start_s == one.descent_start_s
    assert two.landing_time_s - two.descent_start_s > descent_pd_landing_delay_s(scenario(2)) + 5.0
    exp = scenario(2)
    third = exp.obstacles[2]
    # inside the zone: |p_a - p_o3| < q (+ r^2 with the paper's clearance), i.e. |p_a - p_o3| - r < q - r
    assert two.min_clearance_uav_m[2] < exp.avoidance.safe_distance_m - third.radius_m


@pytest.mark.parametrize(("n", "controller", "paper_s"), [(1, "consensus", 159.88), (1, "joint", 159.72),
                                                          (2, "consensus", 176.19)])
def test_calibrated_landing_times_hold_the_papers_values(full_runs, n, controller, paper_s):
    """The three calibrations of scripts/calibrate.py (trigger distance, rho, third obstacle's height) still
    give the paper's landing times (Tables I and II) to 0.05 s; the fourth landing time is a prediction."""
    assert full_runs[(n, controller)].metrics.landing_time_s == pytest.approx(paper_s, abs=0.05)


@pytest.mark.parametrize("n", [1, 2])
def test_each_vehicle_meets_the_obstacle_on_its_path(full_runs, n):
    """The avoidance really acted: each vehicle entered the detection zone (d < q) of the
    obstacle on its path, and the command differs from the controller's term."""
    for controller in ("joint", "consensus"):
        m = full_runs[(n, controller)].metrics
        assert m.min_clearance_ugv_m[0] < 1.0 - 0.2
        assert m.min_clearance_uav_m[1] < 1.0 - 0.2
        assert m.effort_ugv_total != pytest.approx(m.effort_ugv_controller, rel=1e-3)


def test_consensus_ugv_spends_less_and_uav_travels_further_than_with_joint(full_runs):
    for n in (1, 2):
        joint, consensus = full_runs[(n, "joint")].metrics, full_runs[(n, "consensus")].metrics
        assert consensus.effort_ugv_total < joint.effort_ugv_total
        assert consensus.distance_ugv_m < joint.distance_ugv_m
        assert consensus.distance_uav_m > joint.distance_uav_m


@pytest.mark.parametrize("controller", list(ControllerChoice))
def test_halving_the_step_changes_results_by_less_than_half_a_percent(full_runs, controller):
    exp = scenario(1)
    halved = dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, step_s=exp.sim.step_s / 2))
    fine = simulate(halved, controller).metrics
    coarse = full_runs[(1, controller.value)].metrics
    assert fine.landing_time_s == pytest.approx(coarse.landing_time_s, rel=5e-3)
    for name in ("effort_ugv_total", "effort_uav_total", "effort_ugv_controller",
                 "effort_uav_controller"):
        assert getattr(fine, name) == pytest.approx(getattr(coarse, name), rel=5e-3), name

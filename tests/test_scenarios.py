"""Full runs of the paper's scenarios: landing, clearance, rendezvous point, step convergence."""

from __future__ import annotations

import dataclasses

import pytest

from conftest import scenario
from rvzcli.engine.loop import ControllerChoice, simulate
from rvzcli.engine.metrics import Termination

RUNS = [(n, c.value) for n in (1, 2) for c in ControllerChoice]


@pytest.mark.parametrize("key", RUNS, ids=[f"scenario{n}-{c}" for n, c in RUNS])
def test_both_controllers_land_at_the_rendezvous_point_clear_of_obstacles(full_runs, key):
    m = full_runs[key].metrics
    assert m.termination is Termination.LANDED
    assert m.landing_time_s is not None and 100.0 < m.landing_time_s < 250.0
    assert m.final_separation_m < 0.01
    assert abs(m.final_uav_altitude_m - 0.5) < 0.05
    assert m.final_uav_to_rendezvous_m < 0.1
    # neither vehicle ever within r of an obstacle centre (clearance = distance - r > 0)
    assert min(m.min_clearance_uav_m) > 0.0
    assert min(m.min_clearance_ugv_m) > 0.0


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

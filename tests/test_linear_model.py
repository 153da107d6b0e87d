"""The simulation against the closed-loop linear model of eq. (22), and eq. (22)/(23) themselves."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import scenario
from rvzcli.analysis.linear import consensus_loop, initial_axes, linear_efforts
from rvzcli.engine.loop import ControllerChoice, simulate

PAPER_GAINS = (0.03, 0.034, 0.04, 0.2)

# Tolerances on e(t) and e_r(t): the UAV is not the ideal double integrator of eq. (22). Its
# attitude loop (10 rad/s, critically damped) realises a commanded acceleration about 0.2 s late,
# and setpoints are held for a 20 ms link tick. During the fast first swing (|de/dt| ~ 0.5 m/s)
# that lag shows as up to 6 cm of e, 1 % of the initial 5.8 m; e_r, driven by the UGV (an exact
# integrator), stays within 7 mm. The second test shows the gap is the inner loop's lag.
E_TOLERANCE_M = 0.07
E_R_TOLERANCE_M = 0.01


def obstacle_free(attitude_natural_frequency: float = 10.0):
    exp = scenario(1).without_obstacles()
    w = attitude_natural_frequency
    return dataclasses.replace(
        exp, sim=dataclasses.replace(exp.sim, duration_s=150.0),
        uav=dataclasses.replace(exp.uav, attitude_kp_1_s2=w * w, attitude_kd_1_s=2 * w))


def deviation_from_eq_22(exp, result) -> tuple[float, float]:
    """Largest |e_sim - e_linear| and |e_r,sim - e_r,linear| over both axes [m]."""
    rows = np.array(result.timeseries)[::25]
    loop = consensus_loop(*PAPER_GAINS)
    axes = initial_axes(exp.uav.position_m[:2], exp.ugv.position_m, exp.rendezvous.point_m[:2])
    worst_e = worst_er = 0.0
    for axis, (e_col, er_col) in enumerate(((7, 9), (8, 10))):
        predicted = loop.response(axes[axis], rows[:, 0])
        worst_e = max(worst_e, float(np.max(np.abs(rows[:, e_col] - predicted[:, 0]))))
        worst_er = max(worst_er, float(np.max(np.abs(rows[:, er_col] - predicted[:, 1]))))
    return worst_e, worst_er


@pytest.fixture(scope="module")
def obstacle_free_consensus():
    exp = obstacle_free()
    return exp, simulate(exp, ControllerChoice.CONSENSUS)


def test_eq_22_poles_are_the_roots_of_eq_23():
    k1, k2, k3, k4 = PAPER_GAINS
    roots = np.roots([1, k1 + k2 + k4, k3 + k2 * k4 + k4 * k1, k2 * k3])
    poles = consensus_loop(*PAPER_GAINS).poles
    assert np.sort_complex(poles) == pytest.approx(np.sort_complex(roots), abs=1e-12)
    assert np.all(poles.real < 0)


def test_consensus_errors_follow_the_linear_closed_loop(obstacle_free_consensus):
    exp, result = obstacle_free_consensus
    worst_e, worst_er = deviation_from_eq_22(exp, result)
    assert worst_e < E_TOLERANCE_M
    assert worst_er < E_R_TOLERANCE_M
    # and the errors really did go somewhere: from metres to below the landing precision
    assert result.metrics.final_separation_m < 0.01


def test_a_faster_attitude_loop_brings_the_simulation_closer_to_eq_22(obstacle_free_consensus):
    exp, result = obstacle_free_consensus
    fast = obstacle_free(20.0)
    slow_e, slow_er = deviation_from_eq_22(exp, result)
    fast_e, fast_er = deviation_from_eq_22(fast, simulate(fast, ControllerChoice.CONSENSUS))
    # halving the inner loop's lag roughly halves the gap (the 20 ms link hold stays)
    assert fast_e < 0.65 * slow_e
    assert fast_er < 0.65 * slow_er


def test_obstacle_free_efforts_match_the_linear_model(obstacle_free_consensus):
    exp, result = obstacle_free_consensus
    loop = consensus_loop(*PAPER_GAINS)
    axes = initial_axes(exp.uav.position_m[:2], exp.ugv.position_m, exp.rendezvous.point_m[:2])
    ugv, uav = linear_efforts(loop, axes)
    m = result.metrics
    # the run stops at landing, the integral of the model runs to infinity (the tail is < 0.1 %)
    assert m.effort_ugv_controller == pytest.approx(ugv, rel=0.01)
    # the attitude loop's lag makes the UAV overshoot a little more than the ideal double
    # integrator: about +9 % of effort at 10 rad/s (+4.6 % at 20 rad/s), never less than the model
    assert uav < m.effort_uav_controller < 1.12 * uav
    # without obstacles the virtual force never acts
    assert m.effort_ugv_total == m.effort_ugv_controller

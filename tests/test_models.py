"""Plants and onboard layers: exact linearisation of the UGV, ICR mismatch, UAV feedback
linearisation, as the engine integrates them (rvzcli.models, rvzcli.onboard)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rvzcli.models import quadrotor as quad
from rvzcli.models import skid_steer as ss
from rvzcli.onboard import uav_autopilot, ugv_autopilot

DT = 0.005


def uav_params() -> np.ndarray:
    return uav_autopilot.params_row(0.65, (7.5e-3, 7.5e-3, 1.3e-2), 0.23, 9.81, (100.0, 20.0, 25.0, 10.0), 0.0)


def ugv_rates(heading: float, command: tuple[float, float], x0: float, x_icr: float) -> tuple[float, ...]:
    p = ugv_autopilot.params_row(x_icr, x0)
    return ugv_autopilot.closed_loop((0.0, 0.0, heading), np.array([*command, 0.0]), p)


@pytest.mark.parametrize("heading", [0.0, 0.7, 2.0, -2.5])
@pytest.mark.parametrize("command", [(0.3, 0.1), (-0.2, 0.25)])
def test_ugv_follows_velocity_setpoint_exactly_when_x_icr_equals_x0(heading, command):
    d = ugv_rates(heading, command, x0=0.1, x_icr=0.1)
    assert d[0] == pytest.approx(command[0], abs=1e-12)
    assert d[1] == pytest.approx(command[1], abs=1e-12)


@pytest.mark.parametrize("heading", [0.3, 1.2, -2.0])
def test_ugv_icr_mismatch_gives_the_expected_velocity_error(heading):
    x0, x_icr = 0.1, 0.25
    v1, v2 = 0.3, -0.1
    d = ugv_rates(heading, (v1, v2), x0, x_icr)
    # Eq. (8) with eq. (9): the error lies along the body y axis, scaled by (x_icr / x0 - 1).
    c, s = math.cos(heading), math.sin(heading)
    lateral = (x_icr / x0 - 1.0) * (s * v1 - c * v2)
    assert d[0] - v1 == pytest.approx(lateral * s, abs=1e-12)
    assert d[1] - v2 == pytest.approx(-lateral * c, abs=1e-12)
    assert math.hypot(d[0] - v1, d[1] - v2) > 1e-3


@pytest.mark.parametrize("x0", [-0.1, 0.1])
def test_ugv_integrates_a_held_setpoint_along_a_straight_line(x0):
    state = np.zeros(ugv_autopilot.STATE_SIZE)
    state[:3] = ss.initial_state((0.0, 1.0), 0.4)
    setpoint, p = np.array([0.2, -0.1, 0.0]), ugv_autopilot.params_row(x0, x0)
    for _ in range(1000):
        ugv_autopilot.step(state, DT, setpoint, p)
    x, y, heading = state[:3]
    assert x == pytest.approx(1.0, abs=1e-9)
    assert y == pytest.approx(0.5, abs=1e-9)
    # zero dynamics: heading along the velocity for x0 < 0 (forward), against it for x0 > 0
    travel = math.atan2(-0.1, 0.2)
    expected = travel if x0 < 0 else travel + math.pi
    assert math.remainder(heading - expected, math.tau) == pytest.approx(0.0, abs=1e-4)  # e^(-2.2 * 5)
    ugv_autopilot.note_velocity(state, setpoint, p)
    assert ugv_autopilot.report(state)[3:5] == pytest.approx((0.2, -0.1), abs=1e-12)  # the reported velocity


def test_quadrotor_hovers_with_zero_setpoint():
    state, p = quad.initial_state((5.0, 4.0, 5.0), 0.0), uav_params()
    for _ in range(2000):
        uav_autopilot.step(state, DT, np.zeros(3), p)
    assert uav_autopilot.report(state)[:3] == pytest.approx((5.0, 4.0, 5.0), abs=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.9])
def test_quadrotor_autopilot_realises_the_commanded_acceleration(yaw):
    """Feedback linearisation (eq. 5 corrected, eq. 7): after the attitude transient, the
    vehicle accelerates as commanded in all three axes."""
    accel = np.array([0.2, -0.1, 0.05])
    p = uav_autopilot.params_row(0.65, (7.5e-3, 7.5e-3, 1.3e-2), 0.23, 9.81, (100.0, 20.0, 25.0, 10.0), yaw)
    state = quad.initial_state((0.0, 0.0, 5.0), yaw)
    for _ in range(400):  # 2 s: the 10 rad/s attitude loop has settled
        uav_autopilot.step(state, DT, accel, p)
    v0 = uav_autopilot.report(state)[3:6]
    for _ in range(200):
        uav_autopilot.step(state, DT, accel, p)
    v1 = uav_autopilot.report(state)[3:6]
    measured = [(b - a) / (200 * DT) for a, b in zip(v0, v1, strict=True)]
    # small-angle map of eq. (7): exact to second order in the tilt (about 1 degree here)
    assert measured == pytest.approx(tuple(accel), rel=2e-3, abs=2e-4)


def test_the_tilt_cap_holds_for_a_wild_setpoint():
    state, p = quad.initial_state((0.0, 0.0, 5.0), 0.0), uav_params()
    for _ in range(400):
        uav_autopilot.step(state, DT, np.array([50.0, 0.0, 0.0]), p)
    assert abs(state[quad.State.theta]) <= uav_autopilot.MAX_TILT_RAD * 1.01

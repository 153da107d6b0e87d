"""Plants and onboard layers: exact linearisation of the UGV, ICR mismatch, UAV feedback linearisation."""

from __future__ import annotations

import math

import pytest

from rvzcli.core.signals import Setpoint, SetpointKind
from rvzcli.models import quadrotor as quad
from rvzcli.models import skid_steer as ss
from rvzcli.onboard.uav_autopilot import AttitudeGains, QuadrotorVehicle
from rvzcli.onboard.ugv_autopilot import SkidSteerVehicle, autopilot_inputs

QUAD = quad.QuadrotorParams(0.65, 7.5e-3, 7.5e-3, 1.3e-2, 0.23, 9.81)
GAINS = AttitudeGains(100.0, 20.0, 25.0, 10.0)


@pytest.mark.parametrize("heading", [0.0, 0.7, 2.0, -2.5])
@pytest.mark.parametrize("command", [(0.3, 0.1), (-0.2, 0.25)])
def test_ugv_follows_velocity_setpoint_exactly_when_x_icr_equals_x0(heading, command):
    params = ss.SkidSteerParams(x_icr_m=0.1)
    v_x, w = autopilot_inputs(heading, (*command, 0.0), x0_m=0.1)
    d = ss.derivative([0.0, 0.0, heading], v_x, w, params)
    assert d[0] == pytest.approx(command[0], abs=1e-12)
    assert d[1] == pytest.approx(command[1], abs=1e-12)


@pytest.mark.parametrize("heading", [0.3, 1.2, -2.0])
def test_ugv_icr_mismatch_gives_the_expected_velocity_error(heading):
    x0, x_icr = 0.1, 0.25
    v1, v2 = 0.3, -0.1
    v_x, w = autopilot_inputs(heading, (v1, v2, 0.0), x0_m=x0)
    d = ss.derivative([0.0, 0.0, heading], v_x, w, ss.SkidSteerParams(x_icr))
    # Eq. (8) with eq. (9): the error lies along the body y axis, scaled by (x_icr / x0 - 1).
    c, s = math.cos(heading), math.sin(heading)
    lateral = (x_icr / x0 - 1.0) * (s * v1 - c * v2)
    assert d[0] - v1 == pytest.approx(lateral * s, abs=1e-12)
    assert d[1] - v2 == pytest.approx(-lateral * c, abs=1e-12)
    assert math.hypot(d[0] - v1, d[1] - v2) > 1e-3


@pytest.mark.parametrize("x0", [-0.1, 0.1])
def test_ugv_vehicle_integrates_a_held_setpoint_along_a_straight_line(x0):
    ugv = SkidSteerVehicle(ss.SkidSteerParams(x0), x0, (0.0, 1.0), 0.4)
    ugv.hold(Setpoint(SetpointKind.VELOCITY, (0.2, -0.1, 0.0)))
    for _ in range(1000):
        ugv.step(0.005)
    x, y, heading = ugv.state
    assert x == pytest.approx(1.0, abs=1e-9)
    assert y == pytest.approx(0.5, abs=1e-9)
    # zero dynamics: heading along the velocity for x0 < 0 (forward), against it for x0 > 0
    travel = math.atan2(-0.1, 0.2)
    expected = travel if x0 < 0 else travel + math.pi
    assert math.remainder(heading - expected, math.tau) == pytest.approx(0.0, abs=1e-4)  # e^(-2.2 * 5)


def test_quadrotor_hovers_with_zero_setpoint():
    uav = QuadrotorVehicle(QUAD, GAINS, (5.0, 4.0, 5.0), 0.0)
    for _ in range(2000):
        uav.step(0.005)
    assert uav.position_m == pytest.approx((5.0, 4.0, 5.0), abs=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.9])
def test_quadrotor_autopilot_realises_the_commanded_acceleration(yaw):
    """Feedback linearisation (eq. 5 corrected, eq. 7): after the attitude transient, the
    vehicle accelerates as commanded in all three axes."""
    accel = (0.2, -0.1, 0.05)
    uav = QuadrotorVehicle(QUAD, GAINS, (0.0, 0.0, 5.0), yaw)
    uav.hold(Setpoint(SetpointKind.ACCELERATION, accel))
    dt = 0.005
    for _ in range(400):  # 2 s: the 10 rad/s attitude loop has settled
        uav.step(dt)
    v0 = uav.telemetry(0.0).velocity_m_s
    for _ in range(200):
        uav.step(dt)
    v1 = uav.telemetry(0.0).velocity_m_s
    measured = [(b - a) / (200 * dt) for a, b in zip(v0, v1, strict=True)]
    # small-angle map of eq. (7): exact to second order in the tilt (about 1 degree here)
    assert measured == pytest.approx(accel, rel=2e-3, abs=2e-4)

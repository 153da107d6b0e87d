"""Each rule of the engine on given inputs, against the paper's equations computed by hand: the
controllers' laws, the descent latch, terminations, the lost-link hold and what the telemetry says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from conftest import scenario, shortened
from rvzcli.control import registry
from rvzcli.control.base import COMMON_SIZE, Command, Common, Known
from rvzcli.control.descent import Memory, vertical_acceleration
from rvzcli.control.gains import lqr_gain
from rvzcli.engine import tick as T
from rvzcli.engine.layout import COLLISION, DIVERGED, GlobalInts
from rvzcli.engine.loop import EngineRun, simulate
from rvzcli.engine.metrics import Termination
from rvzcli.link.tlog import TlogWriter
from rvzcli.onboard.state import VehicleFloats, VehicleInts
from rvzcli.reporting.logread import TlogReader

NO_OBSTACLES = np.zeros((0, 4))
UAV_ROW = (0.0, 4.0, 3.5, 4.8, 0.1, -0.05, 0.02)  # Known: t, x, y, z, vx, vy, vz (paper frame)
UGV_ROW = (0.0, 1.0, 1.5, 0.0, 0.05, 0.0, 0.0)


def params(exp, controller: str) -> np.ndarray:
    world = EngineRun(exp, registry.get(controller), None, 1).world
    return world.cparams[0].copy()


def call(controller: str, role: int, rows: list[tuple[float, ...]], exp=None) -> tuple[int, np.ndarray, np.ndarray]:
    exp = exp or scenario(1)
    plugin = registry.get(controller)
    p = params(exp, controller)
    known = np.ascontiguousarray(np.array(rows, float))
    memory = np.full(plugin.memory_size, math.nan)
    out = np.zeros((2, len(Command)))
    n = plugin.update(0.0, role, known, p, memory, NO_OBSTACLES, out)
    return n, out, memory


def test_consensus_is_eq_16_and_17():
    exp = scenario(1)
    c, (rx, ry, _) = exp.consensus, exp.rendezvous.point_m
    n, out, _ = call("consensus", 0, [UGV_ROW, UAV_ROW])  # the UGV's controller hears (UGV, UAV)
    assert n == 1
    assert out[0, 0] == pytest.approx(c.k1 * (4.0 - 1.0) + c.k2 * (rx - 1.0), rel=1e-15)  # eq. (16)
    assert out[0, 1] == pytest.approx(c.k1 * (3.5 - 1.5) + c.k2 * (ry - 1.5), rel=1e-15)
    n, out, _ = call("consensus", 1, [UAV_ROW, UGV_ROW])  # the UAV's controller hears (UAV, UGV)
    assert out[0, 0] == pytest.approx(c.k3 * (1.0 - 4.0) - c.k4 * 0.1, rel=1e-15)  # eq. (17)
    assert out[0, 1] == pytest.approx(c.k3 * (1.5 - 3.5) - c.k4 * (-0.05), rel=1e-15)


def test_joint_is_eq_13_and_14_with_the_rendezvous_pull_toward_p_r():
    exp = scenario(1)
    (k11, k12), (k21, k22) = lqr_gain(exp.joint.lqr_q, exp.joint.lqr_r)
    kr, (rx, ry, _) = exp.joint.k_r, exp.rendezvous.point_m
    n, out, _ = call("joint", 0, [UAV_ROW, UGV_ROW])
    assert n == 2  # the UGV's command first, then the UAV's
    ex, ey = 4.0 - 1.0, 3.5 - 1.5
    assert out[0, 0] == pytest.approx(-(k11 * ex + k12 * 0.1) + kr * (rx - 1.0), rel=1e-14)
    assert out[0, 1] == pytest.approx(-(k11 * ey + k12 * -0.05) + kr * (ry - 1.5), rel=1e-14)
    assert out[1, 0] == pytest.approx(-(k21 * ex + k22 * 0.1), rel=1e-14)
    assert kr * (rx - 1.0) > 0  # p_r east of the UGV pulls it east


@pytest.mark.parametrize(("controller", "role"), [("consensus", 0), ("consensus", 1), ("joint", 0)])
def test_no_command_before_every_vehicle_heard_has_reported(controller, role):
    unknown = (math.nan,) * len(Known)
    assert call(controller, role, [UAV_ROW, unknown])[0] == 0
    assert call(controller, role, [unknown, UGV_ROW])[0] == 0


def test_the_descent_holds_the_cruise_altitude_then_latches():
    memory = np.full(2, math.nan)
    kp, kd, trigger, land = 0.02, 0.48, 0.14, 0.5
    a = vertical_acceleration(1.0, 5.0, 0.0, 3.0, memory, kp, kd, trigger, land)  # far: hold cruise (5 m)
    assert a == 0.0 and memory[Memory.cruise_altitude_m] == 5.0 and math.isnan(memory[Memory.started_s])
    a = vertical_acceleration(2.0, 4.9, -0.1, 2.0, memory, kp, kd, trigger, land)
    assert a == pytest.approx(kp * (5.0 - 4.9) - kd * -0.1)  # back toward the first report's altitude
    a = vertical_acceleration(3.0, 4.9, 0.0, 0.1, memory, kp, kd, trigger, land)  # horizontal 0.1 < 0.14
    assert memory[Memory.started_s] == 3.0 and a == pytest.approx(kp * (land - 4.9))
    a = vertical_acceleration(4.0, 4.8, 0.0, 5.0, memory, kp, kd, trigger, land)  # far again: still descends
    assert memory[Memory.started_s] == 3.0 and a == pytest.approx(kp * (land - 4.8))


def test_a_vehicle_entering_an_obstacle_ends_the_run_as_a_collision():
    exp = scenario(1)
    run = EngineRun(exp, registry.get("consensus"), None, 1)
    w = run.world
    w.vf[1, 0], w.vf[1, 1] = exp.obstacles[0].position_m[:2]  # the UGV onto obstacle 1's centre
    assert T.check_termination(w, 1.0) == COLLISION
    assert (int(w.gi[GlobalInts.who]), int(w.gi[GlobalInts.obstacle])) == (1, 0)


def test_a_non_finite_or_far_state_ends_the_run_as_diverged():
    exp = scenario(1)
    for value in (math.nan, 2.0 * exp.sim.divergence_distance_m):
        run = EngineRun(exp, registry.get("consensus"), None, 1)
        run.world.vf[0, 4] = value  # the UAV's altitude
        assert T.check_termination(run.world, 1.0) == DIVERGED


def test_the_lost_link_hold_starts_after_the_timeout_and_ends_with_the_next_setpoint():
    """No controller answers: after [link] lost_link_timeout_s the UAV brakes (a = -k v) and the UGV
    stops; the first obeyed setpoint ends the hold, and its length is counted."""
    exp = scenario(1)
    run = EngineRun(exp, None, None, 200)
    w = run.world
    w.vf[0, 1] = 0.4  # the UAV drifts east at 0.4 m/s
    timeout_ticks = round(exp.link.lost_link_timeout_s / exp.link.tick_s)
    for k in range(timeout_ticks + 5):
        run.begin_tick(k)
        T.end_tick(w, k)
    assert w.vi[0, VehicleInts.holding] == 1 and w.vi[0, VehicleInts.holds] == 1
    assert w.vf[0, VehicleFloats.first_hold_s] == pytest.approx(exp.link.lost_link_timeout_s)
    assert w.vf[0, VehicleFloats.setpoint_x] == pytest.approx(-exp.link.lost_link_brake_1_s * w.vf[0, 1], rel=0.05)
    assert tuple(w.vf[1, VehicleFloats.setpoint_x:VehicleFloats.setpoint_x + 3]) == (0.0, 0.0, 0.0)
    k = timeout_ticks + 5
    run.begin_tick(k)
    mav = mavlink2.MAVLink(None, srcSystem=exp.link.uav_controller_id, srcComponent=191)
    ms = round(k * exp.link.tick_s * 1000)
    packet = mav.set_position_target_local_ned_encode(ms, 1, 1, 1, 3135, 0, 0, 0, 0, 0, 0, 0.01, 0.0, 0.0, 0, 0
                                                      ).pack(mav)
    assert run.inject(packet, k) == 0
    T.end_tick(w, k)
    assert w.vi[0, VehicleInts.holding] == 0
    assert w.vf[0, VehicleFloats.held_s] == pytest.approx(k * exp.link.tick_s - exp.link.lost_link_timeout_s)
    assert w.vi[1, VehicleInts.holding] == 1  # the UGV got nothing: it still holds


def test_telemetry_says_what_the_true_state_is(tmp_path):
    """ATTITUDE: roll, -theta, the heading in NED (pi/2 - psi); GLOBAL_POSITION_INT: NED velocities
    [cm/s] and hdg [cdeg]; LOCAL_POSITION_NED: NED of the paper frame: against timeseries.csv's
    true positions at the same tick."""
    exp = shortened(scenario(1), 2.0)
    with TlogWriter(tmp_path / "run.tlog") as tlog:
        result = simulate(exp, "consensus", tlog)
    rows = {round(r[0] * 1000): r for r in result.timeseries}
    messages = list(TlogReader(tmp_path / "run.tlog").messages())
    lpn = [m for m in messages if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1]
    for m in lpn:
        row = rows[m.time_boot_ms]
        assert (m.x, m.y, m.z) == pytest.approx((row[2], row[1], -row[3]), abs=1e-5)  # N = y, E = x, D = -z
    ugv_att = [m for m in messages if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 2]
    for m in ugv_att:
        heading = rows[m.time_boot_ms][6]
        assert m.roll == 0.0 and m.pitch == 0.0
        assert m.yaw == pytest.approx(math.remainder(math.pi / 2 - heading, math.tau), abs=1e-6)
    gpi = [m for m in messages if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 2]
    for m, att in zip(gpi, ugv_att, strict=True):
        assert m.hdg == round(math.degrees(att.yaw) * 100) % 36000 or abs(m.hdg - round(math.degrees(att.yaw) * 100)
                                                                             % 36000) <= 1
    final = gpi[-1]
    assert math.hypot(final.vx, final.vy) > 0  # the UGV is moving
    assert result.metrics.termination is Termination.TIME_LIMIT


def test_the_common_block_carries_the_experiments_values():
    exp = scenario(1)
    p = params(exp, "consensus")
    assert p[Common.fcr] == exp.avoidance.fcr and p[Common.safe_distance_m] == exp.avoidance.safe_distance_m
    assert p[Common.trigger_distance_m] == exp.descent.trigger_distance_m
    assert (p[Common.rendezvous_x_m], p[Common.rendezvous_y_m]) == exp.rendezvous.point_m[:2]
    assert tuple(p[COMMON_SIZE:]) == (exp.consensus.k1, exp.consensus.k2, exp.consensus.k3, exp.consensus.k4)

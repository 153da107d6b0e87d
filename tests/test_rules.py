"""Each rule of the engine on given inputs, against the paper's equations computed by hand: the
controllers' laws, the descent latch, terminations, the lost-link hold and what the telemetry says."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from conftest import scenario, shortened
from rvzcli.control import registry
from rvzcli.control.avoidance import obstacle_rows, virtual_force
from rvzcli.control.base import COMMON_SIZE, Command, Common, Known
from rvzcli.control.descent import Memory, vertical_acceleration
from rvzcli.control.gains import lqr_gain
from rvzcli.core.world import Clearance, Obstacle
from rvzcli.engine import tick as T
from rvzcli.engine.layout import COLLISION, DIVERGED, GlobalInts
from rvzcli.engine.loop import EngineRun, simulate
from rvzcli.engine.metrics import Termination
from rvzcli.link.tlog import TlogWriter
from rvzcli.models import quadrotor as quad
from rvzcli.onboard import failsafe, uav_autopilot, ugv_autopilot
from rvzcli.onboard import setpoint_checks as checks
from rvzcli.onboard.state import KIND_UAV, KIND_UGV, VEHICLE_FLOATS, VEHICLE_INTS, VehicleFloats, VehicleInts
from rvzcli.reporting.logread import TlogReader

NO_OBSTACLES = np.zeros((0, 4))
UAV_ROW = (0.0, 4.0, 3.5, 4.8, 0.1, -0.05, 0.02)  # Known: t, x, y, z, vx, vy, vz (paper frame)
UGV_ROW = (0.0, 1.0, 1.5, 0.0, 0.05, 0.0, 0.0)


def params(exp, controller: str) -> np.ndarray:
    world = EngineRun(exp, registry.get(controller), None, 1).world
    return world.cparams[0].copy()


def call(controller: str, role: int, rows: list[tuple[float, ...]], exp=None,
         obstacles: np.ndarray = NO_OBSTACLES) -> tuple[int, np.ndarray, np.ndarray]:
    exp = exp or scenario(1)
    plugin = registry.get(controller)
    p = params(exp, controller)
    known = np.ascontiguousarray(np.array(rows, float))
    memory = np.full(plugin.memory_size, math.nan)
    out = np.zeros((2, len(Command)))
    n = plugin.update(0.0, role, known, p, memory, np.ascontiguousarray(obstacles), out)
    return n, out, memory


def test_consensus_is_eq_16_and_17():
    exp = scenario(1)
    c, (rx, ry, _) = exp.consensus, exp.rendezvous.point_m
    n, out, _ = call("consensus", 0, [UGV_ROW, UAV_ROW])  # the UGV's controller hears (UGV, UAV)
    assert n == 1
    assert out[0, 0] == pytest.approx(c.k1 * (4.0 - 1.0) + c.k2 * (rx - 1.0), rel=1e-15)  # eq. (16)
    assert out[0, 1] == pytest.approx(c.k1 * (3.5 - 1.5) + c.k2 * (ry - 1.5), rel=1e-15)
    n, out, _ = call("consensus", 1, [UAV_ROW, UGV_ROW])  # the UAV's controller hears (UAV, UGV)
    assert n == 1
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
    c = exp.consensus
    assert tuple(p[COMMON_SIZE:COMMON_SIZE + 5]) == (c.k1, c.k2, c.k3, c.k4, c.k5)
    assert p[Common.vehicle_safe_distance_m] == exp.avoidance.vehicle_safe_distance_m == 0.0  # off by default
    # then the fleet's: the UGV knows p_r (b = 1), no formation offset, no deck slot; one UAV, no
    # neighbours, no vehicles to avoid; the UAV's deck slot [0, 0]
    assert tuple(p[COMMON_SIZE + 5:]) == (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)


def eq_12(p: tuple[float, float, float], o: Obstacle, clearance: Clearance, fcr: float, q: float) -> np.ndarray:
    """u_oa of eq. (11)-(12) for one obstacle, written out: F_cr / d^2 (1/d - 1/q) (p - p_o) / d."""
    offset = np.subtract(p, o.position_m)
    d = float(np.linalg.norm(offset)) - (o.radius_m**2 if clearance is Clearance.PAPER else o.radius_m)
    return fcr / d**2 * (1 / d - 1 / q) * offset / d if 0 < d < q else np.zeros(3)


# Near the UGV of UGV_ROW (in range, off its axis) and near the UAV of UAV_ROW (above the ground)
GROUND_OBSTACLE, AIR_OBSTACLE = Obstacle((1.5, 1.8, 0.0), 0.2), Obstacle((4.3, 3.2, 4.6), 0.3)


@pytest.mark.parametrize("clearance", [Clearance.PAPER, Clearance.RADIUS])
def test_the_laws_add_the_virtual_force_with_the_experiments_clearance(clearance):
    """The UGV's command gets the planar force at z = 0, the UAV's the 3-D one, in the avoidance columns,
    with the clearance the experiment names (the two differ here)."""
    exp = scenario(1)
    exp = dataclasses.replace(exp, avoidance=dataclasses.replace(exp.avoidance, clearance=clearance))
    fcr, q = exp.avoidance.fcr, exp.avoidance.safe_distance_m
    rows = obstacle_rows([GROUND_OBSTACLE, AIR_OBSTACLE])
    avoid = slice(Command.avoidance_x, Command.avoidance_z + 1)
    _, out, _ = call("consensus", 0, [UGV_ROW, UAV_ROW], exp, rows)
    expected = eq_12((1.0, 1.5, 0.0), GROUND_OBSTACLE, clearance, fcr, q)
    assert np.linalg.norm(expected) > 0.01 and expected[2] == 0.0
    assert out[0, avoid] == pytest.approx(expected, rel=1e-12)
    assert out[0, Command.feedback_z] == 0.0  # a ground vehicle: no vertical command
    other = Clearance.RADIUS if clearance is Clearance.PAPER else Clearance.PAPER
    assert out[0, Command.avoidance_x] != pytest.approx(eq_12((1.0, 1.5, 0.0), GROUND_OBSTACLE, other, fcr, q)[0])
    _, out, _ = call("consensus", 1, [UAV_ROW, UGV_ROW], exp, rows)
    expected = eq_12(UAV_ROW[1:4], AIR_OBSTACLE, clearance, fcr, q)
    assert abs(expected[2]) > 0.01
    assert out[0, avoid] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("offset", [(0.0, 1.5, 0.0), (0.0, 0.0, -1.5), (0.9, 0.9, 0.0)])
def test_the_virtual_force_is_off_beyond_q_across_the_axes_too(offset):
    """d > q (here d = 1.5 - r^2 or 1.27 - r^2 with q = 1) with |x - x_o| < q: no force (the factor
    1/d - 1/q would turn it into a pull)."""
    o = GROUND_OBSTACLE
    p = np.add(o.position_m, offset)
    assert virtual_force(*p, obstacle_rows([o]), 0.03, 1.0, True) == (0.0, 0.0, 0.0)


def test_the_virtual_force_sums_the_obstacles_in_range_past_those_that_are_not():
    """Three obstacles: out of range along x, out of range across (|x - x_o| < q but d > q), in range;
    with q = 0.8 (not 1, so that 1/q and q differ) the force is eq. (12) of the third alone."""
    q, p = 0.8, (1.0, 2.0, 0.5)
    far_x, far_across, near = Obstacle((3.0, 2.0, 0.5), 0.2), Obstacle((1.0, 3.2, 0.5), 0.2), \
        Obstacle((1.3, 2.4, 0.3), 0.2)
    f = virtual_force(*p, obstacle_rows([far_x, far_across, near]), 0.03, q, True)
    expected = eq_12(p, near, Clearance.PAPER, 0.03, q)
    assert np.linalg.norm(expected) > 0.01
    assert f == pytest.approx(tuple(expected), rel=1e-12)


@pytest.mark.parametrize(("controller", "speaks_as"), [("consensus", "uav_controller_id"),
                                                       ("joint", "joint_controller_id")])
def test_the_descending_role_times_and_announces_the_descent(controller, speaks_as, tmp_path):
    """A trigger distance larger than the scenario: the descent starts with the first UAV command; the
    run's metrics give its start and the role that runs the descent announces it (STATUSTEXT), once."""
    exp = shortened(scenario(1), 0.3)
    exp = dataclasses.replace(exp, descent=dataclasses.replace(exp.descent, trigger_distance_m=100.0))
    with TlogWriter(tmp_path / "run.tlog") as tlog:
        result = simulate(exp, controller, tlog)
    assert result.metrics.descent_start_s is not None and 0.0 <= result.metrics.descent_start_s <= 0.1
    texts = [m for m in TlogReader(tmp_path / "run.tlog").messages() if m.get_type() == "STATUSTEXT"]
    assert [m.get_srcSystem() for m in texts] == [getattr(exp.link, speaks_as)]


def test_the_force_near_the_x_bound_of_the_range_and_at_d_zero():
    """0.9 m east of the centre (d = 0.86 < q = 1: in range, though |x - x_o| > q - r); and d = 0 exactly
    (at r^2 from the centre, r = 0.5), where eq. (12) is singular: no force."""
    o = Obstacle((1.0, 2.0, 0.0), 0.2)
    f = virtual_force(1.9, 2.0, 0.0, obstacle_rows([o]), 0.03, 1.0, True)
    assert f == pytest.approx(tuple(eq_12((1.9, 2.0, 0.0), o, Clearance.PAPER, 0.03, 1.0)), rel=1e-12)
    assert f[0] > 0.005  # pushes east
    assert virtual_force(1.25, 2.0, 0.0, obstacle_rows([Obstacle((1.0, 2.0, 0.0), 0.5)]), 0.03, 1.0, True) \
        == (0.0, 0.0, 0.0)


def test_the_descent_triggers_on_the_horizontal_uav_ugv_distance_strictly_below_the_trigger():
    """UAV_ROW and UGV_ROW are hypot(3, 2) = 3.606 m apart horizontally: a 3.7 m trigger starts the
    descent on the first command, a 3.5 m one does not; a separation equal to the trigger does not."""
    exp = scenario(1)
    for trigger, starts in ((3.7, True), (3.5, False)):
        e = dataclasses.replace(exp, descent=dataclasses.replace(exp.descent, trigger_distance_m=trigger))
        _, _, memory = call("consensus", 1, [UAV_ROW, UGV_ROW], e)
        assert bool(memory[Memory.started_s] == 0.0) is starts and math.isnan(memory[Memory.started_s]) is not starts
    memory = np.full(2, math.nan)
    vertical_acceleration(1.0, 5.0, 0.0, 0.14, memory, 0.02, 0.48, 0.14, 0.5)
    assert math.isnan(memory[Memory.started_s])


def vehicle(kind: int, heard_s: float) -> tuple[np.ndarray, np.ndarray]:
    """One vehicle's rows as the engine starts them (no hold yet), last obeyed setpoint at heard_s."""
    vf, vi = np.zeros(VEHICLE_FLOATS), np.zeros(VEHICLE_INTS, dtype=np.int64)
    vf[VehicleFloats.hold_start_s] = vf[VehicleFloats.first_hold_s] = math.nan
    vf[VehicleFloats.heard_s] = heard_s
    vi[VehicleInts.kind] = kind
    return vf, vi


def test_the_hold_starts_timeout_after_the_last_obeyed_setpoint_and_brakes_every_axis():
    vf, vi = vehicle(KIND_UAV, heard_s=10.0)
    vf[quad.State.xd], vf[quad.State.yd], vf[quad.State.zd] = 0.4, -0.2, 0.1
    timeout, brake = 0.5, 2.0
    failsafe.update(vf, vi, 10.49, timeout, brake)  # 0.49 s of silence: not yet
    assert vi[VehicleInts.holding] == 0 and math.isnan(vf[VehicleFloats.first_hold_s])
    failsafe.update(vf, vi, 10.5, timeout, brake)
    assert (vi[VehicleInts.holding], vi[VehicleInts.holds]) == (1, 1)
    assert (vf[VehicleFloats.hold_start_s], vf[VehicleFloats.first_hold_s]) == (10.5, 10.5)
    setpoint = slice(VehicleFloats.setpoint_x, VehicleFloats.setpoint_z + 1)
    assert tuple(vf[setpoint]) == pytest.approx((-0.8, 0.4, -0.2), abs=1e-15)  # a = -k v on x, y and z
    vf[quad.State.xd], vf[quad.State.yd], vf[quad.State.zd] = 0.2, 0.1, -0.3
    failsafe.update(vf, vi, 10.55, timeout, brake)  # still holding: recomputed, not counted again
    assert tuple(vf[setpoint]) == pytest.approx((-0.4, -0.2, 0.6), abs=1e-15) and vi[VehicleInts.holds] == 1


def test_the_ugv_stops_on_every_axis_and_an_obeyed_setpoint_ends_the_hold_and_counts_it():
    vf, vi = vehicle(KIND_UGV, heard_s=2.0)
    vf[VehicleFloats.setpoint_x:VehicleFloats.setpoint_z + 1] = (0.3, -0.2, 0.1)
    failsafe.update(vf, vi, 3.0, 0.5, 2.0)
    assert tuple(vf[VehicleFloats.setpoint_x:VehicleFloats.setpoint_z + 1]) == (0.0, 0.0, 0.0)
    vi[VehicleInts.accepted] += 1  # a setpoint obeyed during the tick at 4.25 s
    failsafe.update(vf, vi, 4.25, 0.5, 2.0)
    assert vi[VehicleInts.holding] == 0 and vf[VehicleFloats.held_s] == pytest.approx(1.25)
    assert vf[VehicleFloats.heard_s] == 4.25
    failsafe.update(vf, vi, 5.0, 0.5, 2.0)  # the second hold: counted, the first one's time kept
    assert vi[VehicleInts.holds] == 2 and vf[VehicleFloats.first_hold_s] == 3.0


def test_setpoints_obeyed_without_a_hold_count_no_held_time():
    vf, vi = vehicle(KIND_UAV, heard_s=0.0)
    for k in range(1, 4):
        vi[VehicleInts.accepted] += 1
        failsafe.update(vf, vi, 0.1 * k, 0.5, 2.0)
        assert vf[VehicleFloats.heard_s] == 0.1 * k
    assert vf[VehicleFloats.held_s] == 0.0 and vi[VehicleInts.holds] == 0


def refusal(stamp_ms: int, clock_ms: int, last_ms: int, verdict: int = 0, allowed: bool = True, frame: int = 1,
            mask: int = 3135, x: float = 0.1) -> int:
    return checks.refusal(verdict, allowed, frame, 1, mask, 3135, x, 0.0, 0.0, stamp_ms, clock_ms, last_ms)


def test_the_setpoint_checks_boundaries_and_what_none_yet_means():
    """-1: no telemetry sent / no setpoint obeyed yet, so neither time check applies; a stamp equal to
    the latest telemetry is obeyed, one equal to the last obeyed setpoint is not newer."""
    assert refusal(5, clock_ms=-1, last_ms=-1) == checks.OBEY
    assert refusal(0, clock_ms=-1, last_ms=-1) == checks.OBEY
    assert refusal(100, clock_ms=100, last_ms=-1) == checks.OBEY
    assert refusal(101, clock_ms=100, last_ms=-1) == checks.AHEAD
    assert refusal(50, clock_ms=100, last_ms=50) == checks.OUT_OF_ORDER
    assert refusal(51, clock_ms=100, last_ms=50) == checks.OBEY
    assert refusal(0, clock_ms=100, last_ms=0) == checks.OUT_OF_ORDER
    assert refusal(5, clock_ms=0, last_ms=-1) == checks.AHEAD  # telemetry stamped 0 ms is telemetry
    assert refusal(5, 100, -1, frame=0) == checks.FRAME  # any other frame, below or above
    assert refusal(5, 100, -1, mask=3134) == checks.TYPE_MASK
    for value in (math.nan, math.inf, -math.inf):
        assert refusal(51, 100, 50, x=value) == checks.NON_FINITE
    # in order: the first failed check is the reason
    assert refusal(200, 100, 300, verdict=2, allowed=False, frame=8, mask=0, x=math.nan) == 2
    assert refusal(200, 100, 300, allowed=False, frame=8, mask=0, x=math.nan) == checks.UNKNOWN_SOURCE
    assert refusal(200, 100, 300, frame=8, mask=0, x=math.nan) == checks.FRAME
    assert refusal(200, 100, 300, mask=0, x=math.nan) == checks.TYPE_MASK
    assert refusal(200, 100, 300, x=math.nan) == checks.NON_FINITE
    assert refusal(200, 100, 300) == checks.AHEAD


UAV_PARAMS = uav_autopilot.params_row(0.65, (7.5e-3, 8.0e-3, 1.3e-2), 0.23, 9.81, (100.0, 20.0, 25.0, 10.0), 0.3)
# x, xd, y, yd, z, zd, phi, phid, theta, thetad, psi, psid: every component different and nonzero
UAV_STATE = (1.0, 0.2, 2.0, -0.1, 4.0, 0.05, 0.03, -0.2, -0.04, 0.1, 0.5, 0.3)


def test_the_uav_autopilot_inputs_are_eq_7_and_the_attitude_pd():
    """U1 = m (v_z + g) / (cos phi cos theta); [theta_d, phi_d] = m / U1 [[c, s], [s, -c]] v_a (c, s of psi);
    U2..U4 = I / l (kp error - kd rate), the yaw error to the held heading."""
    m, (ix, iy, iz), arm, g, (kp, kd, kyp, kyd), yaw = 0.65, (7.5e-3, 8.0e-3, 1.3e-2), 0.23, 9.81, \
        (100.0, 20.0, 25.0, 10.0), 0.3
    s, accel = UAV_STATE, np.array([0.2, -0.1, 0.3])
    u = uav_autopilot.inputs(s, quad.attitude_trig(s), accel, UAV_PARAMS)
    u1 = m * (0.3 + g) / (math.cos(0.03) * math.cos(-0.04))
    c, sn = math.cos(0.5), math.sin(0.5)
    theta_d, phi_d = m / u1 * (c * 0.2 + sn * -0.1), m / u1 * (sn * 0.2 - c * -0.1)
    assert u[0] == pytest.approx(u1, rel=1e-14)
    assert u[1] == pytest.approx(ix / arm * (kp * (phi_d - 0.03) - kd * -0.2), rel=1e-12)
    assert u[2] == pytest.approx(iy / arm * (kp * (theta_d + 0.04) - kd * 0.1), rel=1e-12)
    assert u[3] == pytest.approx(iz / arm * (kyp * (yaw - 0.5) - kyd * 0.3), rel=1e-12)
    far = (*s[:10], 0.3 - 3.5, 0.0)  # a yaw error of 3.5 rad is the error 3.5 - 2 pi the other way
    assert uav_autopilot.inputs(far, quad.attitude_trig(far), accel, UAV_PARAMS)[3] == pytest.approx(
        iz / arm * kyp * (3.5 - 2 * math.pi), rel=1e-12)
    wrapped = (*s[:10], 0.5 + 2 * math.pi, 0.3)  # the same heading one turn on: the same yaw torque
    assert uav_autopilot.inputs(wrapped, quad.attitude_trig(wrapped), accel, UAV_PARAMS)[3] == pytest.approx(u[3])
    descending = np.array([0.2, -0.1, -0.3])  # U1 below the hover thrust: eq. (7) scales by m / U1 all the same
    u = uav_autopilot.inputs(s, quad.attitude_trig(s), descending, UAV_PARAMS)
    u1 = m * (g - 0.3) / (math.cos(0.03) * math.cos(-0.04))
    assert u[0] == pytest.approx(u1, rel=1e-14)
    assert u[2] == pytest.approx(iy / arm * (kp * (m / u1 * (c * 0.2 + sn * -0.1) + 0.04) - kd * 0.1), rel=1e-12)


def test_the_uav_autopilot_caps_the_tilt_and_keeps_thrust_non_negative():
    s = (0.0,) * 12
    u = uav_autopilot.inputs(s, quad.attitude_trig(s), np.array([50.0, 0.0, 0.0]), UAV_PARAMS)
    cap = uav_autopilot.MAX_TILT_RAD  # theta_d capped: U3 = I_y / l kp cap (at rest)
    assert u[2] == pytest.approx(8.0e-3 / 0.23 * 100.0 * cap, rel=1e-12)
    u = uav_autopilot.inputs(s, quad.attitude_trig(s), np.array([-50.0, 0.0, 0.0]), UAV_PARAMS)
    assert u[2] == pytest.approx(8.0e-3 / 0.23 * 100.0 * -cap, rel=1e-12)
    u = uav_autopilot.inputs(s, quad.attitude_trig(s), np.array([0.0, 50.0, 0.0]), UAV_PARAMS)
    assert u[1] == pytest.approx(7.5e-3 / 0.23 * 100.0 * -cap, rel=1e-12)  # phi_d = -c v_a2 (psi = 0), capped
    u = uav_autopilot.inputs(s, quad.attitude_trig(s), np.array([0.1, 0.0, -20.0]), UAV_PARAMS)
    assert u[0] == 0.0  # no negative thrust when asked to fall faster than g
    assert u[2] == pytest.approx(8.0e-3 / 0.23 * 100.0 * cap, rel=1e-12)  # U1 = 0: eq. (7) floored, capped, finite
    assert all(math.isfinite(value) for value in u)  # phi_d = scale * 0 stays 0: the scale itself is finite


def rk4(f, x: tuple[float, ...], dt: float) -> list[float]:
    """The classical RK4 step, written out: x + dt/6 (k1 + 2 k2 + 2 k3 + k4)."""
    k1 = f(tuple(x))
    k2 = f(tuple(a + dt / 2 * b for a, b in zip(x, k1, strict=True)))
    k3 = f(tuple(a + dt / 2 * b for a, b in zip(x, k2, strict=True)))
    k4 = f(tuple(a + dt * b for a, b in zip(x, k3, strict=True)))
    return [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)]


def test_the_uav_step_is_one_rk4_step_of_plant_and_autopilot():
    accel, dt = np.array([0.2, -0.1, 0.3]), 0.05
    state = np.array(UAV_STATE)
    uav_autopilot.step(state, dt, accel, UAV_PARAMS)
    expected = rk4(lambda x: uav_autopilot.closed_loop(x, accel, UAV_PARAMS), UAV_STATE, dt)
    assert state == pytest.approx(expected, rel=1e-13, abs=1e-15)
    assert uav_autopilot.report(state) == tuple(state[[0, 2, 4, 1, 3, 5, 6, 8, 10]])


def test_the_ugv_step_is_one_rk4_step_and_reports_the_derivative_there():
    p, velocity, dt = ugv_autopilot.params_row(0.25, 0.1), np.array([0.3, -0.2, 0.0]), 0.05
    state = np.zeros(ugv_autopilot.STATE_SIZE)
    state[:3] = (1.0, 2.0, 0.7)
    ugv_autopilot.step(state, dt, velocity, p)
    expected = rk4(lambda x: ugv_autopilot.closed_loop(x, velocity, p), (1.0, 2.0, 0.7), dt)
    assert state[:3] == pytest.approx(expected, rel=1e-13)
    ugv_autopilot.note_velocity(state, velocity, p)
    d = ugv_autopilot.closed_loop(tuple(state[:3]), velocity, p)
    assert ugv_autopilot.report(state) == (state[0], state[1], 0.0, d[0], d[1], 0.0, 0.0, 0.0, state[2])
    assert abs(d[0] - 0.3) > 1e-3  # x_icr != x0: the reported velocity is the plant's, not the command

"""A run's whole state as arrays (rvzcli.engine.layout): built once from the experiment and the
controller plug-in, then advanced in place by the compiled tick (rvzcli.engine.tick)."""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.config.experiment import Experiment, UavSpec, UgvSpec
from rvzcli.control import safety_filter
from rvzcli.control.avoidance import obstacle_rows
from rvzcli.control.base import COMMON_SIZE, Command, Common, ControllerPlugin, Known, RoleInstance
from rvzcli.control.descent import Memory
from rvzcli.core import frames
from rvzcli.core.shapes.row import moving
from rvzcli.core.world import AvoidanceMethod, Clearance
from rvzcli.engine import messages as msg
from rvzcli.engine import physical
from rvzcli.engine.channel import DOWNLINK, UPLINK, build_channel, capacity, sample_channel
from rvzcli.engine.layout import (
    CONTROLLER_INTS,
    GLOBAL_INTS,
    ROW_COLUMNS,
    TEXT_CAPACITY,
    ControllerInts,
    GlobalInts,
    Globals,
    PairFloats,
    PairInts,
)
from rvzcli.engine.roster import Roster, instances, roster
from rvzcli.engine.world_pointer import WorldRef
from rvzcli.models import quadrotor, skid_steer
from rvzcli.onboard import flight_modes, uav_autopilot, ugv_autopilot
from rvzcli.onboard.state import (
    KIND_UAV,
    KIND_UGV,
    VEHICLE_FLOATS,
    VEHICLE_INTS,
    VehicleFloats,
    VehicleInts,
)

VEHICLE_COMPONENT = mavlink2.MAV_COMP_ID_AUTOPILOT1
CONTROLLER_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
TYPE_MASK = {KIND_UAV: 3135, KIND_UGV: 3527}  # set bits ignore: UAV afx/afy/afz, UGV vx/vy/vz
MAV_TYPE = {KIND_UAV: mavlink2.MAV_TYPE_QUADROTOR, KIND_UGV: mavlink2.MAV_TYPE_GROUND_ROVER}
DESCENT_STARTED_TEXT = "rvz: descent started"  # a controller's STATUSTEXT in the tick its descent starts
METHOD_CODE = {AvoidanceMethod.VIRTUAL_FORCE: safety_filter.VIRTUAL_FORCE, AvoidanceMethod.CBF: safety_filter.CBF,
               AvoidanceMethod.VIRTUAL_FORCE_CBF: safety_filter.VIRTUAL_FORCE_CBF}
PARAM_COLUMNS = max(uav_autopilot.PARAMS_SIZE, ugv_autopilot.PARAMS_SIZE)

World = namedtuple("World", [
    "vf", "vi", "vp", "minc", "obstacles", "allowed", "by_sysid",
    "ci", "heard", "targets", "known", "cparams", "memory", "out",
    "listen_start", "listen_ctrl", "listen_slot",
    "pi", "pf", "g", "gi", "plane", "text",
    "tbuf", "rows", "pkt", "values", "live", "terms", "sep", "sep_who", "vorder", "vpos",
    "hb_h", "hb_t", "lpn_h", "lpn_t", "att_h", "att_t", "gpi_h", "gpi_t", "spt_h", "spt_t", "st_h", "st_t",
    "ch",
])
"""The engine's arrays (layouts in rvzcli.engine.layout). Per vehicle: vf / vi / vp (state and
bookkeeping, parameters), minc (least clearance per obstacle with one pair; with several, to any
obstacle: the obstacle rows' own index by x finds the near ones); obstacles (rvzcli.core.shapes.row);
per controller role instance: ci,
heard / targets (vehicle indices of its `known` / `out` rows), known, cparams, memory, out; who hears
whose LOCAL_POSITION_NED (listen_*: per vehicle, its listeners' controller and row); per pair: pi, pf;
globals g, gi; tbuf (tlog records of the current stretch), rows (timeseries rows of it); scratch
pkt and values (a packet and its values), live and terms (per vehicle, for advance); sep / sep_who (rows
0 .. n - 1 per vehicle: its least separation to any other [m], when [s], this tick's candidate; whom, -,
the candidate's; row n the run's: least, when, candidate; its two vehicles i < j, the candidate's),
vorder / vpos (the vehicles sorted by x, their positions: tick.check_separations); the wire layouts
of the six messages (header, table); ch, the link's delay and loss with its packets in flight
(rvzcli.engine.channel.Channel). The compiled tick allocates nothing: every array is here."""


@dataclass(frozen=True, slots=True)
class Vehicle:
    """A vehicle as the driver and the reports know it."""

    index: int
    kind: int
    system_id: int
    pair: int

    @property
    def name(self) -> str:
        return "uav" if self.kind == KIND_UAV else "ugv"


def build_world(exp: Experiment, plugin: ControllerPlugin | None, *, ticks_per_call: int,
                write_tlog: bool, keep_rows: bool = True) -> tuple[WorldRef, list[Vehicle]]:
    """The arrays of `exp` (compiled code reads them through one pointer: rvzcli.engine.world_pointer);
    `plugin` None: no controller in the process (rvz serve)."""
    r = roster(exp)
    pairs = list(exp.pairs)
    ugvs = exp.ugv_order
    first_pair = {v: (ps[0] if ps else -1) for v, ps in r.carried.items()}
    vehicles = [Vehicle(p, KIND_UAV, u.system_id, p) for p, u in enumerate(exp.uavs)]
    vehicles += [Vehicle(r.uavs + j, KIND_UGV, g.system_id, first_pair[r.uavs + j]) for j, g in enumerate(ugvs)]
    n = len(vehicles)
    vf, vi, vp = np.zeros((n, VEHICLE_FLOATS)), np.zeros((n, VEHICLE_INTS), np.int64), np.zeros((n, PARAM_COLUMNS))
    by_sysid = np.full(256, -1, np.int64)
    for v in vehicles:
        _vehicle_rows(v, exp.uavs[v.index] if v.kind == KIND_UAV else ugvs[v.index - r.uavs], vf[v.index],
                      vi[v.index], vp[v.index])
        by_sysid[v.system_id] = v.index
    made = instances(exp, plugin, r)
    ci, heard, targets, cparams, memory = _controllers(exp, plugin, made, r)
    allowed = np.zeros((n, 256), np.bool_)
    for v, sources in enumerate(_allowed_sources(exp, plugin, made, r)):
        allowed[v, sorted(sources)] = True
    if plugin is None:
        vi[:, VehicleInts.external] = 1
    listen_start, listen_ctrl, listen_slot = _listeners(n, ci, heard)
    pi = np.zeros((len(pairs), len(PairInts)), np.int64)
    pf = np.zeros((len(pairs), len(PairFloats)))
    for p, (u, g) in enumerate(pairs):
        pi[p, PairInts.uav], pi[p, PairInts.ugv] = p, r.ugv_of[p]
        pf[p, PairFloats.rendezvous_x_m], pf[p, PairFloats.rendezvous_y_m] = g.slot_m
        pf[p, PairFloats.slot_x_m], pf[p, PairFloats.slot_y_m] = u.deck_slot_m
        pf[p, PairFloats.landing_time_s] = math.nan
    obstacles = np.ascontiguousarray(obstacle_rows(exp.obstacles))
    g_, gi, plane, text = _globals(exp)
    physical.apply(exp, vp, vi, g_, gi, [*exp.uavs, *ugvs])  # the vehicles' specs in index order
    g_[Globals.largest_radius_m] = max((o.reach_m for o in exp.obstacles), default=0.0)
    gi[GlobalInts.moving_obstacles] = int(moving(obstacles))
    gi[GlobalInts.write_tlog], gi[GlobalInts.keep_rows] = int(write_tlog), int(keep_rows)
    n_ctrl = ci.shape[0]
    per_tick = 4 * n + int(np.sum(2 + ci[:, ControllerInts.n_commands] + ci[:, ControllerInts.descents]))  # at most
    record = 8 + msg.MAX_PACKET
    in_flight = capacity(exp, per_tick) if exp.link.impaired else 0  # a tick may also deliver these
    tbuf = np.zeros(max(1, (ticks_per_call * per_tick + in_flight) * record if write_tlog else 1), np.uint8)
    streams = np.array([DOWNLINK] * n + [UPLINK] * n_ctrl, np.int64)  # a stream per sender
    columns = max(1, len(exp.obstacles)) if len(pairs) == 1 else 1  # several pairs: to any obstacle
    slots = max(1, heard.shape[1], targets.shape[1])
    world = World(
        vf, vi, vp, np.full((n, columns), math.inf), obstacles, allowed, by_sysid,
        ci, heard, targets, np.full((n_ctrl, slots, len(Known)), math.nan), cparams, memory,
        np.zeros((n_ctrl, slots, len(Command))), listen_start, listen_ctrl, listen_slot, pi, pf, g_, gi, plane, text,
        tbuf, np.zeros(((ticks_per_call if keep_rows else 1) * len(pairs), ROW_COLUMNS)),
        np.zeros(msg.MAX_PACKET, np.uint8),
        np.zeros(msg.MAX_VALUES), np.zeros(n, np.bool_), np.zeros((n, 4)), *_separations(n),
        *(a for m in (msg.HEARTBEAT, msg.LOCAL_POSITION_NED, msg.ATTITUDE, msg.GLOBAL_POSITION_INT,
                      msg.SET_POSITION_TARGET_LOCAL_NED, msg.STATUSTEXT) for a in (m.header, m.table)),
        build_channel(exp, streams, per_tick, n, record),
    )
    return WorldRef(world, importable=True), vehicles


def _separations(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Least separations (inf until measured), their times (NaN), whom (-1); the vehicles in index order
    (sorted by x at the first tick) and their positions."""
    sep = np.full((n + 1, 3), math.inf)
    sep[:, 1] = math.nan
    return sep, np.full((n + 1, 4), -1, np.int64), np.arange(n, dtype=np.int64), np.zeros((n, 3))


def _vehicle_rows(v: Vehicle, spec: UavSpec | UgvSpec, vf: np.ndarray, vi: np.ndarray, vp: np.ndarray) -> None:
    s = spec
    if v.kind == KIND_UAV:
        vf[:quadrotor.STATE_SIZE] = quadrotor.initial_state(s.position_m, s.heading_rad)  # type: ignore[attr-defined]
        vp[:uav_autopilot.PARAMS_SIZE] = uav_autopilot.params_row(
            s.mass_kg, s.inertia_kg_m2, s.arm_length_m, s.gravity_m_s2,  # type: ignore[attr-defined]
            (s.attitude_kp_1_s2, s.attitude_kd_1_s, s.yaw_kp_1_s2, s.yaw_kd_1_s),  # type: ignore[attr-defined]
            s.heading_rad)  # type: ignore[attr-defined]
    else:
        vf[:skid_steer.STATE_SIZE] = skid_steer.initial_state(s.position_m, s.heading_rad)  # type: ignore[attr-defined]
        vp[:ugv_autopilot.PARAMS_SIZE] = ugv_autopilot.params_row(s.x_icr_m, s.x0_m)  # type: ignore[attr-defined]
    vf[VehicleFloats.landing_time_s] = vf[VehicleFloats.hold_start_s] = vf[VehicleFloats.first_hold_s] = math.nan
    vf[VehicleFloats.stuck_anchor_s] = math.nan
    vi[VehicleInts.kind], vi[VehicleInts.system_id], vi[VehicleInts.pair] = v.kind, v.system_id, v.pair
    vi[VehicleInts.mav_type], vi[VehicleInts.type_mask] = MAV_TYPE[v.kind], TYPE_MASK[v.kind]
    vi[VehicleInts.clock_ms] = vi[VehicleInts.last_setpoint_ms] = -1
    flight_modes.initial_row(vf, vi, v.kind, flight_modes.AUTOPILOT_NAMES.index(str(s.autopilot or "generic")),
                             mavlink2.MAV_AUTOPILOT_GENERIC)


def _allowed_sources(exp: Experiment, plugin: ControllerPlugin | None, made: list[tuple[RoleInstance, int]],
                     r: Roster) -> list[set[int]]:
    """Whom each vehicle obeys: the in-process role instances that command it, or (no plug-in: an
    external controller) its pairs' joint controller ids, the fleet's (pair 1's) and its own
    consensus controller's."""
    sources: list[set[int]] = [set() for _ in range(r.vehicles)]
    if plugin is not None:
        for instance, sysid in made:
            for v in instance.commanded:
                sources[v].add(sysid)
        return sources
    fleet = exp.controller_ids(0).joint
    for p in range(r.uavs):
        ids = exp.controller_ids(p)
        sources[p].update((ids.joint, ids.uav, fleet))
        sources[r.ugv_of[p]].update((ids.joint, ids.ugv, fleet))
    for j in range(len(exp.ugvs)):
        sources[r.uavs + j].update((exp.ugv_controller_id(j), fleet))
    return sources


def _controllers(exp: Experiment, plugin: ControllerPlugin | None, made: list[tuple[RoleInstance, int]],
                 r: Roster) -> tuple[np.ndarray, ...]:
    count = len(made)
    ci = np.zeros((count, CONTROLLER_INTS), np.int64)
    width = max([1] + [max(len(i.heard), len(i.commanded)) for i, _ in made])
    heard, targets = np.full((count, width), -1, np.int64), np.full((count, width), -1, np.int64)
    own = [_parameters(exp, plugin, i) for i, _ in made]
    cparams = np.zeros((count, COMMON_SIZE + max([0] + [len(x) for x in own])))
    block = plugin.memory_size if plugin is not None else 1
    uavs_of = [[v for v in i.commanded if v < r.uavs] for i, _ in made]
    roles = plugin.roles if plugin is not None else ()
    memory = np.full((count, max([1, block] + [block * len(u) for u in uavs_of])), math.nan)
    for c, (instance, sysid) in enumerate(made):
        role = roles[instance.role]
        ci[c, ControllerInts.role], ci[c, ControllerInts.pair] = instance.role, instance.pair
        ci[c, ControllerInts.system_id], ci[c, ControllerInts.component] = sysid, CONTROLLER_COMPONENT
        ci[c, ControllerInts.n_heard], ci[c, ControllerInts.n_commands] = len(instance.heard), len(instance.commanded)
        ci[c, ControllerInts.descends] = int(role.descends)
        if role.descends and uavs_of[c]:  # the pairs of the UAVs it commands, in order (consecutive)
            ci[c, ControllerInts.first_descent], ci[c, ControllerInts.descents] = uavs_of[c][0], len(uavs_of[c])
            ci[c, ControllerInts.memory_block] = block
        heard[c, :len(instance.heard)] = instance.heard
        targets[c, :len(instance.commanded)] = instance.commanded
        pair = instance.pair if instance.pair >= 0 else None
        ugv = exp.ugv_order[instance.ugv - r.uavs] if instance.ugv >= 0 else exp.pairs[max(pair or 0, 0)][1]
        cparams[c, :COMMON_SIZE] = _common(exp, ugv)
        cparams[c, COMMON_SIZE:COMMON_SIZE + len(own[c])] = own[c]
    if memory.shape[1] > Memory.started_s:
        memory[:, :] = math.nan
    return ci, heard, targets, cparams, memory


def _parameters(exp: Experiment, plugin: ControllerPlugin | None, instance: RoleInstance) -> list[float]:
    if plugin is None:
        return []
    if plugin.fleet_parameters is not None:
        return list(plugin.fleet_parameters(exp, instance))
    return list(plugin.parameters(exp, max(instance.pair, 0)))


def _common(exp: Experiment, ugv: UgvSpec) -> np.ndarray:
    row = np.zeros(COMMON_SIZE)
    a, d = exp.avoidance, exp.descent
    row[Common.fcr], row[Common.safe_distance_m] = a.fcr, a.safe_distance_m
    row[Common.paper_clearance] = float(a.clearance is Clearance.PAPER)
    row[Common.descent_kp], row[Common.descent_kd], row[Common.trigger_distance_m] = d.kp, d.kd, d.trigger_distance_m
    row[Common.landing_altitude_m] = exp.rendezvous.landing_altitude_m
    row[Common.rendezvous_x_m], row[Common.rendezvous_y_m] = ugv.slot_m  # p_r + d_j (one pair: p_r)
    row[Common.avoidance_method] = METHOD_CODE[a.method]
    row[Common.cbf_margin_m], row[Common.cbf_ugv_gain_1_s] = a.cbf_margin_m, a.cbf_ugv_gain_1_s
    row[Common.cbf_uav_alpha_1_s], row[Common.cbf_uav_alpha_2_s] = a.cbf_uav_gains_1_s
    row[Common.cbf_brake_1_s] = a.cbf_brake_1_s
    row[Common.vehicle_radius_m] = a.vehicle_radius_m
    row[Common.vehicle_safe_distance_m] = a.vehicle_safe_distance_m
    return row


def _listeners(n: int, ci: np.ndarray, heard: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per vehicle, the (controller, row) pairs that hear it, as compressed rows."""
    lists: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    for c in range(ci.shape[0]):
        for slot in range(ci[c, ControllerInts.n_heard]):
            lists[heard[c, slot]].append((c, slot))
    start = np.zeros(n + 1, np.int64)
    start[1:] = np.cumsum([len(x) for x in lists])
    flat = [pair for x in lists for pair in x]
    return (start, np.array([c for c, _ in flat], np.int64).reshape(-1),
            np.array([s for _, s in flat], np.int64).reshape(-1))


def _globals(exp: Experiment) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    g, gi = np.zeros(len(Globals)), np.zeros(GLOBAL_INTS, np.int64)
    rv = exp.rendezvous
    g[Globals.step_s], g[Globals.tick_s] = exp.sim.step_s, exp.substeps_per_tick * exp.sim.step_s
    g[Globals.landing_altitude_m] = rv.landing_altitude_m
    g[Globals.landing_altitude_tolerance_m] = rv.landing_altitude_tolerance_m
    g[Globals.landing_position_tolerance_m] = rv.landing_position_tolerance_m
    g[Globals.divergence_distance_m] = exp.sim.divergence_distance_m
    g[Globals.lost_link_timeout_s], g[Globals.lost_link_brake_1_s] = exp.link.lost_link_timeout_s, \
        exp.link.lost_link_brake_1_s
    g[Globals.home_altitude_m], g[Globals.two] = exp.home.altitude_m, 2.0
    g[Globals.stuck_after_s], g[Globals.stuck_radius_m] = exp.sim.stuck_after_s, exp.sim.stuck_radius_m
    g[Globals.stuck_goal_distance_m] = exp.sim.stuck_goal_distance_m
    g[Globals.vehicle_radius_m] = exp.avoidance.vehicle_radius_m
    gi[GlobalInts.substeps] = exp.substeps_per_tick
    gi[GlobalInts.heartbeat_every] = max(1, round(exp.link.rate_hz / exp.link.heartbeat_hz))
    gi[GlobalInts.epoch_us] = exp.sim.epoch_unix_s * 1_000_000
    gi[GlobalInts.has_home] = 1
    gi[GlobalInts.vehicle_component], gi[GlobalInts.controller_component] = VEHICLE_COMPONENT, CONTROLLER_COMPONENT
    gi[GlobalInts.controller_mav_type] = mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    gi[GlobalInts.vehicle_autopilot] = mavlink2.MAV_AUTOPILOT_GENERIC
    gi[GlobalInts.controller_autopilot] = mavlink2.MAV_AUTOPILOT_INVALID
    gi[GlobalInts.vehicle_base_mode] = mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    gi[GlobalInts.state_active] = mavlink2.MAV_STATE_ACTIVE
    gi[GlobalInts.mavlink_version] = 3  # pymavlink's heartbeat_encode default
    gi[GlobalInts.frame] = mavlink2.MAV_FRAME_LOCAL_NED
    gi[GlobalInts.severity] = mavlink2.MAV_SEVERITY_NOTICE
    text = np.zeros(TEXT_CAPACITY, np.uint8)
    encoded = DESCENT_STARTED_TEXT.encode()
    text[:len(encoded)] = np.frombuffer(encoded, np.uint8)
    gi[GlobalInts.text_length] = len(encoded)
    return g, gi, frames.tangent_plane(exp.home), text



def sample_world() -> World:
    """A world of empty arrays with the engine's dtypes and shapes' ranks: its numba type is the one
    every run's world has, so the compiled entry points are typed (and cached) once."""
    f1, f2, f3 = np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0, 0))
    i1, i2 = np.zeros(0, np.int64), np.zeros((0, 0), np.int64)
    u1 = np.zeros(0, np.uint8)
    return World(f2, i2, f2, f2, f2, np.zeros((0, 0), np.bool_), i1, i2, i2, i2, f3, f2, f2, f3, i1, i1, i1,
                 i2, f2, f1, i1, f1, u1, u1, f2, u1, f1, np.zeros(0, np.bool_), f2, f2, i2, i1, f2, *([i1, i2] * 6),
                 sample_channel())

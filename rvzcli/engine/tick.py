"""One link tick, compiled: the rules of a run, each written once.

Per tick k (t = k * tick_s): every vehicle reports (HEARTBEAT when due, LOCAL_POSITION_NED, ATTITUDE,
GLOBAL_POSITION_INT) -> each packet is logged and decoded once for those who hear it -> every
controller updates from what it received and sends its setpoints (and HEARTBEAT, and the descent's
STATUSTEXT) -> each vehicle checks a setpoint addressed to it (source, frame, type_mask, values,
time order) and obeys it or counts why not -> the lost-link hold -> the timeseries row -> the
plants advance by step_s until the next tick, with the metrics and the termination checks at every
step. `run_ticks` does all of it for compiled controllers; the Python driver calls the same phases
one at a time when a peer is live or a controller is plain Python.

The phases are compiled without numba's reference counting (`_nrt=False`): they allocate nothing
(every array lives in the world) and only borrow the arrays their caller holds, and counting each
access to a world's array cost more than the physics (0.35 s against 0.08 s per scenario-1 run).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.control.base import UPDATE_TYPE, Command, Known
from rvzcli.control.descent import Memory
from rvzcli.core.frames_compiled import enu_to_geodetic_deg, heading_enu_to_ned
from rvzcli.core.numerics import hypot2, norm3, norm3_lower, round_half_even
from rvzcli.core.shapes import surface
from rvzcli.core.shapes.row import SPHERE, ObstacleColumns, first_at_or_after, place
from rvzcli.engine import channel, deadlock
from rvzcli.engine.channel import Counters
from rvzcli.engine.layout import (
    COLLISION,
    DIVERGED,
    GUST_FILTER,
    GUST_STATE,
    LANDED,
    RUNNING,
    SENSORS,
    STUCK,
    ControllerInts,
    GlobalInts,
    Globals,
    PairFloats,
    PairInts,
)
from rvzcli.engine.messages import Att, Gpi, Hb, Lpn, Spt, Text
from rvzcli.engine.world import sample_world
from rvzcli.engine.world_pointer import WorldPointer
from rvzcli.link import wire
from rvzcli.models import wind
from rvzcli.models.dryden import FILTER_SIZE, GUST_STATES
from rvzcli.onboard import failsafe, flight_modes, sensors, setpoint_checks, uav_autopilot, ugv_autopilot
from rvzcli.onboard.state import KIND_UAV, REFUSED_FIRST, SENSORS_SIZE, VehicleFloats, VehicleInts

DEG_E7, MM, CM_S, CDEG = 1e7, 1000.0, 100.0, 100.0
SP = VehicleFloats.setpoint_x
FB = VehicleFloats.feedback_x
OA = VehicleFloats.avoidance_x


# ------------------------------------------------------------------------------------- the link

@njit(cache=True, _nrt=False)
def next_seq(seqs: np.ndarray, col: int) -> int:
    """The sender's sequence number for its next packet, which then advances mod 256."""
    seq = seqs[col]
    seqs[col] = (seq + 1) % 256
    return seq


@njit(cache=True, _nrt=False)
def log_packet(w, n: int, stamp: int) -> None:  # type: ignore[no-untyped-def]
    """Count the packet in w.pkt[:n] and append its tlog record (8-byte big-endian stamp, packet)."""
    gi, tbuf, pkt = w.gi, w.tbuf, w.pkt  # each access of a world's array costs a reference count: once
    gi[GlobalInts.packets] += 1
    if gi[GlobalInts.write_tlog] == 0:
        return
    o = gi[GlobalInts.tlog_bytes]
    for i in range(8):
        tbuf[o + i] = (stamp >> (56 - 8 * i)) & 0xFF
    for i in range(n):
        tbuf[o + 8 + i] = pkt[i]
    gi[GlobalInts.tlog_bytes] = o + 8 + n
    gi[GlobalInts.tlog_records] += 1


@njit(cache=True, _nrt=False)
def send(w, header: np.ndarray, table: np.ndarray, sysid: int, compid: int, seq: int, stamp: int,  # type: ignore[no-untyped-def]
         stream: int, step: int) -> int:
    """Encode w.values as a packet into w.pkt and log it; its length, or 0 if a value cannot be put on
    the wire (the run then ends: diverged). Over an impaired link (rvzcli.engine.channel) the packet of
    `stream` sent at plant step `step` may be lost (0) or wait in flight: -(its pool slot + 1); it is
    logged when it is delivered (`deliver_due`)."""
    n = wire.encode(header, table, w.values, sysid, compid, seq, w.pkt)
    if n < 0:
        w.gi[GlobalInts.unrepresentable] = 1
        return 0
    if w.ch.c[Counters.active] != 0:
        slot = channel.route(w.ch, w.pkt, n, stream, step)
        if slot != channel.NOW:
            return -(slot + 1) if slot >= 0 else 0
    log_packet(w, n, stamp)
    return n


@njit(cache=True, _nrt=False)
def tlog_stamp(w, t: float) -> int:  # type: ignore[no-untyped-def]
    """The tlog timestamp of simulated time t [us since the epoch, the low two bits (link id) 0]."""
    return (w.gi[GlobalInts.epoch_us] + round_half_even(t * 1e6)) & ~3


@njit(cache=True, _nrt=False)
def time_boot_ms(t: float) -> int:
    return round_half_even(t * 1000.0) & 0xFFFFFFFF


@njit(cache=True, _nrt=False)
def heartbeat(w, mav_type: int, autopilot: int, base_mode: int, custom_mode: int, status: int) -> None:  # type: ignore[no-untyped-def]
    v = w.values
    v[Hb.type], v[Hb.autopilot], v[Hb.base_mode], v[Hb.custom_mode] = mav_type, autopilot, base_mode, custom_mode
    v[Hb.system_status], v[Hb.mavlink_version] = status, w.gi[GlobalInts.mavlink_version]


# ------------------------------------------------------------------------------- the vehicles

@njit(cache=True, _nrt=False)
def vehicle_report(w, v: int, t: float, beat: bool, stamp: int, step: int) -> None:  # type: ignore[no-untyped-def]
    """Vehicle v's telemetry of the tick (sent at plant step `step`), in NED (N = y, E = x, D = -z):
    logged, and its LOCAL_POSITION_NED delivered to whoever hears it (its stream is v)."""
    vi, vf = w.vi[v], w.vf[v]
    sysid, comp = vi[VehicleInts.system_id], w.gi[GlobalInts.vehicle_component]
    ms = time_boot_ms(t)
    vi[VehicleInts.clock_ms] = ms
    if vi[VehicleInts.kind] == KIND_UAV:
        px, py, pz, vx, vy, vz, roll, pitch, yaw = uav_autopilot.report(vf)
    else:
        px, py, pz, vx, vy, vz, roll, pitch, yaw = ugv_autopilot.report(vf)
    if w.gi[GlobalInts.has_sensors] != 0:  # [sensors]: what it reports is its estimate, truth + bias + noise
        px, py, pz, vx, vy, vz = sensors.measure(vf, vi, w.g[SENSORS:SENSORS + SENSORS_SIZE], ms, px, py, pz,
                                                 vx, vy, vz)
    seqs = w.vi[v]
    if beat:  # (rvzcli.onboard.flight_modes: a generic vehicle's is the one it always was)
        autopilot, base, custom, status = flight_modes.heartbeat_fields(
            vi, w.gi[GlobalInts.vehicle_base_mode], w.gi[GlobalInts.state_active])
        heartbeat(w, vi[VehicleInts.mav_type], autopilot, base, custom, status)
        send(w, w.hb_h, w.hb_t, sysid, comp, next_seq(seqs, VehicleInts.seq), stamp, v, step)
    a = w.values
    a[Lpn.time_boot_ms], a[Lpn.x], a[Lpn.y], a[Lpn.z], a[Lpn.vx], a[Lpn.vy], a[Lpn.vz] = \
        ms, py, px, -pz, vy, vx, -vz
    n = send(w, w.lpn_h, w.lpn_t, sysid, comp, next_seq(seqs, VehicleInts.seq), stamp, v, step)
    if n > 0:
        deliver_local_position(w, n)
    yaw_ned = heading_enu_to_ned(yaw)
    a[Att.time_boot_ms], a[Att.roll], a[Att.pitch], a[Att.yaw] = ms, roll, -pitch, yaw_ned
    a[Att.rollspeed] = a[Att.pitchspeed] = a[Att.yawspeed] = 0.0
    send(w, w.att_h, w.att_t, sysid, comp, next_seq(seqs, VehicleInts.seq), stamp, v, step)  # read by nobody
    if w.gi[GlobalInts.has_home] != 0:
        global_position(w, ms, px, py, pz, vx, vy, vz, yaw_ned)
        send(w, w.gpi_h, w.gpi_t, sysid, comp, next_seq(seqs, VehicleInts.seq), stamp, v, step)


@njit(cache=True, _nrt=False)
def int16_clamped(value: float) -> int:
    return max(-32768, min(32767, round_half_even(value)))


@njit(cache=True, _nrt=False)
def global_position(w, ms: int, px: float, py: float, pz: float, vx: float, vy: float, vz: float,  # type: ignore[no-untyped-def]
                    yaw_ned: float) -> None:
    """GLOBAL_POSITION_INT's values: WGS-84 from the home, velocities NED [cm/s], heading [cdeg]."""
    lat, lon, alt = enu_to_geodetic_deg(px, py, pz, w.plane, w.g[Globals.two])
    a = w.values
    a[Gpi.time_boot_ms] = ms
    a[Gpi.lat], a[Gpi.lon] = round_half_even(lat * DEG_E7), round_half_even(lon * DEG_E7)
    a[Gpi.alt] = round_half_even(alt * MM)
    a[Gpi.relative_alt] = round_half_even((alt - w.g[Globals.home_altitude_m]) * MM)
    a[Gpi.vx], a[Gpi.vy], a[Gpi.vz] = int16_clamped(vy * CM_S), int16_clamped(vx * CM_S), int16_clamped(-vz * CM_S)
    hdg = round_half_even(yaw_ned * (180.0 / math.pi) * CDEG) % 36000
    a[Gpi.hdg] = hdg + 36000 if hdg < 0 else hdg


@njit(cache=True, _nrt=False)
def deliver_local_position(w, n: int) -> None:  # type: ignore[no-untyped-def]
    """Decode the LOCAL_POSITION_NED in w.pkt once (CRC checked) and keep it, in the paper frame, in
    the `known` row of every controller that hears its sender."""
    a, pkt = w.values, w.pkt
    if wire.decode(w.lpn_h, w.lpn_t, pkt, n, a) < 0:
        w.gi[GlobalInts.decode_errors] += 1
        return
    v = w.by_sysid[int(pkt[5])]
    if v < 0:
        return
    known, start, ctrl, slot = w.known, w.listen_start, w.listen_ctrl, w.listen_slot
    for k in range(start[v], start[v + 1]):
        row = known[ctrl[k], slot[k]]
        row[Known.time_s] = a[Lpn.time_boot_ms] / 1000.0
        row[Known.x_m], row[Known.y_m], row[Known.z_m] = a[Lpn.y], a[Lpn.x], -a[Lpn.z]
        row[Known.vx_m_s], row[Known.vy_m_s], row[Known.vz_m_s] = a[Lpn.vy], a[Lpn.vx], -a[Lpn.vz]


@njit(cache=True, _nrt=False)
def deliver_setpoint(w, n: int, signature_verdict: int) -> int:  # type: ignore[no-untyped-def]
    """Decode the SET_POSITION_TARGET_LOCAL_NED in w.pkt once; the vehicle it is addressed to checks
    it (rvzcli.onboard.setpoint_checks) and obeys it or counts why not. Returns the vehicle's index
    if it obeyed, -1 otherwise."""
    if wire.decode(w.spt_h, w.spt_t, w.pkt, n, w.values) < 0:
        w.gi[GlobalInts.decode_errors] += 1
        return -1
    a = w.values
    v = w.by_sysid[int(a[Spt.target_system])]
    if v < 0:
        w.gi[GlobalInts.unknown_target] += 1
        return -1
    vi, vf = w.vi[v], w.vf[v]
    if vi[VehicleInts.kind] == KIND_UAV:
        north, east, down = a[Spt.afx], a[Spt.afy], a[Spt.afz]
    else:
        north, east, down = a[Spt.vx], a[Spt.vy], a[Spt.vz]
    stamp_ms = int(a[Spt.time_boot_ms])
    mask, clock_ms, last_ms = int(a[Spt.type_mask]), vi[VehicleInts.clock_ms], vi[VehicleInts.last_setpoint_ms]
    generic = vi[VehicleInts.autopilot] == flight_modes.GENERIC
    if not generic:  # PX4 and ArduPilot take yaw and yaw rate (not followed) and ignore time_boot_ms
        mask, clock_ms, last_ms = mask | flight_modes.YAW_BITS, -1, -1
    reason = setpoint_checks.refusal(
        signature_verdict, w.allowed[v, int(w.pkt[5])], int(a[Spt.coordinate_frame]), w.gi[GlobalInts.frame],
        mask, vi[VehicleInts.type_mask], north, east, down, stamp_ms, clock_ms, last_ms)
    if reason != setpoint_checks.OBEY:
        vi[REFUSED_FIRST + reason - 1] += 1
        return -1
    vf[SP], vf[SP + 1], vf[SP + 2] = east, north, -down
    vi[VehicleInts.accepted] += 1
    vi[VehicleInts.has_setpoint] = 1
    if generic and vi[VehicleInts.clock_ms] >= 0 and stamp_ms < vi[VehicleInts.clock_ms]:
        vi[VehicleInts.late] += 1
    if not generic:  # taken: followed only while armed in OFFBOARD / GUIDED (the hold overrides it)
        flight_modes.note_setpoint(vf, vi, vi[VehicleInts.clock_ms] / 1000.0)
    vi[VehicleInts.last_setpoint_ms] = stamp_ms
    return v


@njit(cache=True, _nrt=False)
def link_step(w, step: int, t: float, dt: float) -> None:  # type: ignore[no-untyped-def]
    """An impaired link after plant step `step` (ending at t, dt long): the age of the setpoint each
    vehicle held over the step, then every packet due by now is delivered."""
    vi, ch, live = w.vi, w.ch, w.live
    for v in range(vi.shape[0]):
        last = vi[v, VehicleInts.last_setpoint_ms]
        if live[v] and last >= 0:
            channel.note_age(ch, v, t - 0.5 * dt - last / 1000.0, t - last / 1000.0, dt)
    deliver_due(w, step)


@njit(cache=True, _nrt=False)
def deliver_due(w, step: int) -> None:  # type: ignore[no-untyped-def]
    """The packets in flight due by plant step `step`, in order of arrival: each is logged at its
    arrival and read as it would have been at once (telemetry into the listeners' `known`, a setpoint
    checked and obeyed by its vehicle, which then holds the command's parts for the metrics)."""
    ch, pkt, dt = w.ch, w.pkt, w.g[Globals.step_s]
    while True:
        due = channel.due_step(ch)
        if due < 0 or due > step:
            return
        slot = channel.pop(ch)
        row, data = ch.slots[slot], ch.bytes[slot]
        n, target = row[channel.Slot.length], row[channel.Slot.target]
        for i in range(n):
            pkt[i] = data[i]
        channel.delivered(ch, row[channel.Slot.stream], row[channel.Slot.number])
        log_packet(w, n, tlog_stamp(w, due * dt))
        message = wire.message_id(pkt, n)
        if message == w.lpn_h[0]:
            deliver_local_position(w, n)
        elif message == w.spt_h[0]:
            deliver_setpoint(w, n, 0)
            if target >= 0:
                hold_parts(w, target, ch.parts[slot])
                terms = w.terms[target]
                terms[0], terms[1], terms[2], terms[3] = effort_terms(w.vf[target], w.vi[target])
        channel.release(ch, slot)


@njit(cache=True, _nrt=False)
def hold_parts(w, v: int, parts: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """Vehicle v now holds the command whose parts (`Command`: own term, virtual force) are `parts`."""
    vf = w.vf[v]
    for i in range(3):
        vf[FB + i], vf[OA + i] = parts[Command.feedback_x + i], parts[Command.avoidance_x + i]
    w.vi[v, VehicleInts.commanded] = 1


# ---------------------------------------------------------------------------- the controllers

@njit(cache=True, _nrt=False)
def controller_send(w, c: int, t: float, beat: bool, stamp: int, count: int, step: int) -> None:  # type: ignore[no-untyped-def]
    """Controller c's packets of the tick: HEARTBEAT (when due), a setpoint per command in w.out[c]
    (its own term plus the virtual force, in NED), the descent's STATUSTEXT once; each setpoint is
    delivered to its vehicle, and the vehicle keeps the command's parts for the metrics (over an
    impaired link, when it arrives: the parts travel with it). Its stream is vehicles + c."""
    stream = w.vi.shape[0] + c
    ci = w.ci[c]
    sysid, comp = ci[ControllerInts.system_id], ci[ControllerInts.component]
    if beat:
        heartbeat(w, w.gi[GlobalInts.controller_mav_type], w.gi[GlobalInts.controller_autopilot], 0, 0,
                  w.gi[GlobalInts.state_active])
        send(w, w.hb_h, w.hb_t, sysid, comp, next_seq(ci, ControllerInts.seq), stamp, stream, step)
    ms = time_boot_ms(t)
    targets, outs = w.targets[c], w.out[c]
    for j in range(count):
        v = targets[j]
        out = outs[j]
        east = out[Command.feedback_x] + out[Command.avoidance_x]
        north = out[Command.feedback_y] + out[Command.avoidance_y]
        up = out[Command.feedback_z] + out[Command.avoidance_z]
        setpoint_values(w, ms, v, north, east, -up)
        n = send(w, w.spt_h, w.spt_t, sysid, comp, next_seq(ci, ControllerInts.seq), stamp, stream, step)
        if n > 0:
            deliver_setpoint(w, n, 0)
            if w.ch.c[Counters.active] != 0:
                hold_parts(w, v, out)
        elif n < 0:
            channel.travel_with(w.ch, -n - 1, v, out)
    first, block = ci[ControllerInts.first_descent], ci[ControllerInts.memory_block]
    for k in range(ci[ControllerInts.descents]):  # each UAV it lands: the STATUSTEXT once, as its descent starts
        p = first + k
        if w.pi[p, PairInts.announced] == 0 and not math.isnan(w.memory[c, k * block + Memory.started_s]):
            w.pi[p, PairInts.announced] = 1
            ci[ControllerInts.announced] += 1
            a = w.values
            a[Text.severity] = w.gi[GlobalInts.severity]
            for i in range(50):
                a[Text.text + i] = w.text[i] if i < w.gi[GlobalInts.text_length] else 0
            a[Text.id] = a[Text.chunk_seq] = 0
            seq = next_seq(ci, ControllerInts.seq)
            send(w, w.st_h, w.st_t, sysid, comp, seq, stamp, stream, step)  # read by nobody
    if w.ch.c[Counters.active] != 0:
        return  # the parts reach the vehicle with its setpoint (channel.travel_with, deliver_due)
    vis = w.vi
    for j in range(count):
        hold_parts(w, targets[j], outs[j])
        did = outs[j, Command.filter]
        if did != 0.0:
            vis[targets[j], VehicleInts.filtered if did == 1.0 else VehicleInts.filter_infeasible] += 1


@njit(cache=True, _nrt=False)
def setpoint_values(w, ms: int, v: int, north: float, east: float, down: float) -> None:  # type: ignore[no-untyped-def]
    """SET_POSITION_TARGET_LOCAL_NED for vehicle v: an acceleration to a UAV, a velocity to a UGV."""
    a, vi, gi = w.values, w.vi[v], w.gi
    for i in range(w.spt_h[3]):
        a[i] = 0.0
    a[Spt.time_boot_ms], a[Spt.target_system] = ms, vi[VehicleInts.system_id]
    a[Spt.target_component], a[Spt.coordinate_frame] = gi[GlobalInts.vehicle_component], gi[GlobalInts.frame]
    a[Spt.type_mask] = vi[VehicleInts.type_mask]
    if vi[VehicleInts.kind] == KIND_UAV:
        a[Spt.afx], a[Spt.afy], a[Spt.afz] = north, east, down
    else:
        a[Spt.vx], a[Spt.vy], a[Spt.vz] = north, east, down


# ------------------------------------------------------------------------------- the tick

@njit(cache=True, _nrt=False)
def room_for_tick(w) -> bool:  # type: ignore[no-untyped-def]
    """Whether the rows buffer and (when logging) the tlog buffer can hold one more tick; the tlog
    buffer holds a call's ticks at the most a tick can write (rvzcli.engine.world)."""
    gi, pairs, c = w.gi, w.pi.shape[0], w.ch.c
    per_tick = w.tbuf.shape[0] // max(1, w.rows.shape[0] // max(1, pairs))
    if c[Counters.active] != 0:  # the tick's own packets and every packet in flight
        per_tick = c[Counters.tick_bytes] + c[Counters.queued] * (8 + w.ch.bytes.shape[1])
    return gi[GlobalInts.rows] + pairs <= w.rows.shape[0] and \
        (gi[GlobalInts.write_tlog] == 0 or gi[GlobalInts.tlog_bytes] + per_tick <= w.tbuf.shape[0])


@njit(cache=True, _nrt=False)
def tick_time(w, k: int) -> float:  # type: ignore[no-untyped-def]
    return k * w.g[Globals.tick_s]


@njit(cache=True, _nrt=False)
def begin_tick(w, k: int) -> None:  # type: ignore[no-untyped-def]
    """Every vehicle's telemetry of tick k."""
    t = tick_time(w, k)
    beat = k % w.gi[GlobalInts.heartbeat_every] == 0
    stamp = tlog_stamp(w, t)
    step = k * w.gi[GlobalInts.substeps]
    for v in range(w.vi.shape[0]):
        vehicle_report(w, v, t, beat, stamp, step)


@njit(cache=True, _nrt=False)
def send_commands(w, c: int, k: int, count: int) -> None:  # type: ignore[no-untyped-def]
    """Controller c's turn once its update has written `count` commands into w.out[c]."""
    t = tick_time(w, k)
    controller_send(w, c, t, k % w.gi[GlobalInts.heartbeat_every] == 0, tlog_stamp(w, t), count,
                    k * w.gi[GlobalInts.substeps])


@njit(cache=True, _nrt=False)
def inject(w, n: int, signature_verdict: int, k: int) -> int:  # type: ignore[no-untyped-def]
    """A packet from beyond the process, in w.pkt[:n]: logged at tick k's time and, if it is a
    setpoint, checked and obeyed like any other. Returns the obeying vehicle's index or -1."""
    log_packet(w, n, tlog_stamp(w, tick_time(w, k)))
    if wire.message_id(w.pkt, n) != w.spt_h[0]:
        return -1
    return deliver_setpoint(w, n, signature_verdict)


@njit(cache=True, _nrt=False)
def end_tick(w, k: int) -> int:  # type: ignore[no-untyped-def]
    """The lost-link hold, tick k's timeseries rows, then the plants until the next tick. Returns the
    termination code (RUNNING while the run goes on)."""
    t = tick_time(w, k)
    if w.gi[GlobalInts.unrepresentable] != 0:  # a packet of this tick could not be put on the wire
        return finish(w, DIVERGED, -1, -1, t)
    for v in range(w.vi.shape[0]):
        failsafe.update(w.vf[v], w.vi[v], t, w.g[Globals.lost_link_timeout_s], w.g[Globals.lost_link_brake_1_s])
    if w.gi[GlobalInts.keep_rows] != 0:
        record_rows(w, t)
    return advance(w, k)


@njit(cache=True, _nrt=False)
def finish(w, code: int, who: int, obstacle: int, t: float, other: int = -1) -> int:  # type: ignore[no-untyped-def]
    w.gi[GlobalInts.termination], w.gi[GlobalInts.who], w.gi[GlobalInts.obstacle] = code, who, obstacle
    w.gi[GlobalInts.other] = other
    w.g[Globals.end_s] = t
    return code


@njit(cache=True, _nrt=False)
def check_separations(w, t: float) -> int:  # type: ignore[no-untyped-def]
    """Each vehicle's least separation |p_i - p_j| to any other (3-D, true states; a UGV at z = 0),
    with whom and when, and the run's least (the two vehicles, when) into w.sep / w.sep_who (layout in
    rvzcli.engine.world); a UAV and the UGV it lands on are not measured. COLLISION when two bodies
    touch (closer than 2 [avoidance] vehicle_radius_m), the first such two in index order.

    A sweep over the vehicles sorted by x (w.vorder, kept sorted by insertion: they move little per
    tick): vehicle i only looks at those within max(its least so far, touch) in x, since a pair farther
    apart in x can set neither's least (nor the run's, which is no larger) and cannot touch. The
    tick's results are applied after the sweep, so they do not depend on its order: per vehicle the
    nearest (the lowest partner on a tie), for the run the least of (distance, i, j); the run's least
    and when are then exactly those of every pair's least kept and the closest pair taken first."""
    sep, who, pos, order = w.sep, w.sep_who, w.vpos, w.vorder
    touch = 2.0 * w.g[Globals.vehicle_radius_m]
    n = w.vi.shape[0]
    if n == 2 and w.pi.shape[0] == 1:
        return RUNNING  # one pair: nothing to measure
    sort_by_x(w, n)
    collided = False
    for a in range(n):
        i = order[a]
        bound = max(sep[i, 0], touch)
        for b in range(a + 1, n):  # ahead in x
            j = order[b]
            if pos[j, 0] - pos[i, 0] > bound:
                break
            collided |= measure_pair(w, i, j, touch)
        for b in range(a - 1, -1, -1):  # behind: the pairs i needs that j (nearer its own least) skipped
            j = order[b]
            dx = pos[i, 0] - pos[j, 0]
            if dx > bound:
                break
            if dx > max(sep[j, 0], touch):
                collided |= measure_pair(w, i, j, touch)
    if collided:
        return first_touch(w, t, touch)
    for v in range(n + 1):
        d, other = sep[v, 2], who[v, 2]
        if d < sep[v, 0] or (v == n and d == sep[v, 0] and before(other, who[v, 3], who[v, 0], who[v, 1])):
            sep[v, 0], sep[v, 1], who[v, 0], who[v, 1] = d, t, other, who[v, 3]
        sep[v, 2], who[v, 2], who[v, 3] = math.inf, -1, -1
    return RUNNING


@njit(cache=True, _nrt=False)
def sort_by_x(w, n: int) -> None:  # type: ignore[no-untyped-def]
    """The vehicles' positions into w.vpos and w.vorder re-sorted by x (insertion: nearly sorted)."""
    pos, order, vf, vi = w.vpos, w.vorder, w.vf, w.vi
    for v in range(n):
        pos[v, 0], pos[v, 1], pos[v, 2] = position(vf, vi, v)
    for a in range(1, n):
        v = order[a]
        x = pos[v, 0]
        b = a - 1
        while b >= 0 and pos[order[b], 0] > x:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = v


@njit(cache=True, _nrt=False)
def not_measured(w, i: int, j: int) -> bool:  # type: ignore[no-untyped-def]
    """A UAV and the UGV it lands on (UAV v is pair v's)."""
    uavs = w.pi.shape[0]
    return (i < uavs and w.pi[i, PairInts.ugv] == j) or (j < uavs and w.pi[j, PairInts.ugv] == i)


@njit(cache=True, _nrt=False)
def measure_pair(w, i: int, j: int, touch: float) -> bool:  # type: ignore[no-untyped-def]
    """Vehicles i and j at this tick: their distance offered to each one's and to the run's candidate
    (w.sep[:, 2], w.sep_who[:, 2:]); whether their bodies touch."""
    if not_measured(w, i, j):
        return False
    sep, who, pos = w.sep, w.sep_who, w.vpos
    dx, dy, dz = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], pos[i, 2] - pos[j, 2]
    if norm3_lower(dx, dy, dz) > max(sep[i, 0], sep[j, 0], touch):
        return False  # (the exact norm only when it can matter)
    d = norm3(dx, dy, dz)
    for v, other in ((i, j), (j, i)):
        if d < sep[v, 2] or (d == sep[v, 2] and other < who[v, 2]):
            sep[v, 2], who[v, 2] = d, other
    lo, hi, n = min(i, j), max(i, j), w.vi.shape[0]
    if d < sep[n, 2] or (d == sep[n, 2] and before(lo, hi, who[n, 2], who[n, 3])):
        sep[n, 2], who[n, 2], who[n, 3] = d, lo, hi
    return d < touch


@njit(cache=True, _nrt=False)
def before(i: int, j: int, k: int, m: int) -> bool:
    """Pair (i, j) comes before pair (k, m) in index order."""
    return i < k or (i == k and j < m)


@njit(cache=True, _nrt=False)
def first_touch(w, t: float, touch: float) -> int:  # type: ignore[no-untyped-def]
    """The tick in which bodies touch, measured pair by pair in index order up to the first two that
    touch (the tick's later pairs are not counted: the run ends there)."""
    sep, who, pos = w.sep, w.sep_who, w.vpos
    n = w.vi.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            if not_measured(w, i, j):
                continue
            d = norm3(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], pos[i, 2] - pos[j, 2])
            for v, other in ((i, j), (j, i)):
                if d < sep[v, 0]:
                    sep[v, 0], sep[v, 1], who[v, 0] = d, t, other
            if d < sep[n, 0] or (d == sep[n, 0] and before(i, j, who[n, 0], who[n, 1])):
                sep[n, 0], sep[n, 1], who[n, 0], who[n, 1] = d, t, i, j
            if d < touch:
                return finish(w, COLLISION, i, -1, t, j)
    return RUNNING


@njit(cache=True, _nrt=False)
def command_parts(vf: np.ndarray, vi: np.ndarray) -> tuple:
    """The command a vehicle (its rows of w.vf, w.vi) holds, as (own term x, y, z, virtual force x,
    y, z): an in-process controller's parts; for an external controller's setpoint the split is
    unknown (NaN, the total in the setpoint); zero before the first."""
    if vi[VehicleInts.external] != 0:
        if vi[VehicleInts.has_setpoint] == 0 and vi[VehicleInts.holding] == 0:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        return (math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
    if vi[VehicleInts.holding] != 0:  # the lost-link hold: no controller's command is applied
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return (vf[FB], vf[FB + 1], vf[FB + 2], vf[OA], vf[OA + 1], vf[OA + 2])


@njit(cache=True, _nrt=False)
def record_rows(w, t: float) -> None:  # type: ignore[no-untyped-def]
    """One timeseries row per pair (rvzcli.engine.results.TIMESERIES_COLUMNS)."""
    pi, pf, vfs, rows, gi = w.pi, w.pf, w.vf, w.rows, w.gi
    for p in range(pi.shape[0]):
        a, g = pi[p, PairInts.uav], pi[p, PairInts.ugv]
        ua, ug = vfs[a], vfs[g]
        row = rows[gi[GlobalInts.rows]]
        gi[GlobalInts.rows] += 1
        ax, ay, az, gx, gy = ua[0], ua[2], ua[4], ug[0], ug[1]
        row[0], row[1], row[2], row[3], row[4], row[5], row[6] = t, ax, ay, az, gx, gy, ug[2]
        row[7], row[8] = ax - (gx + pf[p, PairFloats.slot_x_m]), ay - (gy + pf[p, PairFloats.slot_y_m])
        row[9], row[10] = pf[p, PairFloats.rendezvous_x_m] - gx, pf[p, PairFloats.rendezvous_y_m] - gy
        gu0, gu1, _, go0, go1, _ = command_parts(ug, w.vi[g])
        au0, au1, au2, ao0, ao1, ao2 = command_parts(ua, w.vi[a])
        row[11], row[12], row[13], row[14] = gu0, gu1, go0, go1
        row[15], row[16], row[17], row[18], row[19], row[20] = au0, au1, au2, ao0, ao1, ao2
        record_physical(row, ua, ug, w.vp[a])


@njit(cache=True, _nrt=False)
def record_physical(row: np.ndarray, ua: np.ndarray, ug: np.ndarray, pa: np.ndarray) -> None:
    """The timeseries' extra columns (rvzcli.engine.results.SENSOR_COLUMNS, WIND_COLUMNS): what the
    vehicles reported beside their true velocities, and the air at the UAV."""
    r = VehicleFloats.reported_x
    for i in range(6):
        row[21 + i] = ua[r + i]
    row[27], row[28], row[29], row[30], row[31] = ug[r], ug[r + 1], ua[1], ua[3], ua[5]
    row[32] = pa[uav_autopilot.Params.wind_x_m_s]
    row[33] = pa[uav_autopilot.Params.wind_y_m_s]
    row[34] = pa[uav_autopilot.Params.wind_z_m_s]


@njit(cache=True, _nrt=False)
def effort_terms(vf: np.ndarray, vi: np.ndarray) -> tuple:
    """(x, y) of the controller's own term and of the total command a vehicle holds, for eq. (24)."""
    fb0, fb1, _, oa0, oa1, _ = command_parts(vf, vi)
    if vi[VehicleInts.external] != 0 and vi[VehicleInts.has_setpoint] + vi[VehicleInts.holding] > 0:
        return fb0, fb1, vf[SP], vf[SP + 1]  # what crossed the wire (or the hold)
    if vi[VehicleInts.holding] != 0:
        return fb0, fb1, vf[SP], vf[SP + 1]  # the hold's command (own term 0)
    return fb0, fb1, fb0 + oa0, fb1 + oa1


@njit(cache=True, _nrt=False)
def advance(w, k: int) -> int:  # type: ignore[no-untyped-def]
    """The plants from tick k to tick k + 1 at step_s, with the metrics and the termination checks
    (divergence, collision, landing, deadlock, in that order) after every step. A pair whose UAV has landed is
    frozen (the UAV sits on the deck; its metrics stop, as a single pair's do when its run ends); a
    UGV once all its UAVs have landed. The vehicles' separations are measured at the tick (check_separations)."""
    vf, vi, vp, g = w.vf, w.vi, w.vp, w.g
    dt, tick = g[Globals.step_s], g[Globals.tick_s]
    n = vi.shape[0]
    live, terms, pi = w.live, w.terms, w.pi
    code = check_separations(w, k * tick)
    if code != RUNNING:
        return code
    for v in range(n):
        live[v] = vi[v, VehicleInts.pair] < 0  # a UGV that no UAV lands on
        terms[v, 0], terms[v, 1], terms[v, 2], terms[v, 3] = effort_terms(vf[v], vi[v])
    for p in range(pi.shape[0]):  # a UAV until it has landed, a UGV until all its UAVs have
        if pi[p, PairInts.landed] == 0:
            live[pi[p, PairInts.uav]] = live[pi[p, PairInts.ugv]] = True
    substeps = w.gi[GlobalInts.substeps]
    for j in range(substeps):
        t = k * tick + (j + 1) * dt
        g[Globals.end_s] = t
        if w.gi[GlobalInts.has_wind] != 0:
            blow(w, k * substeps + j)
        for v in range(n):
            if live[v]:
                step_vehicle(vf[v], vp[v], vi[v, VehicleInts.kind], dt, terms[v])
        if w.gi[GlobalInts.moving_obstacles] != 0:
            place(w.obstacles, t)
        ride_on_decks(w)
        code = check_termination(w, t)
        if code != RUNNING:
            return code
        if w.ch.c[Counters.active] != 0:
            link_step(w, k * w.gi[GlobalInts.substeps] + j + 1, t, dt)
    for v in range(n):
        if live[v] and vi[v, VehicleInts.kind] != KIND_UAV:
            ugv_autopilot.note_velocity(vf[v], vf[v, SP:SP + 3], vp[v])
    return RUNNING


@njit(cache=True, _nrt=False)
def ride_on_decks(w) -> None:  # type: ignore[no-untyped-def]
    """A landed UAV whose UGV still drives (waiting for its other UAVs) sits where it landed on the
    deck and moves with it (paper frame: the deck does not turn the slots, as the laws do not)."""
    pi, pf, vf, live = w.pi, w.pf, w.vf, w.live
    for p in range(pi.shape[0]):
        g = pi[p, PairInts.ugv]
        if pi[p, PairInts.landed] != 0 and live[g]:
            a = pi[p, PairInts.uav]
            vf[a, 0], vf[a, 2] = vf[g, 0] + pf[p, PairFloats.deck_dx_m], vf[g, 1] + pf[p, PairFloats.deck_dy_m]


@njit(cache=True, _nrt=False)
def blow(w, step: int) -> None:  # type: ignore[no-untyped-def]
    """[wind]: the gusts' filters advance one plant step (draw step + 1 of the wind's stream) and every
    UAV's air is the steady wind plus the gusts (one field: the UAVs are close together)."""
    g = w.g
    state, rows = g[GUST_STATE:GUST_STATE + 3 * GUST_STATES], g[GUST_FILTER:GUST_FILTER + 3 * FILTER_SIZE]
    wind.gust_step(state, rows, w.gi[GlobalInts.wind_key], step + 1)
    ax, ay, az = wind.air_velocity(g[Globals.wind_x_m_s], g[Globals.wind_y_m_s], g[Globals.wind_z_m_s], state,
                                   rows, g[Globals.gust_cos], g[Globals.gust_sin])
    vp, vi = w.vp, w.vi
    for v in range(vi.shape[0]):
        if vi[v, VehicleInts.kind] == KIND_UAV:
            vp[v, uav_autopilot.Params.wind_x_m_s] = ax
            vp[v, uav_autopilot.Params.wind_y_m_s] = ay
            vp[v, uav_autopilot.Params.wind_z_m_s] = az


@njit(cache=True, _nrt=False)
def step_vehicle(vf: np.ndarray, vp: np.ndarray, kind: int, dt: float, terms: np.ndarray) -> None:
    """One plant step of a vehicle (its row of w.vf, of w.vp) with the setpoint it holds; its effort
    (eq. 24), path length and the time its actuator limits were active."""
    x0, y0, z0 = vf[0], vf[2], vf[4]
    if kind == KIND_UAV:
        flags = uav_autopilot.step(vf, dt, vf[SP:SP + 3], vp)
        vf[VehicleFloats.distance_m] += norm3(vf[0] - x0, vf[2] - y0, vf[4] - z0)  # math.dist
    else:
        x0, y0 = vf[0], vf[1]
        flags = ugv_autopilot.step(vf, dt, vf[SP:SP + 3], vp)
        vf[VehicleFloats.distance_m] += hypot2(vf[0] - x0, vf[1] - y0)
    if flags != 0:
        for b in range(3):
            if flags & (1 << b):
                vf[VehicleFloats.limited_0_s + b] += dt
    f0, f1, t0, t1 = terms[0], terms[1], terms[2], terms[3]
    vf[VehicleFloats.effort_controller] += (f0 * f0 + f1 * f1) * dt
    vf[VehicleFloats.effort_total] += (t0 * t0 + t1 * t1) * dt


@njit(cache=True, _nrt=False)
def position(vf: np.ndarray, vi: np.ndarray, v: int) -> tuple:
    """Vehicle v's true position (paper frame): a UGV is at z = 0."""
    if vi[v, VehicleInts.kind] == KIND_UAV:
        return vf[v, 0], vf[v, 2], vf[v, 4]
    return vf[v, 0], vf[v, 1], 0.0


@njit(cache=True, _nrt=False)
def check_termination(w, t: float) -> int:  # type: ignore[no-untyped-def]
    vf, vi = w.vf, w.vi  # the arrays once (each attribute access of the world costs a reference count)
    bound = w.g[Globals.divergence_distance_m]
    for v in range(vi.shape[0]):
        size = 12 if vi[v, VehicleInts.kind] == KIND_UAV else 3
        for i in range(size):
            if not math.isfinite(vf[v, i]):
                return finish(w, DIVERGED, v, -1, t)
        x, y, z = position(vf, vi, v)
        if abs(x) > bound or abs(y) > bound or abs(z) > bound:
            return finish(w, DIVERGED, v, -1, t)
    hit = check_clearance(vf, vi, w.minc, w.obstacles) if w.minc.shape[1] == w.obstacles.shape[0] else \
        check_any_clearance(vf, vi, w.minc, w.obstacles, w.g[Globals.largest_radius_m],
                            w.gi[GlobalInts.moving_obstacles] != 0)
    if hit >= 0:
        n = vi.shape[0]
        return finish(w, COLLISION, hit % n, hit // n, t)
    code = check_landing(w, t)
    if code == RUNNING and w.g[Globals.stuck_after_s] > 0.0:
        stuck = deadlock.stuck_vehicle(w, t)
        if stuck >= 0:
            return finish(w, STUCK, stuck, -1, t)
    return code


@njit(cache=True, _nrt=False)
def check_clearance(vf: np.ndarray, vi: np.ndarray, minc: np.ndarray, obs: np.ndarray) -> int:
    """Least clearances (the signed distance to each obstacle's surface: for a sphere |p - p_o| - r,
    math.dist as CPython) into minc; returns obstacle * n + vehicle of the first collision in the order
    obstacles, then vehicles (the smallest such code), or -1."""
    hit = -1
    n = vi.shape[0]
    for v in range(n):
        x, y, z = position(vf, vi, v)
        for i in range(obs.shape[0]):
            ox, oy, oz, r = obs[i, 0], obs[i, 1], obs[i, 2], obs[i, ObstacleColumns.reach_m]
            dx = x - ox
            # |dx| - reach and then norm3_lower - reach rule out the common cases, no new least clearance
            # and no collision, without the exact distance's cost (a fleet has many vehicles far from
            # most obstacles: the first test is one subtraction)
            lower = abs(dx) - r
            if lower >= minc[v, i] and lower >= 0.0:
                continue
            dy, dz = y - oy, z - oz
            lower = norm3_lower(dx, dy, dz) - r
            if lower >= minc[v, i] and lower >= 0.0:
                continue
            c = obstacle_distance(obs[i], x, y, z)
            if c < minc[v, i]:
                minc[v, i] = c
            if c < 0.0 and (hit < 0 or i * n + v < hit):
                hit = i * n + v
    return hit


@njit(cache=True, _nrt=False)
def obstacle_distance(row: np.ndarray, x: float, y: float, z: float) -> float:
    """The signed distance [m] from (x, y, z) to an obstacle's surface: a sphere's |p - p_o| - r with
    CPython's correctly rounded norm, the other shapes' by their distance functions."""
    if row[ObstacleColumns.shape] == SPHERE:
        return norm3(x - row[0], y - row[1], z - row[2]) - row[3]
    return surface.distance(row, x, y, z)[0]


@njit(cache=True, _nrt=False)
def check_any_clearance(vf: np.ndarray, vi: np.ndarray, minc: np.ndarray, obs: np.ndarray, reach: float,
                        moving: bool) -> int:
    """Several pairs: each vehicle's least clearance to any obstacle (minc[v, 0]), and the first
    collision as check_clearance names it. Only obstacles whose x lies within the vehicle's least
    clearance so far plus `reach` (the largest reach) can come closer: found by bisection on the rows'
    index by x (ObstacleColumns.by_x, sorted_x_m),
    so the cost per step grows with the vehicles, not with vehicles x obstacles (moving obstacles: all);
    of those, a lower bound (the plain root less the obstacle's reach) rules out most without the
    exact distance."""
    hit = -1
    n = vi.shape[0]
    for v in range(n):
        x, y, z = position(vf, vi, v)
        best = minc[v, 0]
        bounded = math.isfinite(best) and not moving
        k = first_at_or_after(obs, x - (best + reach)) if bounded else 0
        last_x = x + (best + reach) if bounded else math.inf
        while k < obs.shape[0] and obs[k, ObstacleColumns.sorted_x_m] <= last_x:
            i = int(obs[k, ObstacleColumns.by_x])
            k += 1
            dx, dy, dz = x - obs[i, 0], y - obs[i, 1], z - obs[i, 2]
            lower = norm3_lower(dx, dy, dz) - obs[i, ObstacleColumns.reach_m]
            if lower >= minc[v, 0] and lower >= 0.0:
                continue  # no new least, no collision (as in check_clearance), without the exact distance
            c = obstacle_distance(obs[i], x, y, z)
            if c < minc[v, 0]:
                minc[v, 0] = c
            if c < 0.0 and (hit < 0 or i * n + v < hit):
                hit = i * n + v
    return hit


@njit(cache=True, _nrt=False)
def check_landing(w, t: float) -> int:  # type: ignore[no-untyped-def]
    """A UAV has landed when it is within the landing tolerances of its deck slot on its UGV; the run
    ends when all have."""
    g, vf, pi, pf = w.g, w.vf, w.pi, w.pf
    z_land, z_tol = g[Globals.landing_altitude_m], g[Globals.landing_altitude_tolerance_m]
    xy_tol = g[Globals.landing_position_tolerance_m]
    remaining = 0
    for p in range(pi.shape[0]):
        if pi[p, PairInts.landed] != 0:
            continue
        a, u = pi[p, PairInts.uav], pi[p, PairInts.ugv]
        if abs(vf[a, 4] - z_land) < z_tol and hypot2(vf[a, 0] - (vf[u, 0] + pf[p, PairFloats.slot_x_m]),
                                                     vf[a, 2] - (vf[u, 1] + pf[p, PairFloats.slot_y_m])) < xy_tol:
            pi[p, PairInts.landed] = 1  # (the cheap test first)
            pf[p, PairFloats.landing_time_s] = t
            pf[p, PairFloats.deck_dx_m], pf[p, PairFloats.deck_dy_m] = vf[a, 0] - vf[u, 0], vf[a, 2] - vf[u, 1]
            flight_modes.touched_down(w.vi[a])
        else:
            remaining += 1
    if remaining == 0:
        return finish(w, LANDED, -1, -1, t)
    return RUNNING


# ------------------------------------------------------------------- compiled controllers

WORLD_TYPE = WorldPointer(numba.typeof(sample_world()))


CONTROLLERS_TICK_SIGNATURE = nt.void(WORLD_TYPE, nt.int64, UPDATE_TYPE)


@njit(cache=True, _nrt=False)  # from Python: typed(controllers_tick, CONTROLLERS_TICK_SIGNATURE) (core.lazy_jit)
def controllers_tick(w, k: int, update) -> None:  # type: ignore[no-untyped-def]
    """Every controller's update and turn in tick k, in order (a compiled plug-in's `update`)."""
    t = tick_time(w, k)
    for c in range(w.ci.shape[0]):
        count = update(t, w.ci[c, ControllerInts.role], w.known[c, :w.ci[c, ControllerInts.n_heard]],
                       w.cparams[c], w.memory[c], w.obstacles, w.out[c, :w.ci[c, ControllerInts.n_commands]])
        send_commands(w, c, k, count)


@njit(nt.int64(WORLD_TYPE, nt.int64, nt.int64, UPDATE_TYPE), cache=True, _nrt=False)
def run_ticks(w, k_start: int, k_end: int, update) -> int:  # type: ignore[no-untyped-def]
    """Ticks k_start .. k_end - 1, or until the run ends (w.gi[termination]); stops early, at a tick
    boundary, when the tlog buffer or the rows buffer could not hold another tick. Returns the next
    tick to run."""
    for k in range(k_start, k_end):
        if not room_for_tick(w):
            return k
        begin_tick(w, k)
        controllers_tick(w, k, update)
        if end_tick(w, k) != RUNNING:
            return k + 1
    return k_end

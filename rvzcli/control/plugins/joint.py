"""The extended joint controller, eq. (13)-(15), with K_jc from an LQR design: one for the fleet.

Per axis i the joint plant of ref. [10] is d/dt [e_i, xdot_a,i] = A [e_i, xdot_a,i] + B [v_g,i, v_a,i]
with e_i = x_a,i - x_g,i, A = [[0, 1], [0, 0]], B = [[-1, 0], [0, 1]]. K_jc minimises
integral(x' Q x + u' R u); the same gain serves both axes (eq. 13). The extension adds
K_r (x_r - x_g) to the UGV input (eq. 14) and u_oa to both (eq. 15). Parameters: `[joint]`.

It is one central MAVLink system ([link] joint_controller_id) that hears every vehicle and commands
every vehicle; per pair (UAV i landing on UGV j at deck slot s_i, e_i = p_ai - s_i - p_gj) the law
above toward the pair's place p_r + d_j. A UGV several UAVs land on takes the mean of their pairs'
v_g terms plus its one K_r pull (a UGV no UAV lands on: the pull alone). One pair is eq. (13)-(15)
exactly. With [avoidance] vehicle_safe_distance_m > 0 it adds every other vehicle's virtual force
(all but a UAV's own UGV) to each command, from the same telemetry.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from rvzcli.control.base import (
    COMMON_SIZE,
    Command,
    Common,
    ControllerPlugin,
    Known,
    Role,
    RoleInstance,
    compiled_update,
    heard_all,
    uav_command_to,
    ugv_command,
)
from rvzcli.control.descent import MEMORY_SIZE
from rvzcli.control.gains import lqr_gain
from rvzcli.control.vehicle_avoidance import one_vehicle_force
from rvzcli.core.layout import end, layout

if TYPE_CHECKING:
    from rvzcli.config.experiment import Experiment

Gain = layout("JointGain", ["k11", "k12", "k21", "k22", "k_r", "uavs", "ugvs"], start=COMMON_SIZE)
PER_UAV = 3  # then per UAV: its UGV's row in `known`, its deck slot x, y
PER_UGV = 2  # then per UGV: its place p_r + d_j, x and y
FIRST = end(Gain)


@njit(cache=True, _nrt=False)
def pair_terms(known: np.ndarray, params: np.ndarray, i: int, axis: int) -> tuple[float, float]:
    """(v_g, v_a) of UAV i's pair on one axis, eq. (13) without the pull."""
    base = FIRST + PER_UAV * i
    e = known[i, Known.x_m + axis] - (known[int(params[base]), Known.x_m + axis] + params[base + 1 + axis])
    xdot_a = known[i, Known.vx_m_s + axis]
    return -(params[Gain.k11] * e + params[Gain.k12] * xdot_a), -(params[Gain.k21] * e + params[Gain.k22] * xdot_a)


@njit(cache=True, _nrt=False)
def ugv_input(known: np.ndarray, params: np.ndarray, row: int, axis: int) -> float:
    """The UGV in `row`'s input on one axis: the mean of its pairs' v_g, plus K_r (x_r + d - x_g)."""
    uavs = int(params[Gain.uavs])
    total, count = 0.0, 0
    for i in range(uavs):
        if int(params[FIRST + PER_UAV * i]) == row:
            v_g, _ = pair_terms(known, params, i, axis)
            total = v_g if count == 0 else total + v_g
            count += 1
    place = params[FIRST + PER_UAV * uavs + PER_UGV * (row - uavs) + axis]
    pull = params[Gain.k_r] * (place - known[row, Known.x_m + axis])
    return total / count + pull if count > 0 else pull


@njit(cache=True, _nrt=False)
def add_others(known: np.ndarray, params: np.ndarray, row: int, out: np.ndarray, planar: bool) -> None:
    """Every other vehicle's virtual force on the one in `row`, but a UAV's own UGV / a UGV's UAVs."""
    q = params[Common.vehicle_safe_distance_m]
    if q <= 0.0:
        return
    uavs, body = int(params[Gain.uavs]), 2.0 * params[Common.vehicle_radius_m]
    x, y, z = known[row, Known.x_m], known[row, Known.y_m], known[row, Known.z_m]
    for k in range(known.shape[0]):
        partner = (row < uavs and k == int(params[FIRST + PER_UAV * row])) or \
            (k < uavs <= row and int(params[FIRST + PER_UAV * k]) == row)
        if k == row or partner:
            continue
        fx, fy, fz = one_vehicle_force(x - known[k, Known.x_m], y - known[k, Known.y_m], z - known[k, Known.z_m],
                                       params[Common.fcr], q, body)
        out[Command.avoidance_x] += fx
        out[Command.avoidance_y] += fy
        if not planar:
            out[Command.avoidance_z] += fz


@compiled_update
def update(time_s: float, role: int, known: np.ndarray, params: np.ndarray, memory: np.ndarray,
           obstacles: np.ndarray, out: np.ndarray) -> int:
    if not heard_all(known):
        return 0
    uavs, ugvs = int(params[Gain.uavs]), int(params[Gain.ugvs])  # known: the UAVs, then the UGVs
    for j in range(ugvs):  # out: the UGVs, then the UAVs
        row = uavs + j
        ugv_command(known[row], ugv_input(known, params, row, 0), ugv_input(known, params, row, 1), obstacles,
                    params, out[j])
        add_others(known, params, row, out[j], True)
    for i in range(uavs):
        base = FIRST + PER_UAV * i
        ugv = known[int(params[base])]
        _, va0 = pair_terms(known, params, i, 0)
        _, va1 = pair_terms(known, params, i, 1)
        uav_command_to(time_s, known[i], ugv[Known.x_m] + params[base + 1], ugv[Known.y_m] + params[base + 2],
                       va0, va1, obstacles, params, memory[MEMORY_SIZE * i:MEMORY_SIZE * (i + 1)], out[ugvs + i])
        add_others(known, params, i, out[ugvs + i], False)
    return ugvs + uavs


def parameters(exp: Experiment, pair: int) -> Sequence[float]:
    (k11, k12), (k21, k22) = lqr_gain(exp.joint.lqr_q, exp.joint.lqr_r)
    return (k11, k12, k21, k22, exp.joint.k_r)


def fleet_parameters(exp: Experiment, instance: RoleInstance) -> Sequence[float]:
    """K_jc and K_r, the counts, then per UAV its UGV's row and deck slot, per UGV its place."""
    order = [g.system_id for g in exp.ugv_order]
    row = [*parameters(exp, 0), float(len(exp.uavs)), float(len(order))]
    for u in exp.uavs:
        row += [float(len(exp.uavs) + order.index(u.lands_on)), *u.deck_slot_m]
    for g in exp.ugv_order:
        row += list(g.slot_m)
    return row


CONTROLLER = ControllerPlugin(
    name="joint",
    description="extended joint controller, eq. (13)-(15): one central controller commanding every vehicle (LQR K_jc)",
    roles=(Role("fleet", speaks_as="joint", hears=("uavs", "ugvs"), commands=("ugvs", "uavs"), descends=True,
                per="fleet"),),
    update=update,
    parameters=parameters,
    section="joint",
    fleet_parameters=fleet_parameters,
)

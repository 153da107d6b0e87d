"""The distributed consensus controllers, eq. (16)-(18): one per vehicle, for a pair or a fleet.

Each controller knows its own vehicle and the others only from the telemetry it receives. For UGV j,
with A_j the UAVs that land on it (deck slots s_i), N_j its neighbours on `[consensus] ugv_graph`,
b_j = 1 if it knows p_r (`knows_rendezvous`) and d_j its formation offset:
    UGV: u_gj = K1 mean_{i in A_j}(p_ai - s_i - p_gj) + K2 b_j (p_r + d_j - p_gj)
                + K5 sum_{k in N_j}((p_gk - d_k) - (p_gj - d_j)),  eq. (16) for a fleet, plus u_oa (eq. 18)
    UAV i on UGV j: u_ai = K3 (p_gj + s_i - p_ai) - K4 pdot_ai,  eq. (17), plus the descent PD and u_oa
(no K1 term for a UGV no UAV lands on; no K5 term without neighbours). One pair (b = 1, no graph, no
offsets) is the paper's eq. (16)-(17) exactly. The K1 term subtracts each UAV's deck slot (the
issue's form, mean(p_ai - p_gj), does not vanish at the rendezvous unless the slots average to 0:
the UGV would settle K1 mean(s) / K2 away from its place). With [avoidance]
vehicle_safe_distance_m > 0 each controller also hears every other vehicle (its "others") and adds
their virtual force. Parameters: `[consensus]` k1..k5, the vehicles' fleet keys.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from rvzcli.control.base import (
    COMMON_SIZE,
    Common,
    ControllerPlugin,
    Known,
    Role,
    RoleInstance,
    add_vehicle_force,
    compiled_update,
    heard_all,
    uav_command_to,
    ugv_command,
)
from rvzcli.core.layout import end, layout

if TYPE_CHECKING:
    from rvzcli.config.experiment import Experiment

Gains = layout("ConsensusGains", ["k1", "k2", "k3", "k4", "k5", "knows", "offset_x", "offset_y", "deck_x", "deck_y",
                                  "carried", "neighbours", "others"], start=COMMON_SIZE)
VARIABLE = end(Gains)  # then the carried UAVs' deck slots (x, y each), then the neighbours' offsets d_k
UGV_ROLE, UAV_ROLE = 0, 1


@njit(cache=True, _nrt=False)
def follow_the_ugv(time_s: float, own: np.ndarray, ugv: np.ndarray, k3: float, k4: float, obstacles: np.ndarray,
                   params: np.ndarray, memory: np.ndarray, out: np.ndarray) -> None:
    """The UAV's law, eq. (17): u_a = K3 (p_g - p_a) - K4 pdot_a, with the descent PD and u_oa."""
    follow_the_slot(time_s, own, ugv, 0.0, 0.0, k3, k4, obstacles, params, memory, out)


@njit(cache=True, _nrt=False)
def follow_the_slot(time_s: float, own: np.ndarray, ugv: np.ndarray, slot_x: float, slot_y: float, k3: float,
                    k4: float, obstacles: np.ndarray, params: np.ndarray, memory: np.ndarray, out: np.ndarray) -> None:
    """Eq. (17) toward the deck slot s [m]: u_a = K3 (p_g + s - p_a) - K4 pdot_a, descent PD and u_oa."""
    tx, ty = ugv[Known.x_m] + slot_x, ugv[Known.y_m] + slot_y
    u0 = k3 * (tx - own[Known.x_m]) - k4 * own[Known.vx_m_s]
    u1 = k3 * (ty - own[Known.y_m]) - k4 * own[Known.vy_m_s]
    uav_command_to(time_s, own, tx, ty, u0, u1, obstacles, params, memory, out)


@njit(cache=True, _nrt=False)
def ugv_law(known: np.ndarray, params: np.ndarray, axis: int) -> float:
    """Fleet eq. (16) on one axis (0: x, 1: y) for the UGV in known[0]."""
    g = known[0, Known.x_m + axis]
    carried, neighbours = int(params[Gains.carried]), int(params[Gains.neighbours])
    u = 0.0
    if carried > 0:
        total = (known[1, Known.x_m + axis] - params[VARIABLE + axis]) - g
        for i in range(1, carried):
            total += (known[1 + i, Known.x_m + axis] - params[VARIABLE + 2 * i + axis]) - g
        u = params[Gains.k1] * (total / carried)
    if params[Gains.knows] != 0.0:
        r = params[Common.rendezvous_x_m + axis]  # p_r + d_j
        u = u + params[Gains.k2] * (r - g) if carried > 0 else params[Gains.k2] * (r - g)
    if neighbours > 0:
        own_place = g - params[Gains.offset_x + axis]
        base = VARIABLE + 2 * carried
        formation = 0.0
        for k in range(neighbours):
            formation += (known[1 + carried + k, Known.x_m + axis] - params[base + 2 * k + axis]) - own_place
        u += params[Gains.k5] * formation
    return u


@compiled_update
def update(time_s: float, role: int, known: np.ndarray, params: np.ndarray, memory: np.ndarray,
           obstacles: np.ndarray, out: np.ndarray) -> int:
    if not heard_all(known):
        return 0
    own, others = known[0], int(params[Gains.others])
    if role == UGV_ROLE:  # known: the UGV, the UAVs landing on it, its graph neighbours, the others
        ugv_command(own, ugv_law(known, params, 0), ugv_law(known, params, 1), obstacles, params, out[0])
        add_vehicle_force(own, known, known.shape[0] - others, others, params, out[0], True)
        return 1
    follow_the_slot(time_s, own, known[1], params[Gains.deck_x], params[Gains.deck_y], params[Gains.k3],
                    params[Gains.k4], obstacles, params, memory, out[0])  # known: the UAV, its UGV, the others
    add_vehicle_force(own, known, known.shape[0] - others, others, params, out[0], False)
    return 1


def parameters(exp: Experiment, pair: int) -> Sequence[float]:
    c = exp.consensus
    return (c.k1, c.k2, c.k3, c.k4)


def fleet_parameters(exp: Experiment, instance: RoleInstance) -> Sequence[float]:
    """Gains, then what this controller knows beforehand: b_j, d_j, its UAV's deck slot s_i, how many
    UAVs, neighbours and others it hears, the carried UAVs' slots and the neighbours' offsets."""
    c, a = exp.consensus, len(exp.uavs)
    ugv = exp.ugv_order[instance.ugv - a] if instance.ugv >= 0 else None
    deck = exp.uavs[instance.uav].deck_slot_m if instance.role == UAV_ROLE else (0.0, 0.0)
    counts = [instance.groups.get(name, (0, 0))[1] for name in ("carried", "neighbours", "others")]
    row = [c.k1, c.k2, c.k3, c.k4, c.k5, float(ugv is not None and ugv.knows_rendezvous),
           *(ugv.formation_offset_m if ugv is not None else (0.0, 0.0)), *deck, *map(float, counts)]
    first, n = instance.groups.get("carried", (0, 0))
    row += [x for v in instance.heard[first:first + n] for x in exp.uavs[v].deck_slot_m]
    first, n = instance.groups.get("neighbours", (0, 0))
    row += [x for v in instance.heard[first:first + n] for x in exp.ugv_order[v - a].formation_offset_m]
    return row


CONTROLLER = ControllerPlugin(
    name="consensus",
    description="distributed consensus controllers, eq. (16)-(18): one per vehicle, only the UGV's knows p_r",
    roles=(Role("ugv", speaks_as="ugv", hears=("ugv", "carried", "neighbours", "others"), commands=("ugv",)),
           Role("uav", speaks_as="uav", hears=("uav", "ugv", "others"), commands=("uav",), descends=True)),
    update=update,
    parameters=parameters,
    section="consensus",
    fleet_parameters=fleet_parameters,
)

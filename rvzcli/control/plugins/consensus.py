"""The distributed consensus controllers, eq. (16)-(18): one per vehicle.

Only the UGV's controller knows the rendezvous point p_r; each controller knows its own vehicle and
the other one only from the telemetry it receives. Parameters: `[consensus]` k1..k4.
    UGV: u_g = K1 (p_a - p_g) + K2 (p_r - p_g), eq. (16), plus u_oa (eq. 18)
    UAV: u_a = K3 (p_g - p_a) - K4 pdot_a, eq. (17), plus the descent PD and u_oa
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
    compiled_update,
    heard_all,
    uav_command,
    ugv_command,
)
from rvzcli.core.layout import layout

if TYPE_CHECKING:
    from rvzcli.config.experiment import Experiment

Gains = layout("ConsensusGains", ["k1", "k2", "k3", "k4"], start=COMMON_SIZE)
UGV_ROLE, UAV_ROLE = 0, 1


@njit(cache=True, _nrt=False)
def follow_the_ugv(time_s: float, own: np.ndarray, ugv: np.ndarray, k3: float, k4: float, obstacles: np.ndarray,
                   params: np.ndarray, memory: np.ndarray, out: np.ndarray) -> None:
    """The UAV's law, eq. (17): u_a = K3 (p_g - p_a) - K4 pdot_a, with the descent PD and u_oa."""
    u0 = k3 * (ugv[Known.x_m] - own[Known.x_m]) - k4 * own[Known.vx_m_s]
    u1 = k3 * (ugv[Known.y_m] - own[Known.y_m]) - k4 * own[Known.vy_m_s]
    uav_command(time_s, own, ugv, u0, u1, obstacles, params, memory, out)


@compiled_update
def update(time_s: float, role: int, known: np.ndarray, params: np.ndarray, memory: np.ndarray,
           obstacles: np.ndarray, out: np.ndarray) -> int:
    if not heard_all(known):
        return 0
    own, other = known[0], known[1]
    if role == UGV_ROLE:  # own: the UGV, other: the UAV
        k1, k2 = params[Gains.k1], params[Gains.k2]
        gx, gy = own[Known.x_m], own[Known.y_m]
        u0 = k1 * (other[Known.x_m] - gx) + k2 * (params[Common.rendezvous_x_m] - gx)
        u1 = k1 * (other[Known.y_m] - gy) + k2 * (params[Common.rendezvous_y_m] - gy)
        ugv_command(own, u0, u1, obstacles, params, out[0])
        return 1
    follow_the_ugv(time_s, own, other, params[Gains.k3], params[Gains.k4], obstacles, params, memory, out[0])
    return 1


def parameters(exp: Experiment, pair: int) -> Sequence[float]:
    c = exp.consensus
    return (c.k1, c.k2, c.k3, c.k4)


CONTROLLER = ControllerPlugin(
    name="consensus",
    description="distributed consensus controllers, eq. (16)-(18): one per vehicle, only the UGV's knows p_r",
    roles=(Role("ugv", speaks_as="ugv", hears=("ugv", "uav"), commands=("ugv",)),
           Role("uav", speaks_as="uav", hears=("uav", "ugv"), commands=("uav",), descends=True)),
    update=update,
    parameters=parameters,
    section="consensus",
)

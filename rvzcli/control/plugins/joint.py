"""The extended joint controller, eq. (13)-(15), with K_jc from an LQR design: one for the pair.

Per axis i the joint plant of ref. [10] is d/dt [e_i, xdot_a,i] = A [e_i, xdot_a,i] + B [v_g,i, v_a,i]
with e_i = x_a,i - x_g,i, A = [[0, 1], [0, 0]], B = [[-1, 0], [0, 1]]. K_jc minimises
integral(x' Q x + u' R u); the same gain serves both axes (eq. 13). The extension adds
K_r (x_r - x_g) to the UGV input (eq. 14) and u_oa to both (eq. 15). Parameters: `[joint]`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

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
from rvzcli.control.gains import lqr_gain
from rvzcli.core.layout import layout

if TYPE_CHECKING:
    from rvzcli.config.experiment import Experiment

Gain = layout("JointGain", ["k11", "k12", "k21", "k22", "k_r"], start=COMMON_SIZE)


@compiled_update
def update(time_s: float, role: int, known: np.ndarray, params: np.ndarray, memory: np.ndarray,
           obstacles: np.ndarray, out: np.ndarray) -> int:
    if not heard_all(known):
        return 0
    uav, ugv = known[0], known[1]
    k11, k12, k21, k22, k_r = (params[Gain.k11], params[Gain.k12], params[Gain.k21], params[Gain.k22],
                               params[Gain.k_r])
    vg0 = vg1 = va0 = va1 = 0.0
    for axis in range(2):
        e = uav[Known.x_m + axis] - ugv[Known.x_m + axis]
        xdot_a = uav[Known.vx_m_s + axis]
        r_axis = params[Common.rendezvous_x_m] if axis == 0 else params[Common.rendezvous_y_m]
        rendezvous_pull = k_r * (r_axis - ugv[Known.x_m + axis])
        v_g = -(k11 * e + k12 * xdot_a) + rendezvous_pull  # eq. (13)-(14)
        v_a = -(k21 * e + k22 * xdot_a)  # eq. (13)
        if axis == 0:
            vg0, va0 = v_g, v_a
        else:
            vg1, va1 = v_g, v_a
    ugv_command(ugv, vg0, vg1, obstacles, params, out[0])
    uav_command(time_s, uav, ugv, va0, va1, obstacles, params, memory, out[1])
    return 2


def parameters(exp: Experiment, pair: int) -> Sequence[float]:
    (k11, k12), (k21, k22) = lqr_gain(exp.joint.lqr_q, exp.joint.lqr_r)
    return (k11, k12, k21, k22, exp.joint.k_r)


CONTROLLER = ControllerPlugin(
    name="joint",
    description="extended joint controller, eq. (13)-(15): one controller commanding both vehicles (LQR K_jc)",
    roles=(Role("pair", speaks_as="joint", hears=("uav", "ugv"), commands=("ugv", "uav"), descends=True),),
    update=update,
    parameters=parameters,
    section="joint",
)

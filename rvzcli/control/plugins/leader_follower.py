"""Leader-follower: the UGV drives to the rendezvous point and ignores the UAV; the UAV follows the
UGV. One controller per vehicle, as the consensus pair, but without the UGV's pull toward the UAV
(the consensus law with K1 = 0). Written as a researcher adds a law to rvz: this file only.

    UGV: u_g = K2 (p_r - p_g) + u_oa                      (the leader: only it knows p_r)
    UAV: u_a = K3 (p_g - p_a) - K4 pdot_a + u_oa         (the follower, eq. 17), plus the descent PD

Parameters: `[consensus]` k2, k3, k4 (k1 is not used). Its closed loop per axis is the cascade of
e_r' = -K2 e_r and the UAV's second-order tracking (poles -K2 and s^2 + K4 s + K3): stable for any
positive gains. On scenario 1 it lands at 133.01 s, sooner than consensus (159.88 s), with less UGV
effort (0.442 against 0.552): the UGV does not wait for the UAV, and the UAV's descent trigger comes
earlier because the UGV is at p_r when the UAV arrives. In a fleet each UGV's leader drives to its
place p_r + d_j and each UAV follows its UGV (its deck slot ignored: a sketch, not a fleet law).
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
    ugv_command,
)
from rvzcli.control.plugins.consensus import follow_the_ugv
from rvzcli.core.layout import layout

if TYPE_CHECKING:
    from rvzcli.config.experiment import Experiment

Gains = layout("LeaderFollowerGains", ["k2", "k3", "k4"], start=COMMON_SIZE)
LEADER, FOLLOWER = 0, 1


@compiled_update
def update(time_s: float, role: int, known: np.ndarray, params: np.ndarray, memory: np.ndarray,
           obstacles: np.ndarray, out: np.ndarray) -> int:
    if not heard_all(known):
        return 0
    own = known[0]
    if role == LEADER:  # own: the UGV (the only vehicle it hears)
        k2 = params[Gains.k2]
        u0 = k2 * (params[Common.rendezvous_x_m] - own[Known.x_m])
        u1 = k2 * (params[Common.rendezvous_y_m] - own[Known.y_m])
        ugv_command(own, u0, u1, obstacles, params, out[0])
        return 1
    # own: the UAV, known[1]: the UGV; the follower is the consensus UAV's law, eq. (17)
    follow_the_ugv(time_s, own, known[1], params[Gains.k3], params[Gains.k4], obstacles, params, memory, out[0])
    return 1


def parameters(exp: Experiment, pair: int) -> Sequence[float]:
    return (exp.consensus.k2, exp.consensus.k3, exp.consensus.k4)


CONTROLLER = ControllerPlugin(
    name="leader_follower",
    description="the UGV drives to p_r, the UAV follows the UGV (consensus with K1 = 0)",
    roles=(Role("leader", speaks_as="ugv", hears=("ugv",), commands=("ugv",)),
           Role("follower", speaks_as="uav", hears=("uav", "ugv"), commands=("uav",), descends=True)),
    update=update,
    parameters=parameters,
    section="consensus",
)

"""A controller plug-in in plain Python (numba does not compile it): the consensus law of eq. (16)-(17)
with the commands limited in size, as a researcher would try an actuator limit before writing it in
compiled form. Select it by path:

    rvz simulate experiments/scenario1.toml --controller experiments/python_controller.py

The engine calls `update` once per link tick and role with numpy arrays (rvzcli.control.base explains
them); it reuses rvz's virtual force and descent (`ugv_command`, `uav_command`), so only the law
itself is written here. Parameters: `[consensus]` k1..k4, and the two limits below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rvzcli.control.base import COMMON_SIZE, Common, ControllerPlugin, Known, Role, uav_command, ugv_command

UGV_SPEED_LIMIT_M_S = 0.08  # the UGV's commanded speed is at most this
UAV_ACCEL_LIMIT_M_S2 = 0.05  # the UAV's commanded horizontal acceleration is at most this
K1, K2, K3, K4 = (COMMON_SIZE + i for i in range(4))


@dataclass
class Limited:
    """A 2-D command scaled down to a maximum length (plain Python: numba would not compile this)."""

    x: float
    y: float

    def limited(self, limit: float) -> Limited:
        size = math.hypot(self.x, self.y)
        scale = 1.0 if size <= limit else limit / size
        return Limited(self.x * scale, self.y * scale)


def update(time_s: float, role: int, known: np.ndarray, params: np.ndarray, memory: np.ndarray,
           obstacles: np.ndarray, out: np.ndarray) -> int:
    if np.isnan(known[:, Known.time_s]).any():
        return 0  # not every vehicle it hears has reported yet
    own, other = known[0], known[1]
    if role == 0:  # the UGV's controller: own = UGV, other = UAV, eq. (16)
        u = Limited(params[K1] * (other[Known.x_m] - own[Known.x_m])
                    + params[K2] * (params[Common.rendezvous_x_m] - own[Known.x_m]),
                    params[K1] * (other[Known.y_m] - own[Known.y_m])
                    + params[K2] * (params[Common.rendezvous_y_m] - own[Known.y_m])).limited(UGV_SPEED_LIMIT_M_S)
        ugv_command(own, u.x, u.y, obstacles, params, out[0])
        return 1
    u = Limited(params[K3] * (other[Known.x_m] - own[Known.x_m]) - params[K4] * own[Known.vx_m_s],
                params[K3] * (other[Known.y_m] - own[Known.y_m]) - params[K4] * own[Known.vy_m_s]
                ).limited(UAV_ACCEL_LIMIT_M_S2)  # eq. (17)
    uav_command(time_s, own, other, u.x, u.y, obstacles, params, memory, out[0])
    return 1


CONTROLLER = ControllerPlugin(
    name="python_controller",
    description="consensus with limited commands, in plain Python (an example plug-in outside the package)",
    roles=(Role("ugv", speaks_as="ugv", hears=("ugv", "uav"), commands=("ugv",)),
           Role("uav", speaks_as="uav", hears=("uav", "ugv"), commands=("uav",), descends=True)),
    update=update,
    parameters=lambda exp, pair: (exp.consensus.k1, exp.consensus.k2, exp.consensus.k3, exp.consensus.k4),
    section="consensus",
    compiled=False,
)

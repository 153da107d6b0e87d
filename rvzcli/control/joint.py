"""The extended joint controller, eq. (13)-(15), with K_jc from an LQR design.

Per axis i the joint plant of ref. [10] is d/dt [e_i, xdot_a,i] = A [e_i, xdot_a,i] + B [v_g,i, v_a,i]
with e_i = x_a,i - x_g,i, A = [[0, 1], [0, 0]], B = [[-1, 0], [0, 1]]. K_jc minimises
integral(x' Q x + u' R u); the same gain serves both axes (eq. 13). The extension adds
K_r (x_r - x_g) to the UGV input (eq. 14) and u_oa to both (eq. 15).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.linalg

from rvzcli.control.base import Command, UavChannel, UgvChannel
from rvzcli.core.signals import Telemetry

JOINT_A = np.array([[0.0, 1.0], [0.0, 0.0]])
JOINT_B = np.array([[-1.0, 0.0], [0.0, 1.0]])

Gain2x2 = tuple[tuple[float, float], tuple[float, float]]


def lqr_gain(q_diag: Sequence[float], r_diag: Sequence[float]) -> Gain2x2:
    """K_jc = R^-1 B' P for the joint per-axis plant, with Q = diag(q_diag), R = diag(r_diag).

    Q weights [e, xdot_a] [1/m^2, s^2/m^2]; R weights [v_g, v_a] [s^2/m^2, s^4/m^2].
    """
    return _lqr_gain(tuple(map(float, q_diag)), tuple(map(float, r_diag)))


@functools.lru_cache(maxsize=256)
def _lqr_gain(q_diag: tuple[float, ...], r_diag: tuple[float, ...]) -> Gain2x2:
    # Cached: the Riccati solution costs tens of milliseconds, as much as a whole compiled run.
    q, r = np.diag(np.asarray(q_diag, float)), np.diag(np.asarray(r_diag, float))
    p = scipy.linalg.solve_continuous_are(JOINT_A, JOINT_B, q, r)
    k = np.linalg.solve(r, JOINT_B.T @ p)
    return ((float(k[0, 0]), float(k[0, 1])), (float(k[1, 0]), float(k[1, 1])))


class JointController:
    """One controller commanding both vehicles (Fig. 1)."""

    name = "joint"

    def __init__(
        self, system_id: int, gain: Gain2x2, k_r: float, rendezvous_xy: tuple[float, float],
        ugv: UgvChannel, uav: UavChannel,
    ) -> None:
        self.system_id = system_id
        self.gain = gain
        self.k_r = k_r
        self.rendezvous_xy = rendezvous_xy
        self.ugv = ugv
        self.uav = uav

    def update(self, time_s: float, known: Mapping[int, Telemetry]) -> list[Command]:
        ugv, uav = known.get(self.ugv.system_id), known.get(self.uav.system_id)
        if ugv is None or uav is None:
            return []
        (k11, k12), (k21, k22) = self.gain
        v_g = [0.0, 0.0]
        v_a = [0.0, 0.0]
        for axis in (0, 1):
            e = uav.position_m[axis] - ugv.position_m[axis]
            xdot_a = uav.velocity_m_s[axis]
            rendezvous_pull = self.k_r * (self.rendezvous_xy[axis] - ugv.position_m[axis])
            v_g[axis] = -(k11 * e + k12 * xdot_a) + rendezvous_pull  # eq. (13)-(14)
            v_a[axis] = -(k21 * e + k22 * xdot_a)  # eq. (13)
        return [
            self.ugv.command(ugv, (v_g[0], v_g[1])),
            self.uav.command(time_s, uav, ugv, (v_a[0], v_a[1])),
        ]

    @property
    def descent_started_s(self) -> float | None:
        return self.uav.descent.started_s

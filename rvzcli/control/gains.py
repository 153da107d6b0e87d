"""The controllers' gains as the design tools see them: the consensus gains of eq. (16)-(17) and
the joint controller's K_jc from an LQR design on its per-axis plant (ref. [10]).

Per axis i the joint plant is d/dt [e_i, xdot_a,i] = A [e_i, xdot_a,i] + B [v_g,i, v_a,i] with
e_i = x_a,i - x_g,i, A = [[0, 1], [0, 0]], B = [[-1, 0], [0, 1]].
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

JOINT_A = np.array([[0.0, 1.0], [0.0, 0.0]])
JOINT_B = np.array([[-1.0, 0.0], [0.0, 1.0]])

Gain2x2 = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True, slots=True)
class ConsensusGains:
    k1: float  # UGV toward the UAV [1/s]
    k2: float  # UGV toward p_r [1/s]
    k3: float  # UAV toward the UGV [1/s^2]
    k4: float  # UAV velocity damping [1/s]


def lqr_gain(q_diag: Sequence[float], r_diag: Sequence[float]) -> Gain2x2:
    """K_jc = R^-1 B' P for the joint per-axis plant, with Q = diag(q_diag), R = diag(r_diag).

    Q weights [e, xdot_a] [1/m^2, s^2/m^2]; R weights [v_g, v_a] [s^2/m^2, s^4/m^2].
    """
    return _lqr_gain(tuple(map(float, q_diag)), tuple(map(float, r_diag)))


@functools.lru_cache(maxsize=256)
def _lqr_gain(q_diag: tuple[float, ...], r_diag: tuple[float, ...]) -> Gain2x2:
    import scipy.linalg  # imported only when a design needs it (scipy is slow to import)

    # Cached: the Riccati solution costs tens of milliseconds, as much as a whole compiled run.
    q, r = np.diag(np.asarray(q_diag, float)), np.diag(np.asarray(r_diag, float))
    p = scipy.linalg.solve_continuous_are(JOINT_A, JOINT_B, q, r)
    k = np.linalg.solve(r, JOINT_B.T @ p)
    return ((float(k[0, 0]), float(k[0, 1])), (float(k[1, 0]), float(k[1, 1])))

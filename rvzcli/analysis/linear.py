"""Closed-loop linear models of the two rendezvous controllers (obstacles neglected, Sec. III-C).

Per horizontal axis the state is [e, e_r, pdot_a] with e = p_a - p_g and e_r = p_r - p_g.
Consensus (eq. 22):     d/dt x = [[-K1, -K2, 1], [-K1, -K2, 0], [-K3, 0, -K4]] x.
Joint (eq. 13-14) with K_jc = [[k11, k12], [k21, k22]]:
    v_g = -(k11 e + k12 pdot_a) + K_r e_r,  v_a = -(k21 e + k22 pdot_a),
    d/dt x = [[k11, -K_r, 1 + k12], [k11, -K_r, k12], [-k21, 0, -k22]] x.
Both vehicles behave as exact integrators here (the feedback linearisations are taken as ideal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Matrix = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ClosedLoop:
    """x' = A x per axis; u_ugv = C_ugv x and u_uav = C_uav x are the controllers' outputs."""

    a: Matrix
    c_ugv: Matrix
    c_uav: Matrix

    @property
    def poles(self) -> NDArray[np.complex128]:
        return np.linalg.eigvals(self.a)

    def response(self, x0: Matrix, times: Matrix) -> Matrix:
        """States at `times` (rows) from x0, by the matrix exponential."""
        import scipy.linalg  # imported only when needed: poles alone (rvz simulate's check) do without it

        return np.array([scipy.linalg.expm(self.a * t) @ x0 for t in times])

    def effort(self, x0: Matrix, c: Matrix) -> float:
        """Integral over [0, inf) of (c x)^2 dt, from the Lyapunov equation A'W + WA = -c'c."""
        import scipy.linalg

        w = scipy.linalg.solve_continuous_lyapunov(self.a.T, -np.outer(c, c))
        return float(x0 @ w @ x0)


def consensus_loop(k1: float, k2: float, k3: float, k4: float) -> ClosedLoop:
    a = np.array([[-k1, -k2, 1.0], [-k1, -k2, 0.0], [-k3, 0.0, -k4]])
    return ClosedLoop(a, np.array([k1, k2, 0.0]), np.array([-k3, 0.0, -k4]))


def joint_loop(gain: tuple[tuple[float, float], tuple[float, float]], k_r: float) -> ClosedLoop:
    (k11, k12), (k21, k22) = gain
    a = np.array([[k11, -k_r, 1.0 + k12], [k11, -k_r, k12], [-k21, 0.0, -k22]])
    return ClosedLoop(a, np.array([-k11, k_r, -k12]), np.array([-k21, 0.0, -k22]))


def initial_axes(uav_xy: tuple[float, float], ugv_xy: tuple[float, float],
                 rendezvous_xy: tuple[float, float]) -> list[Matrix]:
    """[e, e_r, pdot_a] at t = 0 for the x and y axes (both vehicles start at rest)."""
    return [np.array([uav_xy[i] - ugv_xy[i], rendezvous_xy[i] - ugv_xy[i], 0.0]) for i in (0, 1)]


def linear_efforts(loop: ClosedLoop, axes: list[Matrix]) -> tuple[float, float]:
    """Eq. (24) over [0, inf) in the linear model: (UGV, UAV), summed over both axes."""
    return (sum(loop.effort(x0, loop.c_ugv) for x0 in axes),
            sum(loop.effort(x0, loop.c_uav) for x0 in axes))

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
    return _correctly_rounded_gain(p, q_diag, r_diag)


def _correctly_rounded_gain(p_start: np.ndarray, q_diag: tuple[float, ...], r_diag: tuple[float, ...]) -> Gain2x2:
    """K = R^-1 B' P with P refined by Newton's method in 60-digit decimal arithmetic from LAPACK's
    solution, then each entry rounded once to float64.

    Why: LAPACK's last bits depend on the BLAS kernel the CPU selects (OpenBLAS's FMA kernels on
    Haswell / Zen round otherwise than the portable ones), which moved the joint runs' efforts in their
    16th digit from one machine to another. The refined gain is the same on every machine (and is the
    exact solution's nearest float64). P = [[p1, p2], [p2, p3]] solves, for A = JOINT_A,
    B R^-1 B' = diag(s1, s2): q1 - s1 p1^2 - s2 p2^2 = 0, p1 - s1 p1 p2 - s2 p2 p3 = 0,
    q2 + 2 p2 - s1 p2^2 - s2 p3^2 = 0.
    """
    from decimal import Decimal, localcontext

    with localcontext() as ctx:
        ctx.prec = 60
        q1, q2 = (Decimal(x) for x in q_diag)
        r1, r2 = (Decimal(x) for x in r_diag)
        s1, s2 = 1 / r1, 1 / r2
        p1, p2, p3 = Decimal(float(p_start[0, 0])), Decimal(float(p_start[0, 1])), Decimal(float(p_start[1, 1]))
        for _ in range(8):  # quadratic convergence from a start within 1e-12: 60 digits in 3 steps
            f = (q1 - s1 * p1 * p1 - s2 * p2 * p2, p1 - s1 * p1 * p2 - s2 * p2 * p3,
                 q2 + 2 * p2 - s1 * p2 * p2 - s2 * p3 * p3)
            jac = ((-2 * s1 * p1, -2 * s2 * p2, Decimal(0)), (1 - s1 * p2, -s1 * p1 - s2 * p3, -s2 * p2),
                   (Decimal(0), 2 - 2 * s1 * p2, -2 * s2 * p3))
            d1, d2, d3 = _solve3(jac, tuple(-x for x in f))
            p1, p2, p3 = p1 + d1, p2 + d2, p3 + d3
        # K = R^-1 B' P with B' = diag(-1, 1)
        return ((float(-p1 / r1), float(-p2 / r1)), (float(p2 / r2), float(p3 / r2)))


def _solve3(m: tuple[tuple, ...], b: tuple) -> tuple:  # type: ignore[type-arg]
    """Cramer's rule for a 3x3 system (exact enough in 60 digits for Newton's steps)."""
    def det(a: tuple[tuple, ...]) -> object:  # type: ignore[type-arg]
        return (a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
                + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]))

    whole = det(m)
    columns = []
    for c in range(3):
        a = tuple(tuple(b[r] if j == c else m[r][j] for j in range(3)) for r in range(3))
        columns.append(det(a) / whole)  # type: ignore[operator]
    return tuple(columns)

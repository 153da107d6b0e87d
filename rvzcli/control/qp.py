"""The safety filter's quadratic program, solved exactly: the point nearest to u_ref in a polyhedron,

    minimise |x - u_ref|^2 over x in R^3   subject to   A[i] . x >= b[i],  i < m,

by Goldfarb and Idnani's dual active-set method (Math. Programming 27, 1983) with the Hessian the
identity: it starts at the unconstrained optimum u_ref, adds the most violated constraint, and
steps in the primal and dual spaces until every constraint holds, dropping a constraint whose
multiplier would turn negative. In R^3 at most three constraints are active at once, so the linear
algebra is a 1x1, 2x2 or 3x3 system, by Cramer's rule. The method ends in finitely many steps with
the exact optimum (up to rounding), or proves the constraints infeasible (a violated constraint
whose normal is a non-negative combination of the active ones' while its bound cannot be met).
Compiled (numba), allocation-free: the rows of A and b are read in place (any array layout), the
active set and multipliers are scalars. Verified against Clarabel on random instances
(tests/test_safety_filter.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FEASIBLE, INFEASIBLE = 0, 1
TOL = 1e-12  # a constraint counts as violated when A x - b < -TOL (1 + |b|)


@njit(cache=True, _nrt=False)
def _dot(A: np.ndarray, i: int, x0: float, x1: float, x2: float) -> float:
    return A[i, 0] * x0 + A[i, 1] * x1 + A[i, 2] * x2


@njit(cache=True, _nrt=False)
def _gram_solve(A: np.ndarray, na: int, a0: int, a1: int, a2: int, p: int) -> tuple[float, float, float]:
    """r = (N^T N)^-1 N^T n_p for the active normals N = (A[a0], A[a1], A[a2])[:na]."""
    if na == 0:
        return 0.0, 0.0, 0.0
    c0 = _dot(A, a0, A[p, 0], A[p, 1], A[p, 2])
    g00 = _dot(A, a0, A[a0, 0], A[a0, 1], A[a0, 2])
    if na == 1:
        return c0 / g00, 0.0, 0.0
    c1 = _dot(A, a1, A[p, 0], A[p, 1], A[p, 2])
    g01 = _dot(A, a0, A[a1, 0], A[a1, 1], A[a1, 2])
    g11 = _dot(A, a1, A[a1, 0], A[a1, 1], A[a1, 2])
    if na == 2:
        det = g00 * g11 - g01 * g01
        return (c0 * g11 - c1 * g01) / det, (g00 * c1 - g01 * c0) / det, 0.0
    c2 = _dot(A, a2, A[p, 0], A[p, 1], A[p, 2])
    g02 = _dot(A, a0, A[a2, 0], A[a2, 1], A[a2, 2])
    g12 = _dot(A, a1, A[a2, 0], A[a2, 1], A[a2, 2])
    g22 = _dot(A, a2, A[a2, 0], A[a2, 1], A[a2, 2])
    m00, m01, m02 = g11 * g22 - g12 * g12, g02 * g12 - g01 * g22, g01 * g12 - g02 * g11
    det = g00 * m00 + g01 * m01 + g02 * m02
    r0 = (c0 * m00 + c1 * m01 + c2 * m02) / det
    r1 = (c0 * m01 + c1 * (g00 * g22 - g02 * g02) + c2 * (g01 * g02 - g00 * g12)) / det
    r2 = (c0 * m02 + c1 * (g01 * g02 - g00 * g12) + c2 * (g00 * g11 - g01 * g01)) / det
    return r0, r1, r2


@njit(cache=True, _nrt=False)
def _most_violated(A: np.ndarray, b: np.ndarray, m: int, x0: float, x1: float, x2: float) -> int:
    worst, p = 0.0, -1
    for i in range(m):
        s = _dot(A, i, x0, x1, x2) - b[i]
        if s < -TOL * (1.0 + abs(b[i])) and s < worst:
            worst, p = s, i
    return p


@njit(cache=True, _nrt=False)
def project(A: np.ndarray, b: np.ndarray, m: int, u0: float, u1: float,
            u2: float) -> tuple[int, float, float, float, int]:
    """(FEASIBLE or INFEASIBLE, the minimiser x0, x1, x2, the number of active constraints) of
    |x - u|^2 subject to A[i] . x >= b[i] for i < m (A: m x 3 rows, b: m)."""
    x0, x1, x2 = u0, u1, u2
    na, a0, a1, a2 = 0, -1, -1, -1
    l0 = l1 = l2 = 0.0
    for _ in range(8 * m + 16):
        p = _most_violated(A, b, m, x0, x1, x2)
        if p < 0:
            return FEASIBLE, x0, x1, x2, na
        lp = 0.0
        added = False
        for _ in range(4):  # at most three drops before p is added
            r0, r1, r2 = _gram_solve(A, na, a0, a1, a2, p)
            z0 = A[p, 0] - (r0 * A[a0, 0] if na > 0 else 0.0) - (r1 * A[a1, 0] if na > 1 else 0.0) \
                - (r2 * A[a2, 0] if na > 2 else 0.0)
            z1 = A[p, 1] - (r0 * A[a0, 1] if na > 0 else 0.0) - (r1 * A[a1, 1] if na > 1 else 0.0) \
                - (r2 * A[a2, 1] if na > 2 else 0.0)
            z2 = A[p, 2] - (r0 * A[a0, 2] if na > 0 else 0.0) - (r1 * A[a1, 2] if na > 1 else 0.0) \
                - (r2 * A[a2, 2] if na > 2 else 0.0)
            nn = A[p, 0] * A[p, 0] + A[p, 1] * A[p, 1] + A[p, 2] * A[p, 2]
            zz = z0 * z0 + z1 * z1 + z2 * z2
            t1, drop = math.inf, -1  # the largest dual step keeping the multipliers >= 0
            if na > 0 and r0 > 0.0 and l0 / r0 < t1:
                t1, drop = l0 / r0, 0
            if na > 1 and r1 > 0.0 and l1 / r1 < t1:
                t1, drop = l1 / r1, 1
            if na > 2 and r2 > 0.0 and l2 / r2 < t1:
                t1, drop = l2 / r2, 2
            full = zz > 1e-18 * nn
            t2 = -(_dot(A, p, x0, x1, x2) - b[p]) / zz if full else math.inf
            t = min(t1, t2)
            if t == math.inf:
                return INFEASIBLE, x0, x1, x2, na
            if full:
                x0, x1, x2 = x0 + t * z0, x1 + t * z1, x2 + t * z2
            l0, l1, l2 = l0 - t * r0, l1 - t * r1, l2 - t * r2
            lp += t
            if full and t2 <= t1:
                if na == 0:
                    a0, l0 = p, lp
                elif na == 1:
                    a1, l1 = p, lp
                else:
                    a2, l2 = p, lp
                na += 1
                added = True
                break
            if drop == 0:  # drop it: the later ones move up
                a0, a1, a2, l0, l1, l2 = a1, a2, -1, l1, l2, 0.0
            elif drop == 1:
                a1, a2, l1, l2 = a2, -1, l2, 0.0
            else:
                a2, l2 = -1, 0.0
            na -= 1
        if not added:
            return INFEASIBLE, x0, x1, x2, na
    return INFEASIBLE, x0, x1, x2, na

"""The control-barrier-function safety filter ([avoidance] method = "cbf" / "virtual_force+cbf").

For every obstacle, h = d - margin, d the signed distance from the vehicle to the obstacle's surface
(rvzcli.core.shapes) and n its unit gradient; the obstacle moves with its constant velocity v_o.
The filter replaces the command u_ref by the u nearest to it (least squares) that keeps every h >= 0:

- UGV, a single integrator (its autopilot makes the tracked point follow the commanded velocity u,
  exactly when x0 = x_ICR): the first-order CBF  dh/dt = n . (u - v_o) >= -alpha h  (n, u planar, the
  UGV at z = 0), alpha = cbf_ugv_gain_1_s.
- UAV, a double integrator (the commanded acceleration a): the exponential CBF of relative degree 2,
  d2h/dt2 + (alpha_1 + alpha_2) dh/dt + alpha_1 alpha_2 h >= 0, with dh/dt = n . (v - v_o) and
  d2h/dt2 >= n . a (the dropped term (v - v_o)^T Hess(d) (v - v_o) is >= 0 because the distance to a
  convex shape is convex: the filter's constraint is sufficient), i.e.
  n . a >= -(alpha_1 + alpha_2) n . (v - v_o) - alpha_1 alpha_2 h.

The constraints are linear in u, so the filter is a QP (rvzcli.control.qp, exact). It acts on what
the controller knows: its vehicle's position and velocity from LOCAL_POSITION_NED, and the obstacles.
When the QP is infeasible the vehicle brakes: the UGV stops (u = 0), the UAV a = -k v (k =
cbf_brake_1_s), and the command is marked INFEASIBLE. Each obstacle row's CBF columns hold its
constraint while a command is filtered (scratch: the next command overwrites them).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rvzcli.control.qp import FEASIBLE, project
from rvzcli.core.shapes import surface
from rvzcli.core.shapes.row import ObstacleColumns as C

UNCHANGED, CHANGED, INFEASIBLE = 0.0, 1.0, 2.0  # what the filter did to a command (Command.filter)
VIRTUAL_FORCE, CBF, VIRTUAL_FORCE_CBF = 0.0, 1.0, 2.0  # [avoidance] method, as the params row holds it


@njit(cache=True, _nrt=False)
def ugv_constraints(x: float, y: float, obstacles: np.ndarray, margin_m: float, alpha: float) -> None:
    """Each obstacle's row of A (cbf_ax, cbf_ay, cbf_az) and b (cbf_b) for the UGV at (x, y, 0)."""
    for i in range(obstacles.shape[0]):
        row = obstacles[i]
        d, nx, ny, _ = surface.distance(row, x, y, 0.0)
        row[C.cbf_ax], row[C.cbf_ay], row[C.cbf_az] = nx, ny, 0.0
        row[C.cbf_b] = -alpha * (d - margin_m) + nx * row[C.vx_m_s] + ny * row[C.vy_m_s]


@njit(cache=True, _nrt=False)
def uav_constraints(x: float, y: float, z: float, vx: float, vy: float, vz: float, obstacles: np.ndarray,
                    margin_m: float, alpha_1: float, alpha_2: float) -> None:
    """Each obstacle's row of A and b for the UAV at (x, y, z) [m] moving at (vx, vy, vz) [m/s]."""
    for i in range(obstacles.shape[0]):
        row = obstacles[i]
        d, nx, ny, nz = surface.distance(row, x, y, z)
        hdot = nx * (vx - row[C.vx_m_s]) + ny * (vy - row[C.vy_m_s]) + nz * (vz - row[C.vz_m_s])
        row[C.cbf_ax], row[C.cbf_ay], row[C.cbf_az] = nx, ny, nz
        row[C.cbf_b] = -(alpha_1 + alpha_2) * hdot - alpha_1 * alpha_2 * (d - margin_m)


@njit(cache=True, _nrt=False)
def solve(obstacles: np.ndarray, u0: float, u1: float, u2: float) -> tuple[int, float, float, float]:
    """The QP over the constraints the rows hold: (FEASIBLE or INFEASIBLE, u)."""
    status, x0, x1, x2, _ = project(obstacles[:, C.cbf_ax:C.cbf_az + 1], obstacles[:, C.cbf_b],
                                    obstacles.shape[0], u0, u1, u2)
    return status, x0, x1, x2


@njit(cache=True, _nrt=False)
def filter_ugv(x: float, y: float, obstacles: np.ndarray, margin_m: float, alpha: float,
               u0: float, u1: float) -> tuple[float, float, float]:
    """(u_x, u_y [m/s], what the filter did) for the UGV at (x, y) commanded u_ref = (u0, u1)."""
    if obstacles.shape[0] == 0:
        return u0, u1, UNCHANGED
    ugv_constraints(x, y, obstacles, margin_m, alpha)
    status, x0, x1, _ = solve(obstacles, u0, u1, 0.0)
    if status != FEASIBLE:
        return 0.0, 0.0, INFEASIBLE
    return x0, x1, (UNCHANGED if x0 == u0 and x1 == u1 else CHANGED)


@njit(cache=True, _nrt=False)
def filter_uav(x: float, y: float, z: float, vx: float, vy: float, vz: float, obstacles: np.ndarray,
               margin_m: float, alpha_1: float, alpha_2: float, brake_1_s: float, u0: float, u1: float,
               u2: float) -> tuple[float, float, float, float]:
    """(a_x, a_y, a_z [m/s^2], what the filter did) for the UAV commanded a_ref = (u0, u1, u2)."""
    if obstacles.shape[0] == 0:
        return u0, u1, u2, UNCHANGED
    uav_constraints(x, y, z, vx, vy, vz, obstacles, margin_m, alpha_1, alpha_2)
    status, x0, x1, x2 = solve(obstacles, u0, u1, u2)
    if status != FEASIBLE:
        return -brake_1_s * vx, -brake_1_s * vy, -brake_1_s * vz, INFEASIBLE
    return x0, x1, x2, (UNCHANGED if x0 == u0 and x1 == u1 and x2 == u2 else CHANGED)

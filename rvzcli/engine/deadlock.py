"""Deadlock detection ([sim] stuck_after_s): a vehicle nearly stopped away from its goal.

A vehicle is "nearly stopped" while it stays within stuck_radius_m (3-D) of an anchor point: the
anchor moves to the vehicle whenever it leaves that ball, and the anchor's time restarts then (an
oscillation in place, the virtual force's chattering in a local minimum, counts as stopped). It is
"away from its goal" while the horizontal distance to the goal exceeds stuck_goal_distance_m: the
UGV's goal is its rendezvous point p_r, the UAV's its UGV (the UGV's position). Near its goal the
anchor's time restarts too. A vehicle whose anchor time is stuck_after_s old ends the run: stuck.
Positions are the true plant states (as the other termination checks), paper frame.
"""

from __future__ import annotations

import math

from numba import njit

from rvzcli.core.numerics import hypot2
from rvzcli.engine.layout import Globals, PairFloats, PairInts
from rvzcli.onboard.state import VehicleFloats

AX, AY, AZ, AS = (VehicleFloats.stuck_anchor_x, VehicleFloats.stuck_anchor_y, VehicleFloats.stuck_anchor_z,
                  VehicleFloats.stuck_anchor_s)


@njit(cache=True, _nrt=False)
def stuck_vehicle(w, t: float) -> int:  # type: ignore[no-untyped-def]
    """The first vehicle (index) that has been stuck for stuck_after_s at time t [s], or -1."""
    g, vf, pi, pf = w.g, w.vf, w.pi, w.pf
    for p in range(pi.shape[0]):
        if pi[p, PairInts.landed] != 0:
            continue
        a, u = pi[p, PairInts.uav], pi[p, PairInts.ugv]
        gx, gy = vf[u, 0], vf[u, 1]
        if watch(vf[a], vf[a, 0], vf[a, 2], vf[a, 4], hypot2(vf[a, 0] - gx, vf[a, 2] - gy), t, g):
            return a
        goal = hypot2(gx - pf[p, PairFloats.rendezvous_x_m], gy - pf[p, PairFloats.rendezvous_y_m])
        if watch(vf[u], gx, gy, 0.0, goal, t, g):
            return u
    return -1


@njit(cache=True, _nrt=False)
def watch(row, x: float, y: float, z: float, goal_m: float, t: float, g) -> bool:  # type: ignore[no-untyped-def]
    """Update one vehicle's anchor (its row of w.vf) at position (x, y, z) [m], goal_m [m] from its
    goal; whether it is stuck."""
    dx, dy, dz = x - row[AX], y - row[AY], z - row[AZ]
    r = g[Globals.stuck_radius_m]
    if math.isnan(row[AS]) or dx * dx + dy * dy + dz * dz > r * r or goal_m <= g[Globals.stuck_goal_distance_m]:
        row[AX], row[AY], row[AZ], row[AS] = x, y, z, t
        return False
    return t - row[AS] >= g[Globals.stuck_after_s]

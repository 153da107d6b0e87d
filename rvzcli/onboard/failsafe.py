"""What an autopilot does when its setpoints stop: after `[link] lost_link_timeout_s` without an
obeyed setpoint it holds, the UAV braking to a hover (virtual acceleration -k v, k =
`[link] lost_link_brake_1_s`, recomputed from its own state every link tick) and the UGV stopping
(zero velocity). The first setpoint obeyed again ends the hold. It acts in every mode; an in-process
controller answers every tick, so there it never fires unless the controller stops commanding.
A px4 / ardupilot vehicle also holds whenever it is not armed in OFFBOARD / GUIDED
(rvzcli.onboard.flight_modes); PX4's offboard loss is its mode change to hold.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rvzcli.models.quadrotor import State
from rvzcli.onboard import flight_modes
from rvzcli.onboard.state import KIND_UAV, VehicleFloats, VehicleInts

SP = VehicleFloats.setpoint_x


@njit(cache=True, _nrt=False)
def update(vf: np.ndarray, vi: np.ndarray, time_s: float, timeout_s: float, brake_1_s: float) -> None:
    """One vehicle, once per link tick after the setpoints of the tick arrived."""
    autopilot = vi[VehicleInts.autopilot]
    if autopilot != flight_modes.GENERIC and flight_modes.update(vf, vi, time_s, timeout_s):
        hold_setpoint(vf, vi, brake_1_s)
        return
    if autopilot == flight_modes.PX4:  # following: PX4's offboard loss is the mode change above
        return
    if vi[VehicleInts.accepted] != vi[VehicleInts.accepted_seen]:
        vi[VehicleInts.accepted_seen] = vi[VehicleInts.accepted]
        vf[VehicleFloats.heard_s] = time_s
        if vi[VehicleInts.holding] != 0:
            vi[VehicleInts.holding] = 0
            vf[VehicleFloats.held_s] += time_s - vf[VehicleFloats.hold_start_s]
        return
    if vi[VehicleInts.holding] == 0 and time_s - vf[VehicleFloats.heard_s] < timeout_s - 1e-9:
        return
    if vi[VehicleInts.holding] == 0:
        vi[VehicleInts.holding] = 1
        vi[VehicleInts.holds] += 1
        vf[VehicleFloats.hold_start_s] = time_s
        if math.isnan(vf[VehicleFloats.first_hold_s]):
            vf[VehicleFloats.first_hold_s] = time_s
    hold_setpoint(vf, vi, brake_1_s)


@njit(cache=True, _nrt=False)
def hold_setpoint(vf: np.ndarray, vi: np.ndarray, brake_1_s: float) -> None:
    """What a holding vehicle follows: the UAV brakes to a hover (a = -k v), the UGV stops."""
    if vi[VehicleInts.kind] == KIND_UAV:
        vf[SP] = -brake_1_s * vf[State.xd]
        vf[SP + 1] = -brake_1_s * vf[State.yd]
        vf[SP + 2] = -brake_1_s * vf[State.zd]
    else:
        vf[SP] = vf[SP + 1] = vf[SP + 2] = 0.0

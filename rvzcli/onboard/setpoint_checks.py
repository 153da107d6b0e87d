"""What a vehicle's autopilot checks before it obeys a SET_POSITION_TARGET_LOCAL_NED addressed to it,
in this order (the reason codes index rvzcli.engine.layout.REFUSAL_REASONS, from 1; 0 = obey):

1-3 the MAVLink 2 signature, when signing is required (the verdict comes from the link: unsigned,
    bad signature, replayed signature); 4 a source system that is not one of its controllers;
5 a frame other than MAV_FRAME_LOCAL_NED; 6 a type_mask other than the one its kind takes;
7 a non-finite value; 8 time_boot_ms ahead of the vehicle's latest telemetry; 9 not newer than the
setpoint it obeyed last. (A setpoint answering older telemetry than the latest is obeyed, and counted
late by the caller.)
"""

from __future__ import annotations

import math

from numba import njit

OBEY, UNKNOWN_SOURCE, FRAME, TYPE_MASK, NON_FINITE, AHEAD, OUT_OF_ORDER = 0, 4, 5, 6, 7, 8, 9


@njit(cache=True, _nrt=False)
def refusal(signature_verdict: int, source_allowed: bool, frame: int, expected_frame: int, type_mask: int,
            expected_mask: int, x: float, y: float, z: float, stamp_ms: int, clock_ms: int,
            last_ms: int) -> int:
    """Why the vehicle refuses this setpoint (a reason code), or OBEY. clock_ms / last_ms: -1 none yet."""
    if signature_verdict != 0:
        return signature_verdict
    if not source_allowed:
        return UNKNOWN_SOURCE
    if frame != expected_frame:
        return FRAME
    if type_mask != expected_mask:
        return TYPE_MASK
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return NON_FINITE
    if clock_ms >= 0 and stamp_ms > clock_ms:
        return AHEAD
    if last_ms >= 0 and stamp_ms <= last_ms:
        return OUT_OF_ORDER
    return OBEY

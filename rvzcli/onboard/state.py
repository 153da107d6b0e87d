"""A vehicle's onboard state as the engine holds it: one row of `VehicleFloats` (the plant state in
its first STATE_COLUMNS columns, then the autopilot's setpoint, the link's bookkeeping and the
metrics) and one of `VehicleInts` per vehicle."""

from __future__ import annotations

from rvzcli.core.layout import end, layout

STATE_COLUMNS = 12  # the largest plant state (the quadrotor's); a UGV uses the first few
KIND_UAV, KIND_UGV = 0, 1

REFUSAL_REASONS = ("unsigned", "bad signature", "replayed signature", "unknown source", "unsupported frame",
                   "unsupported type_mask", "non-finite value", "stamped ahead of the vehicle", "out of order")
"""Every reason a vehicle refuses a setpoint addressed to it, in the order they are checked."""

VehicleFloats = layout("VehicleFloats", [
    "setpoint_x", "setpoint_y", "setpoint_z",  # what the autopilot follows (paper frame): obeyed or the hold
    "feedback_x", "feedback_y", "feedback_z",  # the in-process controller's own term for it (float64)
    "avoidance_x", "avoidance_y", "avoidance_z",  # ... and the virtual force it added
    "effort_controller", "effort_total", "distance_m",  # eq. (24) readings and path length
    "landing_time_s",  # UAV: when it landed on its UGV (NaN: not yet)
    "heard_s", "hold_start_s", "held_s", "first_hold_s",  # lost-link failsafe bookkeeping
    "stream_last_s", "stream_prev_s",  # rvzcli.onboard.flight_modes: arrival of the latest two setpoints (NaN: none)
], start=STATE_COLUMNS)
VEHICLE_FLOATS = end(VehicleFloats)

VehicleInts = layout("VehicleInts", [
    "kind", "system_id", "pair", "mav_type", "type_mask", "seq",
    "clock_ms", "last_setpoint_ms",  # -1: none yet
    "accepted", "late", "accepted_seen",
    *(f"refused_{i}" for i in range(len(REFUSAL_REASONS))),
    "commanded",  # 1 once an in-process controller commanded it
    "external",  # 1: no in-process controller: its setpoints come from beyond the process
    "has_setpoint", "holding", "holds",
    # rvzcli.onboard.flight_modes: which autopilot it imitates, its MAV_AUTOPILOT, armed, its mode, landed
    # state, whether its pre-arm checks pass, and setpoints taken while not following them
    "autopilot", "mav_autopilot", "armed", "mode", "landed_state", "prearm_ok", "ignored",
])
VEHICLE_INTS = end(VehicleInts)
REFUSED_FIRST = VehicleInts.refused_0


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
    "limited_0_s", "limited_1_s", "limited_2_s",  # time each actuator limit was active (rvzcli.onboard.limits)
    "reported_x", "reported_y", "reported_z", "reported_vx", "reported_vy", "reported_vz",  # LOCAL_POSITION_NED's
    "bias_x", "bias_y", "bias_z", "bias_vx", "bias_vy", "bias_vz",  # the sensors' drifting bias (paper frame)
    "stuck_anchor_x", "stuck_anchor_y", "stuck_anchor_z", "stuck_anchor_s",  # deadlock detection (engine.deadlock)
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
    "sensor_key",  # the key of its sensors' random stream (rvzcli.core.rng), from [sim] seed
    "filtered", "filter_infeasible",  # link ticks whose command the safety filter changed / found infeasible
])
VEHICLE_INTS = end(VehicleInts)
REFUSED_FIRST = VehicleInts.refused_0


Sensors = layout("SensorParams", [
    "position_noise_x_m", "position_noise_y_m", "position_noise_z_m",
    "velocity_noise_x_m_s", "velocity_noise_y_m_s", "velocity_noise_z_m_s",
    "position_walk_m_sqrt_s", "velocity_walk_m_s_sqrt_s", "tick_s",
])
"""[sensors] as the engine holds it (rvzcli.onboard.sensors): noise per axis, the bias walks, the tick."""
SENSORS_SIZE = end(Sensors)

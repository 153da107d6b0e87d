"""The engine's state, declared once: the columns of its per-vehicle, per-controller, per-pair and
global arrays. Every array is plain numpy (float64 or int64), so the compiled loop, the Python driver
and the tests read the same memory by the same names.
"""

from __future__ import annotations

from rvzcli.core.layout import end, layout
from rvzcli.models.dryden import FILTER_SIZE, GUST_STATES
from rvzcli.onboard.state import SENSORS_SIZE

ControllerInts = layout("ControllerInts", [
    "role", "system_id", "component", "pair", "seq", "n_heard", "n_commands", "descends", "announced",
    "first_descent", "descents", "memory_block",  # a role that descends: the pairs first .. first + descents - 1,
    # the descent memory of the k-th of them at memory[k * memory_block:]
])
CONTROLLER_INTS = end(ControllerInts)

PairInts = layout("PairInts", ["uav", "ugv", "landed", "announced"])  # announced: its descent's STATUSTEXT sent
PairFloats = layout("PairFloats", ["rendezvous_x_m", "rendezvous_y_m", "landing_time_s",
                                   "slot_x_m", "slot_y_m",  # rendezvous: its UGV's p_r + d_j; slot: its deck slot
                                   "deck_dx_m", "deck_dy_m"])  # once landed: where on the deck it sits

Globals = layout("Globals", [
    "step_s", "tick_s", "landing_altitude_m", "landing_altitude_tolerance_m", "landing_position_tolerance_m",
    "divergence_distance_m", "lost_link_timeout_s", "lost_link_brake_1_s", "home_altitude_m", "two", "end_s",
    "largest_radius_m",  # of the obstacles (which of them can be near a vehicle)
    "vehicle_radius_m",  # [avoidance] vehicle_radius_m: two bodies touch within twice this
    "wind_x_m_s", "wind_y_m_s", "wind_z_m_s", "gust_cos", "gust_sin",  # [wind]: steady, the gusts' u axis
    *(f"gust_filter_{i}" for i in range(3 * FILTER_SIZE)),  # rvzcli.models.wind Filter rows, u, v, w
    *(f"gust_state_{i}" for i in range(3 * GUST_STATES)),  # the filters' states
    *(f"sensors_{i}" for i in range(SENSORS_SIZE)),  # rvzcli.onboard.sensors.Sensors
    "stuck_after_s", "stuck_radius_m", "stuck_goal_distance_m",  # deadlock detection; stuck_after_s 0: off
])
GlobalInts = layout("GlobalInts", [
    "substeps", "heartbeat_every", "epoch_us", "write_tlog", "has_home",
    "termination", "who", "obstacle",  # why the run ended, the vehicle and obstacle it concerns
    "other",  # the second vehicle of a collision between two vehicles (obstacle -1), else -1
    "packets", "decode_errors", "unknown_target", "unrepresentable",
    "tlog_bytes", "tlog_records", "rows", "keep_rows",  # keep_rows 0: no timeseries (a metrics-only run)
    "vehicle_component", "controller_component", "controller_mav_type", "vehicle_autopilot",
    "controller_autopilot", "vehicle_base_mode", "state_active", "mavlink_version", "frame", "severity",
    "text_length",
    "has_wind", "wind_key", "has_sensors",  # [wind], its random stream (rvzcli.core.rng); [sensors]
    "moving_obstacles",  # 1: some obstacle moves (rvzcli.core.shapes.row.place at every step)
])
GLOBAL_INTS = end(GlobalInts)
TEXT_CAPACITY = 50  # STATUSTEXT carries 50 bytes

RUNNING, LANDED, COLLISION, DIVERGED = 0, 1, 2, 3
STUCK = 5  # rvzcli.engine.deadlock
CONTROLLER_LOST = 4  # set by a lock-step live link (rvzcli.live.lockstep), never by the compiled rules
ROW_COLUMNS = 21 + 14  # timeseries: rvzcli.engine.results.TIMESERIES_COLUMNS, then SENSOR_COLUMNS, WIND_COLUMNS
GUST_FILTER, GUST_STATE, SENSORS = Globals.gust_filter_0, Globals.gust_state_0, Globals.sensors_0

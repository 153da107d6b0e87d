"""Arming and flight modes, as PX4 and ArduPilot have them (`[uav] autopilot`, `[ugv] autopilot`).

A "generic" vehicle (the default) is what rvz always had: armed, following every setpoint it
accepts, its HEARTBEAT fixed. A "px4" or "ardupilot" vehicle keeps, in its row of the world
(rvzcli.onboard.state: `armed`, `mode`, `landed_state`, `prearm_ok`, the latest setpoints' arrival),
the state its autopilot would, and follows setpoints only while armed and in OFFBOARD (PX4) or
GUIDED (ArduPilot); otherwise it holds (rvzcli.onboard.failsafe: the UAV brakes to a hover, the UGV
stops). Two modes exist on board: FOLLOW (OFFBOARD / GUIDED) and HOLD (PX4 AUTO.LOITER, ArduPilot
copter LOITER, rover HOLD); a vehicle starts in HOLD, the airborne UAV armed, the UGV disarmed.

- MAV_CMD_COMPONENT_ARM_DISARM: arming is accepted when the pre-arm checks pass (`prearm_ok`, 1
  unless a test makes it fail: MAV_RESULT_DENIED); disarming a UAV in the air is DENIED, as both
  autopilots do, even forced (its motors would stop in flight).
- MAV_CMD_DO_SET_MODE (param1 with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the custom mode or
  PX4's main mode, param3 PX4's sub mode) and the SET_MODE message: OFFBOARD is accepted only while
  setpoints stream faster than 2 Hz (PX4's rule: two setpoints less than 0.5 s apart, the latest
  less than 0.5 s old), else DENIED; GUIDED needs no stream (ArduPilot's rule). Any mode rvz's
  vehicles do not have (POSCTL, MISSION, AUTO, ...) is MAV_RESULT_UNSUPPORTED.
- offboard loss: a PX4 vehicle in OFFBOARD whose setpoints stop for `[link] lost_link_timeout_s`
  (PX4's COM_OF_LOSS_T) switches to HOLD and stays there until it is switched back; an ArduPilot
  vehicle stays in GUIDED and holds until the next setpoint (its guided-mode timeout): the generic
  lost-link hold.
- touchdown on the UGV: the UAV reports landed (MAV_LANDED_STATE_ON_GROUND) and disarms (PX4's
  auto-disarm; ArduPilot's LAND does the same).

HEARTBEAT: autopilot MAV_AUTOPILOT_PX4 / _ARDUPILOTMEGA, base_mode CUSTOM_MODE_ENABLED (plus the
flags PX4 or ArduPilot set for that mode, plus SAFETY_ARMED while armed), custom_mode (PX4: main
mode << 16 | sub mode << 24), system_status ACTIVE armed, STANDBY disarmed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as M

from rvzcli.onboard.state import KIND_UAV, VehicleFloats, VehicleInts

GENERIC, PX4, ARDUPILOT = 0, 1, 2
AUTOPILOT_NAMES = ("generic", "px4", "ardupilot")
FOLLOW, HOLD = 0, 1  # the modes on board: OFFBOARD / GUIDED, and hold

MAV_AUTOPILOT = {PX4: M.MAV_AUTOPILOT_PX4, ARDUPILOT: M.MAV_AUTOPILOT_ARDUPILOTMEGA}
ACCEPTED, DENIED, UNSUPPORTED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
CMD_ARM, CMD_SET_MODE = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE
IN_AIR, ON_GROUND = M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_ON_GROUND
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED_FLAG = M.MAV_MODE_FLAG_SAFETY_ARMED
AUTO_FLAGS = M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
GUIDED_FLAGS = M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
ACTIVE, STANDBY = M.MAV_STATE_ACTIVE, M.MAV_STATE_STANDBY

# PX4 (px4_custom_mode.h): main modes and AUTO's sub modes
PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD, PX4_SUB_LOITER = 4, 6, 3
# ArduPilot custom modes: copter GUIDED 4, LOITER 5; rover GUIDED 15, HOLD 4
APM_COPTER_GUIDED, APM_COPTER_LOITER, APM_ROVER_GUIDED, APM_ROVER_HOLD = 4, 5, 15, 4
STREAM_PERIOD_S = 0.5  # PX4 accepts OFFBOARD only while setpoints arrive faster than 2 Hz
YAW_BITS = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


def initial_row(vf: np.ndarray, vi: np.ndarray, kind: int, autopilot: int, generic_mav_autopilot: int) -> None:
    """A vehicle's flight state at the start: generic armed and following; px4 / ardupilot in HOLD,
    the (airborne) UAV armed and in the air, the UGV disarmed on the ground."""
    vi[VehicleInts.autopilot], vi[VehicleInts.prearm_ok] = autopilot, 1
    vi[VehicleInts.mav_autopilot] = MAV_AUTOPILOT.get(autopilot, generic_mav_autopilot)
    flying = kind == KIND_UAV
    vi[VehicleInts.armed] = 1 if autopilot == GENERIC or flying else 0
    vi[VehicleInts.mode] = FOLLOW if autopilot == GENERIC else HOLD
    vi[VehicleInts.landed_state] = IN_AIR if flying else ON_GROUND
    vf[VehicleFloats.stream_last_s] = vf[VehicleFloats.stream_prev_s] = math.nan


@njit(cache=True, _nrt=False)
def follows(vi: np.ndarray) -> bool:
    """Whether the vehicle follows the setpoints it accepts (armed, in OFFBOARD / GUIDED)."""
    return vi[VehicleInts.armed] != 0 and vi[VehicleInts.mode] == FOLLOW


@njit(cache=True, _nrt=False)
def custom_mode(vi: np.ndarray) -> int:
    """HEARTBEAT.custom_mode of the vehicle's mode."""
    follow = vi[VehicleInts.mode] == FOLLOW
    if vi[VehicleInts.autopilot] == PX4:
        return PX4_MAIN_OFFBOARD << 16 if follow else PX4_MAIN_AUTO << 16 | PX4_SUB_LOITER << 24
    if vi[VehicleInts.kind] == KIND_UAV:
        return APM_COPTER_GUIDED if follow else APM_COPTER_LOITER
    return APM_ROVER_GUIDED if follow else APM_ROVER_HOLD


@njit(cache=True, _nrt=False)
def heartbeat_fields(vi: np.ndarray, generic_base_mode: int, generic_status: int) -> tuple:
    """(autopilot, base_mode, custom_mode, system_status) of the vehicle's HEARTBEAT."""
    if vi[VehicleInts.autopilot] == GENERIC:
        return vi[VehicleInts.mav_autopilot], generic_base_mode, 0, generic_status
    armed = vi[VehicleInts.armed] != 0
    flags = AUTO_FLAGS if vi[VehicleInts.autopilot] == PX4 else GUIDED_FLAGS
    base = CUSTOM | flags | (ARMED_FLAG if armed else 0)
    return vi[VehicleInts.mav_autopilot], base, custom_mode(vi), ACTIVE if armed else STANDBY


@njit(cache=True, _nrt=False)
def note_setpoint(vf: np.ndarray, vi: np.ndarray, time_s: float) -> None:
    """An accepted setpoint arrived at time_s: the stream PX4's OFFBOARD rule looks at."""
    vf[VehicleFloats.stream_prev_s] = vf[VehicleFloats.stream_last_s]
    vf[VehicleFloats.stream_last_s] = time_s
    if not follows(vi):
        vi[VehicleInts.ignored] += 1


@njit(cache=True, _nrt=False)
def streaming(vf: np.ndarray, time_s: float) -> bool:
    """Whether setpoints stream faster than 2 Hz at time_s (False before the second one)."""
    last, prev = vf[VehicleFloats.stream_last_s], vf[VehicleFloats.stream_prev_s]
    if math.isnan(prev):
        return False
    return time_s - last < STREAM_PERIOD_S and last - prev < STREAM_PERIOD_S


@njit(cache=True, _nrt=False)
def arm(vi: np.ndarray, on: bool) -> int:
    """MAV_CMD_COMPONENT_ARM_DISARM: the MAV_RESULT."""
    if on:
        if vi[VehicleInts.prearm_ok] == 0:
            return DENIED
        vi[VehicleInts.armed] = 1
        return ACCEPTED
    if vi[VehicleInts.kind] == KIND_UAV and vi[VehicleInts.landed_state] == IN_AIR:
        return DENIED
    vi[VehicleInts.armed] = 0
    return ACCEPTED


@njit(cache=True, _nrt=False)
def wanted_mode(vi: np.ndarray, main: int, sub: int) -> int:
    """The mode on board a custom mode names (PX4: main and sub mode; ArduPilot: main), or -1."""
    if vi[VehicleInts.autopilot] == PX4:
        if main == PX4_MAIN_OFFBOARD:
            return FOLLOW
        return HOLD if main == PX4_MAIN_AUTO and sub == PX4_SUB_LOITER else -1
    uav = vi[VehicleInts.kind] == KIND_UAV
    if main == (APM_COPTER_GUIDED if uav else APM_ROVER_GUIDED):
        return FOLLOW
    return HOLD if main == (APM_COPTER_LOITER if uav else APM_ROVER_HOLD) else -1


@njit(cache=True, _nrt=False)
def set_mode(vf: np.ndarray, vi: np.ndarray, time_s: float, base_mode: int, main: int, sub: int) -> int:
    """MAV_CMD_DO_SET_MODE / SET_MODE: the MAV_RESULT; the mode changes only if ACCEPTED."""
    if base_mode & CUSTOM == 0:
        return UNSUPPORTED  # the standard MAV_MODE values name no mode these autopilots have
    mode = wanted_mode(vi, main, sub)
    if mode < 0:
        return UNSUPPORTED
    if mode == FOLLOW and vi[VehicleInts.autopilot] == PX4 and not streaming(vf, time_s):
        return DENIED
    if mode == FOLLOW and vi[VehicleInts.holding] != 0:  # back from an offboard-loss hold
        vi[VehicleInts.holding] = 0
        vf[VehicleFloats.held_s] += time_s - vf[VehicleFloats.hold_start_s]
    vi[VehicleInts.mode] = mode
    return ACCEPTED


@njit(cache=True, _nrt=False)
def command(vf: np.ndarray, vi: np.ndarray, time_s: float, cmd: int, p1: float, p2: float, p3: float) -> int:
    """A COMMAND_LONG / COMMAND_INT of the flight state: its MAV_RESULT (UNSUPPORTED: not one)."""
    if vi[VehicleInts.autopilot] == GENERIC:
        return UNSUPPORTED
    if cmd == CMD_ARM:
        return arm(vi, p1 > 0.5)
    if cmd == CMD_SET_MODE:
        if not (math.isfinite(p1) and math.isfinite(p2) and math.isfinite(p3)):
            return DENIED
        return set_mode(vf, vi, time_s, int(p1), int(p2), int(p3))
    return UNSUPPORTED


@njit(cache=True, _nrt=False)
def update(vf: np.ndarray, vi: np.ndarray, time_s: float, timeout_s: float) -> bool:
    """Once per link tick (rvzcli.onboard.failsafe): PX4's offboard loss; whether the vehicle must
    hold now (not armed, or not in OFFBOARD / GUIDED). Generic vehicles never do here."""
    if vi[VehicleInts.autopilot] != PX4 or vi[VehicleInts.mode] != FOLLOW:
        return not follows(vi)
    last = vf[VehicleFloats.stream_last_s]
    if not math.isnan(last) and time_s - last < timeout_s - 1e-9:
        return not follows(vi)
    vi[VehicleInts.mode] = HOLD  # offboard lost (or never streamed): PX4 switches to AUTO.LOITER
    vi[VehicleInts.holding] = 1
    vi[VehicleInts.holds] += 1
    vf[VehicleFloats.hold_start_s] = time_s
    if math.isnan(vf[VehicleFloats.first_hold_s]):
        vf[VehicleFloats.first_hold_s] = time_s
    return True


@njit(cache=True, _nrt=False)
def touched_down(vi: np.ndarray) -> None:
    """The UAV has landed on its UGV: it reports landed and (px4 / ardupilot) disarms."""
    if vi[VehicleInts.autopilot] != GENERIC:
        vi[VehicleInts.landed_state] = ON_GROUND
        vi[VehicleInts.armed] = 0

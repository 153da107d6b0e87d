"""The paper's signals, extracted from a tlog alone: what `rvz plot` draws.

From the log: each vehicle's LOCAL_POSITION_NED (converted to the paper frame by `link.frames`),
the SET_POSITION_TARGET_LOCAL_NED setpoints addressed to it (the control input u of eq. 24, as
applied: controller term plus virtual force), the vehicles' kinds from their HEARTBEAT, and the
descent start from the controller's STATUSTEXT. Time is seconds since the log's first record (for an
rvz run, simulated time). Derived series: path length (Fig. 5), relative errors (Fig. 6/9), control
effort (eq. 24) over time.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.core import frames
from rvzcli.core.errors import RvzError
from rvzcli.engine.world import DESCENT_STARTED_TEXT
from rvzcli.reporting.logread import TlogReader, plausible_time, require_usable

AERIAL_TYPES = frozenset({
    mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_TYPE_COAXIAL,
    mavlink2.MAV_TYPE_HELICOPTER, mavlink2.MAV_TYPE_HEXAROTOR, mavlink2.MAV_TYPE_OCTOROTOR,
    mavlink2.MAV_TYPE_TRICOPTER, mavlink2.MAV_TYPE_DODECAROTOR, mavlink2.MAV_TYPE_DECAROTOR,
    mavlink2.MAV_TYPE_GENERIC_MULTIROTOR, mavlink2.MAV_TYPE_VTOL_DUOROTOR,
    mavlink2.MAV_TYPE_VTOL_QUADROTOR, mavlink2.MAV_TYPE_VTOL_TILTROTOR,
})
GROUND_TYPES = frozenset({mavlink2.MAV_TYPE_GROUND_ROVER})

# SET_POSITION_TARGET_LOCAL_NED type_mask: set bits mean "ignore" (MAVLink common.xml, POSITION_TARGET_TYPEMASK)
_IGNORE_VELOCITY = 8 | 16 | 32
_IGNORE_ACCELERATION = 64 | 128 | 256


class SeriesError(RvzError):
    pass


@dataclass(frozen=True, slots=True)
class Track:
    """A vehicle's reported positions: time [s] since the log's start, ENU position [m], shape (n, 3)."""

    system_id: int
    mav_type: int
    time_s: np.ndarray
    position_m: np.ndarray

    def path_length_m(self) -> np.ndarray:
        """Distance travelled up to each sample [m] (Fig. 5): the sum of straight steps between reports."""
        steps = np.linalg.norm(np.diff(self.position_m, axis=0), axis=1)
        return np.concatenate(([0.0], np.cumsum(steps)))


@dataclass(frozen=True, slots=True)
class Setpoints:
    """The commands addressed to one vehicle: time [s], ENU vector, shape (n, 3). `kind` is what the
    vehicle obeys: "acceleration" [m/s^2] (the UAV) or "velocity" [m/s] (the UGV)."""

    target_system: int
    kind: str
    sources: frozenset[int]
    time_s: np.ndarray
    vector: np.ndarray

    def effort(self) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (24) over time: the instantaneous u_x^2 + u_y^2 and its integral up to each sample,
        each setpoint held until the next (as the vehicle holds it)."""
        power = self.vector[:, 0] ** 2 + self.vector[:, 1] ** 2
        cumulative = np.concatenate(([0.0], np.cumsum(power[:-1] * np.diff(self.time_s))))
        return power, cumulative


@dataclass(frozen=True, slots=True)
class RunSeries:
    source: Path
    start_unix_s: float
    end_s: float  # last record, seconds since the start
    uav: Track
    ugv: Track
    uav_setpoints: Setpoints | None
    ugv_setpoints: Setpoints | None
    descent_start_s: float | None  # from the controller's STATUSTEXT; None: not in the log
    tlog_problems: tuple[str, ...] = ()  # what was not read cleanly (logread.ReadAccount.problems)
    tracks: tuple[Track, ...] = ()  # every vehicle's (aerial and ground), by system id: a fleet's

    @property
    def controller(self) -> str:
        """The architecture the setpoints show: one system commanding both vehicles is the joint
        controller (paper Fig. 1), one per vehicle the consensus controllers (Fig. 2)."""
        if self.uav_setpoints is None or self.ugv_setpoints is None:
            return "unknown"
        a, g = self.uav_setpoints.sources, self.ugv_setpoints.sources
        if a == g and len(a) == 1:
            return "joint"
        if not a & g:
            return "consensus"
        return "unknown"

    def relative_errors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """t [s], e_x, e_y [m] = p_a - p_g (Fig. 6/9), at the UAV's report times (the UGV's
        position interpolated there; in rvz logs both report in the same tick)."""
        t = self.uav.time_s
        gx = np.interp(t, self.ugv.time_s, self.ugv.position_m[:, 0])
        gy = np.interp(t, self.ugv.time_s, self.ugv.position_m[:, 1])
        return t, self.uav.position_m[:, 0] - gx, self.uav.position_m[:, 1] - gy


def _pick(tracks: dict[int, Track], types: frozenset[int], what: str, path: Path) -> Track:
    found = sorted(sid for sid, tr in tracks.items() if tr.mav_type in types)
    if not found:
        raise SeriesError(f"{path}: no {what} in the log (a system with LOCAL_POSITION_NED whose HEARTBEAT "
                          f"type is one of {sorted(types)}); rvz plot draws a UAV-UGV rendezvous")
    return tracks[found[0]]


def extract_series(path: Path) -> RunSeries:
    """Read a tlog and extract the rendezvous signals; SeriesError if it lacks a UAV or a UGV."""
    reader = TlogReader(path)
    mav_types: dict[int, int] = {}
    positions: dict[int, list[tuple[float, float, float, float]]] = defaultdict(list)
    commands: dict[int, list[tuple[float, int, int, float, float, float, float, float, float]]] = defaultdict(list)
    descent_stamp = None
    first = last = None
    for msg in reader.messages():
        if not plausible_time(msg):  # cannot be placed in time: not drawn (the account says so)
            continue
        stamp = msg._timestamp
        first = stamp if first is None else first
        last = stamp
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            positions[msg.get_srcSystem()].append((stamp, msg.x, msg.y, msg.z))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            commands[msg.target_system].append((stamp, msg.get_srcSystem(), msg.type_mask, msg.vx, msg.vy,
                                                msg.vz, msg.afx, msg.afy, msg.afz))
        elif kind == "HEARTBEAT":
            mav_types[msg.get_srcSystem()] = msg.type
        elif kind == "STATUSTEXT" and descent_stamp is None and msg.text == DESCENT_STARTED_TEXT:
            descent_stamp = stamp
    require_usable(reader.account)
    if first is None or last is None:
        raise SeriesError(f"{path}: no record carries a plausible timestamp; nothing can be placed in time")
    tracks = {sid: _track(sid, mav_types.get(sid, -1), rows, first) for sid, rows in positions.items()}
    uav = _pick(tracks, AERIAL_TYPES, "aerial vehicle", path)
    ugv = _pick(tracks, GROUND_TYPES, "ground vehicle", path)
    return RunSeries(
        path, first, last - first, uav, ugv,
        _setpoints(uav.system_id, commands.get(uav.system_id, []), first),
        _setpoints(ugv.system_id, commands.get(ugv.system_id, []), first),
        None if descent_stamp is None else descent_stamp - first,
        tuple(reader.account.problems()),
        tuple(tracks[sid] for sid in sorted(tracks) if tracks[sid].mav_type in AERIAL_TYPES | GROUND_TYPES),
    )


def _track(system_id: int, mav_type: int, rows: list[tuple[float, float, float, float]], t0: float) -> Track:
    a = np.array(rows, dtype=float)
    east, north, up = frames.ned_to_enu((a[:, 1], a[:, 2], a[:, 3]))
    return Track(system_id, mav_type, a[:, 0] - t0, np.column_stack((east, north, up)))


def _setpoints(target: int, rows: list[tuple], t0: float) -> Setpoints | None:
    """The target's acceleration setpoints if it gets any, else its velocity setpoints."""
    accel = [r for r in rows if not r[2] & _IGNORE_ACCELERATION]
    velocity = [r for r in rows if not r[2] & _IGNORE_VELOCITY]
    chosen, kind, columns = (accel, "acceleration", slice(6, 9)) if accel else (velocity, "velocity", slice(3, 6))
    if not chosen:
        return None
    a = np.array([r[columns] for r in chosen], dtype=float)
    east, north, up = frames.ned_to_enu((a[:, 0], a[:, 1], a[:, 2]))
    return Setpoints(target, kind, frozenset(r[1] for r in chosen), np.array([r[0] for r in chosen]) - t0,
                     np.column_stack((east, north, up)))

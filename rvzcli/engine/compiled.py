"""Driving the compiled kernel: pack a run's participants into arrays, run the kernel one simulated
second at a time (tlog records and progress in between), and unpack a `RunResult`.

Safety nets, so that the compiled engine can only be faster, never different or broken:
- numba missing, disabled (NUMBA_DISABLE_JIT) or failing to compile: the plain loop runs instead,
  with a `CompiledEngineWarning` (an error only when the compiled engine was asked for by name);
- before each run the kernel's first two link ticks are compared with the plain loop's (packets
  byte for byte, timeseries rows): a participant the kernel does not mirror (a new message, a
  changed controller) makes it step aside for the plain loop, with the warning, instead of
  writing a different tlog.
"""

from __future__ import annotations

import dataclasses
import gc
import io
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import overload

import numpy as np

from rvzcli.config.experiment import Experiment
from rvzcli.control.avoidance import Clearance
from rvzcli.control.base import UavChannel, UgvChannel
from rvzcli.control.consensus import UavConsensusController, UgvConsensusController
from rvzcli.control.joint import JointController
from rvzcli.core import frames
from rvzcli.core.errors import RvzError
from rvzcli.core.signals import VehicleKind
from rvzcli.engine.loop import (
    ControllerChoice,
    Engine,
    Participants,
    ProgressCallback,
    RunResult,
    build_participants,
    finish_run,
    simulate_plain,
)
from rvzcli.engine.metrics import MetricsAccumulator, Termination
from rvzcli.link import endpoints
from rvzcli.link.tlog import TlogWriter
from rvzcli.onboard.uav_autopilot import MAX_TILT_RAD

mavlink2 = endpoints.mavlink2
RecordSink = Callable[[bytes, int], None]


class CompiledEngineWarning(RuntimeWarning):
    """The compiled engine could not be used; the plain loop ran instead (same results, slower)."""


class Unsupported(Exception):
    """The participants hold something the kernel does not mirror."""


_broken: str | None = None  # why the kernel cannot run in this process (import or compile failure)


def _kernel() -> ModuleType:
    """The kernel module, or Unsupported with the reason it cannot be used."""
    global _broken
    if _broken is not None:
        raise Unsupported(_broken)
    try:
        import numba

        if numba.config.DISABLE_JIT:
            raise Unsupported("NUMBA_DISABLE_JIT is set")
        if _first_compilation():
            print("rvz: compiling the simulation kernel with numba (first use only, 10-30 s)...",
                  file=sys.stderr, flush=True)
        from rvzcli.engine import kernel
    except Unsupported:
        raise
    except ImportError as exc:
        _broken = f"numba cannot be imported ({exc})"
        raise Unsupported(_broken) from None
    except Exception as exc:  # a compilation error at import (the kernel compiles eagerly)
        _broken = f"the kernel failed to compile: {type(exc).__name__}: {_first_line(exc)}"
        raise Unsupported(_broken) from None
    return kernel


def _first_compilation() -> bool:
    """No compiled kernel in numba's cache next to the source yet (the usual place for it)."""
    if "rvzcli.engine.kernel" in sys.modules or os.environ.get("NUMBA_CACHE_DIR"):
        return False
    return not any((Path(__file__).parent / "__pycache__").glob("kernel.run_ticks-*.nbi"))


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""


@dataclass(slots=True)
class Packed:
    """One run's arrays, in the kernel's layouts (rvzcli.engine.kernel)."""

    P: np.ndarray
    IP: np.ndarray
    OBS: np.ndarray
    CT: np.ndarray
    S: np.ndarray
    IS: np.ndarray
    KN: np.ndarray
    KF: np.ndarray
    MINC: np.ndarray
    n_ticks: int
    ticks_per_call: int


def pack(exp: Experiment, parts: Participants, kernel: ModuleType, write_tlog: bool) -> Packed:
    """The kernel's arrays for `parts` (as build_participants made them) and `exp`."""
    K = kernel
    uav, ugv = parts.uav, parts.ugv
    qp, gains = uav.params, uav.gains
    dt = exp.sim.step_s
    substeps = exp.substeps_per_tick
    tick = substeps * dt

    P = np.zeros(K.P_SIZE)
    P[K.P_DT], P[K.P_TICK] = dt, tick
    P[K.P_MASS], P[K.P_IX], P[K.P_IY], P[K.P_IZ] = qp.mass_kg, qp.inertia_x_kg_m2, qp.inertia_y_kg_m2, \
        qp.inertia_z_kg_m2
    P[K.P_ARM], P[K.P_G] = qp.arm_length_m, qp.gravity_m_s2
    P[K.P_KP], P[K.P_KD], P[K.P_YKP], P[K.P_YKD] = gains.kp_1_s2, gains.kd_1_s, gains.yaw_kp_1_s2, \
        gains.yaw_kd_1_s
    P[K.P_YAW_SP] = uav.yaw_setpoint_rad
    P[K.P_COS_MAX_TILT], P[K.P_MAX_TILT] = math.cos(MAX_TILT_RAD), MAX_TILT_RAD
    P[K.P_XICR], P[K.P_X0] = ugv.params.x_icr_m, ugv.x0_m
    rv = exp.rendezvous
    P[K.P_RX], P[K.P_RY] = rv.point_m[0], rv.point_m[1]
    P[K.P_LAND_Z], P[K.P_Z_TOL], P[K.P_XY_TOL] = (rv.landing_altitude_m, rv.landing_altitude_tolerance_m,
                                                  rv.landing_position_tolerance_m)
    P[K.P_BOUND] = exp.sim.divergence_distance_m
    home = parts.uav_link.home
    if parts.ugv_link.home != home:
        raise Unsupported("the vehicles report positions from different homes")
    if home is not None:
        (x0, y0, z0), east, north, up = frames._tangent_plane(home)
        P[K.P_HOME_ECEF:K.P_HOME_ECEF + 3] = x0, y0, z0
        P[K.P_HOME_E:K.P_HOME_E + 3], P[K.P_HOME_N:K.P_HOME_N + 3], P[K.P_HOME_U:K.P_HOME_U + 3] = east, north, up
        P[K.P_HOME_ALT] = home.altitude_m
    P[K.P_TWO] = 2.0

    uav_id, ugv_id = parts.uav_link.system_id, parts.ugv_link.system_id
    ct_rows = []
    channels: list[UgvChannel | UavChannel] = []
    for endpoint in parts.controllers:
        c = endpoint.controller
        if isinstance(c, JointController):
            (P[K.P_K11], P[K.P_K12]), (P[K.P_K21], P[K.P_K22]) = c.gain
            P[K.P_KR] = c.k_r
            ct_rows.append((K.CTRL_JOINT, c.system_id))
            channels += [c.ugv, c.uav]
            xy = c.rendezvous_xy
        elif isinstance(c, UgvConsensusController):
            P[K.P_K1], P[K.P_K2] = c.gains.k1, c.gains.k2
            ct_rows.append((K.CTRL_CONSENSUS_UGV, c.system_id))
            channels.append(c.channel)
            xy = c.rendezvous_xy
            if c.uav_id != uav_id:
                raise Unsupported("the UGV controller follows another system than the UAV")
        elif isinstance(c, UavConsensusController):
            P[K.P_K3], P[K.P_K4] = c.gains.k3, c.gains.k4
            ct_rows.append((K.CTRL_CONSENSUS_UAV, c.system_id))
            channels.append(c.channel)
            xy = (P[K.P_RX], P[K.P_RY])
            if c.ugv_id != ugv_id:
                raise Unsupported("the UAV controller follows another system than the UGV")
        else:
            raise Unsupported(f"controller {type(c).__name__} has no compiled twin")
        if tuple(xy) != (P[K.P_RX], P[K.P_RY]):
            raise Unsupported("a controller's rendezvous point differs from [rendezvous] point_m")
    for channel in channels:
        expected = uav_id if isinstance(channel, UavChannel) else ugv_id
        if channel.system_id != expected or channel.obstacles != channels[0].obstacles \
                or channel.avoidance != channels[0].avoidance:
            raise Unsupported("the controllers' channels do not share one vehicle, obstacle and avoidance set")
    avoidance = channels[0].avoidance
    P[K.P_FCR], P[K.P_Q] = avoidance.fcr, avoidance.safe_distance_m
    descent = next(ch.descent for ch in channels if isinstance(ch, UavChannel))
    d = descent.params
    P[K.P_DKP], P[K.P_DKD], P[K.P_TRIGGER], P[K.P_DLAND] = d.kp_1_s2, d.kd_1_s, d.trigger_distance_m, \
        d.landing_altitude_m
    controller_ids = frozenset(sysid for _, sysid in ct_rows)
    for link in (parts.uav_link, parts.ugv_link):
        if link.allowed_sources != controller_ids:
            raise Unsupported("a vehicle accepts setpoints from other systems than the controllers")

    IP = np.zeros(K.IP_SIZE, np.int64)
    IP[K.I_SUBSTEPS] = substeps
    IP[K.I_HB_EVERY] = max(1, round(exp.link.rate_hz / exp.link.heartbeat_hz))
    n_ticks = math.ceil(exp.sim.duration_s / tick - 1e-9)
    IP[K.I_N_TICKS] = n_ticks
    IP[K.I_UAV_ID], IP[K.I_UGV_ID] = uav_id, ugv_id
    IP[K.I_VEH_COMP], IP[K.I_CTRL_COMP] = endpoints.VEHICLE_COMPONENT, endpoints.CONTROLLER_COMPONENT
    IP[K.I_UAV_MAVTYPE] = endpoints.MAV_TYPE[VehicleKind.UAV]
    IP[K.I_UGV_MAVTYPE] = endpoints.MAV_TYPE[VehicleKind.UGV]
    IP[K.I_CTRL_MAVTYPE] = mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    IP[K.I_VEH_AUTOPILOT], IP[K.I_CTRL_AUTOPILOT] = mavlink2.MAV_AUTOPILOT_GENERIC, mavlink2.MAV_AUTOPILOT_INVALID
    IP[K.I_VEH_BASE_MODE] = mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    IP[K.I_STATE_ACTIVE] = mavlink2.MAV_STATE_ACTIVE
    IP[K.I_MAVLINK_VERSION] = 3  # pymavlink's heartbeat_encode default
    IP[K.I_FRAME] = mavlink2.MAV_FRAME_LOCAL_NED
    IP[K.I_MASK_ACCEL] = endpoints.TYPE_MASK[uav.accepts]
    IP[K.I_MASK_VEL] = endpoints.TYPE_MASK[ugv.accepts]
    IP[K.I_CLEARANCE_PAPER] = int(avoidance.clearance is Clearance.PAPER)
    IP[K.I_EPOCH_US] = exp.sim.epoch_unix_s * 1_000_000
    IP[K.I_WRITE_TLOG] = int(write_tlog)
    IP[K.I_CRC_HB] = mavlink2.MAVLink_heartbeat_message.crc_extra
    IP[K.I_CRC_LPN] = mavlink2.MAVLink_local_position_ned_message.crc_extra
    IP[K.I_CRC_ATT] = mavlink2.MAVLink_attitude_message.crc_extra
    IP[K.I_CRC_SPT] = mavlink2.MAVLink_set_position_target_local_ned_message.crc_extra
    IP[K.I_CRC_GPI] = mavlink2.MAVLink_global_position_int_message.crc_extra
    IP[K.I_CRC_STATUSTEXT] = mavlink2.MAVLink_statustext_message.crc_extra
    IP[K.I_HOME] = int(home is not None)
    IP[K.I_SEVERITY_NOTICE] = mavlink2.MAV_SEVERITY_NOTICE
    text = endpoints.DESCENT_STARTED_TEXT.encode()
    if len(text) > K.IP_SIZE - K.I_TEXT:
        raise Unsupported("the descent's STATUSTEXT is longer than one STATUSTEXT chunk")
    IP[K.I_TEXT_LEN] = len(text)
    IP[K.I_TEXT:K.I_TEXT + len(text)] = np.frombuffer(text, np.uint8)

    obstacles = channels[0].obstacles
    OBS = np.array([[*o.position_m, o.radius_m] for o in obstacles], dtype=float).reshape(len(obstacles), 4)
    S = np.zeros(K.S_SIZE)
    S[K.S_UAV:K.S_UAV + 12] = uav.state
    S[K.S_UGV:K.S_UGV + 3] = ugv.state
    S[K.S_UAV_SP:K.S_UAV_SP + 3] = uav.accel_setpoint
    S[K.S_UGV_SP:K.S_UGV_SP + 3] = ugv.velocity_setpoint
    S[K.S_UGV_LASTV:K.S_UGV_LASTV + 2] = ugv._last_velocity[:2]
    n_ctrl = len(ct_rows)
    if n_ctrl > K.MAX_CONTROLLERS:
        raise Unsupported(f"more than {K.MAX_CONTROLLERS} controllers")
    return Packed(
        P=P, IP=IP, OBS=OBS, CT=np.array(ct_rows, dtype=np.int64).reshape(n_ctrl, 2), S=S,
        IS=np.zeros(K.IS_SIZE, np.int64), KN=np.zeros((n_ctrl, 2, 6)), KF=np.zeros((n_ctrl, 2), np.int64),
        MINC=np.full((2, len(obstacles)), math.inf), n_ticks=n_ticks,
        ticks_per_call=max(1, round(1.0 / tick)),  # about one simulated second per kernel call
    )


_TERMINATION = {1: Termination.LANDED, 2: Termination.COLLISION, 3: Termination.DIVERGED}


def run_packed(exp: Experiment, choice: ControllerChoice, k: Packed, kernel: ModuleType,
               sink: RecordSink | None, progress: ProgressCallback | None) -> RunResult:
    """The kernel over the whole run, then the RunResult (as the plain loop builds it)."""
    K = kernel
    kernel.check_clearance(k.S, k.OBS, k.MINC)  # the plain loop checks the start too
    rows = np.zeros((k.n_ticks, K.ROW_SIZE))
    tbuf = np.zeros(k.ticks_per_call * K.MAX_TICK_BYTES if sink is not None else 1, np.uint8)
    scratch = kernel.scratch()
    tick = 0
    while tick < k.n_ticks:
        k.IS[K.IS_TLOG_BYTES] = k.IS[K.IS_TLOG_RECORDS] = 0
        tick = kernel.run_ticks(tick, min(k.n_ticks, tick + k.ticks_per_call), k.P, k.IP, k.OBS, k.CT, k.S,
                                k.IS, k.KN, k.KF, k.MINC, rows, tbuf, *scratch)
        if sink is not None:
            sink(tbuf[:k.IS[K.IS_TLOG_BYTES]].tobytes(), int(k.IS[K.IS_TLOG_RECORDS]))
        ended = k.IS[K.IS_TERM] != K.TERM_RUNNING
        if progress is not None:
            progress(float(k.S[K.S_T]), exp.sim.duration_s)
        if ended:
            break
    S, IS = k.S, k.IS
    acc = MetricsAccumulator(exp.obstacles)
    acc.effort_ugv_controller, acc.effort_ugv_total = float(S[K.S_EFF_UGV_C]), float(S[K.S_EFF_UGV_T])
    acc.effort_uav_controller, acc.effort_uav_total = float(S[K.S_EFF_UAV_C]), float(S[K.S_EFF_UAV_T])
    acc.distance_ugv_m, acc.distance_uav_m = float(S[K.S_DIST_UGV]), float(S[K.S_DIST_UAV])
    acc.min_clearance_uav, acc.min_clearance_ugv = k.MINC[0].tolist(), k.MINC[1].tolist()
    termination = _TERMINATION.get(int(IS[K.IS_TERM]), Termination.TIME_LIMIT)
    collision = None
    if termination is Termination.COLLISION:
        collision = f"{('UAV', 'UGV')[IS[K.IS_COLL_WHO]]} entered obstacle {IS[K.IS_COLL_OBS] + 1}"
    u, g = S[K.S_UAV:K.S_UAV + 12].tolist(), S[K.S_UGV:K.S_UGV + 3].tolist()
    return finish_run(
        exp, choice, termination, float(S[K.S_T]),
        float(S[K.S_LANDING_T]) if termination is Termination.LANDED else None,
        float(S[K.S_STARTED_S]) if IS[K.IS_STARTED] else None, collision, acc,
        (u[0], u[2], u[4]), (g[0], g[1], 0.0), ArrayRows(rows[:tick]),
        int(IS[K.IS_PACKETS]), int(IS[K.IS_ACCEPTED]),
        int(IS[K.IS_REJ_SOURCE] + IS[K.IS_REJ_FRAME] + IS[K.IS_REJ_MASK]),
    )


class ArrayRows(Sequence[tuple[float, ...]]):
    """A compiled run's timeseries rows: tuples of floats, as the plain loop's, made only when first
    read (a sweep that reads only the metrics never pays for some 10,000 tuples)."""

    __slots__ = ("_array", "_rows")

    def __init__(self, array: np.ndarray) -> None:
        self._array = array
        self._rows: list[tuple[float, ...]] | None = None

    def _materialised(self) -> list[tuple[float, ...]]:
        if self._rows is None:
            collecting = gc.isenabled()
            gc.disable()  # thousands of new tuples would trigger full collections for nothing
            try:
                self._rows = [tuple(row) for row in self._array.tolist()]
            finally:
                if collecting:
                    gc.enable()
        return self._rows

    def __len__(self) -> int:
        return int(self._array.shape[0])

    @overload
    def __getitem__(self, index: int) -> tuple[float, ...]: ...

    @overload
    def __getitem__(self, index: slice) -> list[tuple[float, ...]]: ...

    def __getitem__(self, index: int | slice) -> tuple[float, ...] | list[tuple[float, ...]]:
        return self._materialised()[index]

    def __iter__(self) -> Iterator[tuple[float, ...]]:
        return iter(self._materialised())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, ArrayRows):
            return self._materialised() == other._materialised()
        if isinstance(other, list):
            return self._materialised() == other
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __array__(self, dtype: object = None, copy: object = None) -> np.ndarray:
        return np.array(self._array, dtype=dtype)

    def __repr__(self) -> str:
        return f"ArrayRows({len(self)} rows)"


class MemoryTlog(TlogWriter):
    """A TlogWriter into memory (for comparing the two engines' packets)."""

    def __init__(self) -> None:
        self.path = Path("<memory>")
        self._file = io.BytesIO()
        self.records = 0

    def getvalue(self) -> bytes:
        assert isinstance(self._file, io.BytesIO)
        return self._file.getvalue()


SELF_CHECK_TICKS = 2


def self_check(exp: Experiment, choice: ControllerChoice, kernel: ModuleType) -> None:
    """The first link ticks on both engines: the same packets (bytes) and rows, or Unsupported."""
    global _broken
    tick = exp.substeps_per_tick * exp.sim.step_s
    short = dataclasses.replace(exp, sim=dataclasses.replace(
        exp.sim, duration_s=min(exp.sim.duration_s, SELF_CHECK_TICKS * tick)))
    reference_tlog = MemoryTlog()
    reference = simulate_plain(short, choice, reference_tlog)
    records: list[bytes] = []
    try:
        packed = pack(short, build_participants(short, choice), kernel, write_tlog=True)
        mine = run_packed(short, choice, packed, kernel, lambda data, _n: records.append(data), None)
    except Unsupported:
        raise
    except Exception as exc:  # numba's compile errors, or anything else the kernel cannot do here
        _broken = f"the kernel failed: {type(exc).__name__}: {_first_line(exc)}"
        raise Unsupported(_broken) from None
    if b"".join(records) != reference_tlog.getvalue():
        raise Unsupported("its first packets differ from the plain loop's")
    if mine.timeseries != reference.timeseries or mine.packets != reference.packets:
        raise Unsupported("its first ticks differ from the plain loop's")


def simulate_compiled(
    exp: Experiment, choice: ControllerChoice, tlog: TlogWriter | None, progress: ProgressCallback | None,
    required: bool = False,
) -> RunResult | None:
    """The run on the compiled kernel; None (after a warning) if the kernel cannot be used for it,
    or RvzError if `required`."""
    try:
        kernel = _kernel()
        packed = pack(exp, build_participants(exp, choice), kernel, write_tlog=tlog is not None)
        self_check(exp, choice, kernel)
    except Unsupported as exc:
        if required:
            raise RvzError(f"the compiled engine cannot run this experiment: {exc}") from None
        warnings.warn(f"rvz: the compiled engine cannot run this experiment ({exc}); running the plain "
                      "Python loop instead (same results, about 100x slower)", CompiledEngineWarning,
                      stacklevel=3)
        return None
    return run_packed(exp, choice, packed, kernel, tlog.write_records if tlog is not None else None, progress)


def component_split(exp: Experiment, choice: ControllerChoice, engine: Engine) -> dict[str, float]:
    """Seconds a full run spends in each part of the kernel, each part timed alone as often as the
    run calls it; 'rest' is the run's kernel time the parts do not account for (loop, metrics,
    link bookkeeping, the tlog records)."""
    if engine is Engine.PLAIN:
        return {}
    try:
        kernel = _kernel()
    except Unsupported:
        return {}
    K = kernel

    def fresh() -> Packed:
        return pack(exp, build_participants(exp, choice), kernel, write_tlog=True)

    records: list[bytes] = []
    run_packed(exp, choice, fresh(), kernel, lambda d, _n: records.append(d), None)  # warm-up
    packed = fresh()
    start = time.perf_counter()
    result = run_packed(exp, choice, packed, kernel, lambda d, _n: records.append(d), None)
    whole = time.perf_counter() - start
    ticks = len(result.timeseries)
    steps = ticks * exp.substeps_per_tick
    decodes = ticks * (2 + 2)  # LOCAL_POSITION_NED from each vehicle, one setpoint per vehicle
    parts: dict[str, float] = {}

    def timed(name: str, fn: Callable[[], object]) -> None:
        fn()  # compile
        t0 = time.perf_counter()
        fn()
        parts[name] = time.perf_counter() - t0

    timed("plant + autopilots", lambda: K.time_plant(steps, packed.P, packed.S))
    timed("controllers", lambda: K.time_controllers(ticks, packed.P, packed.IP, packed.OBS, packed.CT,
                                                    packed.S, packed.IS, packed.KN, packed.KF))
    timed("avoidance", lambda: K.time_avoidance(2 * ticks, packed.P, packed.IP, packed.OBS, packed.KN))
    parts["controllers"] = max(0.0, parts["controllers"] - parts["avoidance"])
    timed("MAVLink encode", lambda: K.time_mavlink(result.packets, 0, packed.IP))
    timed("MAVLink decode (CRC)", lambda: K.time_mavlink(1, decodes, packed.IP))
    parts["rest of the run"] = max(0.0, whole - sum(parts.values()))
    parts["whole run (with tlog)"] = whole
    return parts

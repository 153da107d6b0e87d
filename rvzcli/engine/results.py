"""What a run leaves: its `RunResult` (metrics, timeseries, link counters), read off the world.

Light to import (no numba): reports and studies use these types without loading the engine."""

from __future__ import annotations

import gc
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, overload

import numpy as np

from rvzcli.config.experiment import AvoidanceMethod, Experiment
from rvzcli.engine.layout import (
    COLLISION,
    CONTROLLER_LOST,
    DIVERGED,
    LANDED,
    ROW_COLUMNS,
    STUCK,
    ControllerInts,
    GlobalInts,
    Globals,
    PairFloats,
    PairInts,
)
from rvzcli.engine.metrics import RunMetrics, Separation, Termination, UgvMetrics
from rvzcli.onboard.state import KIND_UAV, KIND_UGV, REFUSAL_REASONS, REFUSED_FIRST, VehicleFloats, VehicleInts

if TYPE_CHECKING:
    from rvzcli.engine.loop import EngineRun
    from rvzcli.engine.world import World

TIMESERIES_COLUMNS = (
    "time_s",
    "uav_x_m", "uav_y_m", "uav_z_m", "ugv_x_m", "ugv_y_m", "ugv_heading_rad",
    "e_x_m", "e_y_m", "e_r_x_m", "e_r_y_m",
    "ugv_u_x", "ugv_u_y", "ugv_oa_x", "ugv_oa_y",
    "uav_u_x", "uav_u_y", "uav_u_z", "uav_oa_x", "uav_oa_y", "uav_oa_z",
)
"""Per link tick: true positions [m] (paper frame), e = p_a - p_g and e_r = p_r - p_g (horizontal),
each controller's own term (u) and the virtual force (oa) it added; UGV [m/s], UAV [m/s^2]. With
several pairs timeseries.csv is long: the same columns with `pair` (1, 2, ...) after time_s."""
FLEET_TIMESERIES_COLUMNS = ("time_s", "pair", *TIMESERIES_COLUMNS[1:])
SENSOR_COLUMNS = (
    "reported_uav_x_m", "reported_uav_y_m", "reported_uav_z_m",
    "reported_uav_vx_m_s", "reported_uav_vy_m_s", "reported_uav_vz_m_s",
    "reported_ugv_x_m", "reported_ugv_y_m", "uav_vx_m_s", "uav_vy_m_s", "uav_vz_m_s",
)
"""With [sensors]: what LOCAL_POSITION_NED reported (paper frame) beside the true UAV velocity (the true
positions are the columns before)."""
WIND_COLUMNS = ("air_x_m_s", "air_y_m_s", "air_z_m_s")
"""With [wind]: the air's velocity at the UAV (steady wind plus gusts), paper frame."""
UAV_LIMIT_METRICS = (("thrust", "the total thrust U1 was at max_thrust_to_weight m g"),
                     ("tilt", "the desired tilt was capped at max_tilt_rad"),
                     ("body_rate", "a desired body rate was capped at max_body_rate_rad_s"))
UGV_LIMIT_METRICS = (("speed", "the commanded velocity was cut to max_speed_m_s"),
                     ("accel", "the velocity's change was cut to max_accel_m_s2"),
                     ("yaw_rate", "the yaw rate was clipped to max_yaw_rate_rad_s"))
LIMIT_METRIC_NAMES = tuple(f"limited_{who}_{name}_s" for who, table in (("uav", UAV_LIMIT_METRICS),
                                                                       ("ugv", UGV_LIMIT_METRICS)) for name, _ in table)
"""metrics.csv's rows of the time each actuator limit was active (only with limits: `has_limits`)."""


@dataclass(slots=True)
class VehicleStats:
    """A vehicle's link counters at the end of a run."""

    system_id: int
    name: str  # "uav" / "ugv"
    accepted: int
    late: int
    refused: dict[str, int]
    holds: int
    first_hold_s: float
    held_s: float


@dataclass(frozen=True, slots=True)
class LinkStats:
    """An impaired link's counters at the end of a run (rvzcli.engine.channel), per direction
    (downlink: vehicles to controllers; uplink: controllers to vehicles), and per vehicle the age of
    the setpoint it held (time since the controller sent it, over the plant steps after its first)."""

    sent: tuple[int, int]
    delivered: tuple[int, int]
    lost: tuple[int, int]
    reordered: tuple[int, int]  # delivered after a later packet of the same sender
    in_flight: int  # sent, neither lost nor delivered when the run ended
    overflow: int  # dropped because the pool of packets in flight was full (0 unless a bug)
    setpoint_age_mean_s: tuple[float, ...]  # per vehicle, in vehicle order
    setpoint_age_max_s: tuple[float, ...]

    def rows(self, vehicles: Sequence[VehicleStats]) -> list[tuple[str, object, str, str]]:
        """metrics.csv rows (name, value, unit, description)."""
        from rvzcli.engine.channel import DIRECTIONS

        rows: list[tuple[str, object, str, str]] = []
        for d, name in enumerate(DIRECTIONS):
            what = "vehicles to controllers" if d == 0 else "controllers to vehicles"
            rows += [(f"{name}_sent", self.sent[d], "", f"packets sent, {what}"),
                     (f"{name}_delivered", self.delivered[d], "", f"packets delivered, {what} (all in run.tlog)"),
                     (f"{name}_lost", self.lost[d], "", f"packets lost, {what}"),
                     (f"{name}_reordered", self.reordered[d], "",
                      f"packets delivered after a later packet of the same sender, {what}")]
        rows += [("link_in_flight_at_end", self.in_flight, "", "packets still in flight when the run ended"),
                 ("link_pool_overflow", self.overflow, "", "packets dropped for want of room in flight (0)")]
        several = len(vehicles) > 2
        for i, s in enumerate(vehicles):
            who = s.name if not several else f"{s.name}{s.system_id}"
            rows += [(f"setpoint_age_mean_s_{who}", self.setpoint_age_mean_s[i], "s",
                      f"mean age of the setpoint the {who.upper()} held (since its controller sent it)"),
                     (f"setpoint_age_max_s_{who}", self.setpoint_age_max_s[i], "s",
                      f"largest age of the setpoint the {who.upper()} held"),
                     (f"lost_link_holds_{who}", s.holds, "",
                      f"times the {who.upper()} held after [link] lost_link_timeout_s without a setpoint"),
                     (f"lost_link_held_s_{who}", s.held_s, "s", "simulated time spent holding")]
        return rows


@dataclass(slots=True)
class RunResult:
    experiment: Experiment
    controller: str
    metrics: RunMetrics
    timeseries: Sequence[tuple[float, ...]]  # one row per link tick (per pair), `columns`
    packets: int
    setpoints_accepted: int
    setpoints_rejected: int
    vehicles: list[VehicleStats] = field(default_factory=list)
    pairs: int = 1
    extra_columns: tuple[str, ...] = ()  # SENSOR_COLUMNS and/or WIND_COLUMNS
    link: LinkStats | None = None  # an impaired link's counters (None: a perfect link)

    @property
    def columns(self) -> tuple[str, ...]:
        return (TIMESERIES_COLUMNS if self.pairs == 1 else FLEET_TIMESERIES_COLUMNS) + self.extra_columns


def termination_of(w: World) -> Termination:
    if w.gi[GlobalInts.unrepresentable] != 0:
        return Termination.UNREPRESENTABLE
    return {LANDED: Termination.LANDED, COLLISION: Termination.COLLISION, DIVERGED: Termination.DIVERGED,
            CONTROLLER_LOST: Termination.CONTROLLER_LOST, STUCK: Termination.STUCK}.get(
                int(w.gi[GlobalInts.termination]), Termination.TIME_LIMIT)


def build_result(run: EngineRun, controller: str, termination: Termination, end_s: float) -> RunResult:
    w = run.world
    starts = _descent_starts(w)
    pairs = [_pair_metrics(run, p, termination, end_s, starts.get(p)) for p in range(w.pi.shape[0])]
    if len(pairs) == 1:
        metrics = pairs[0]
        metrics.ugvs = lone_ugvs(run, termination)
        metrics.separations = separations(run) if metrics.ugvs else ()
    else:
        landings = [p.landing_time_s for p in pairs]
        last = max(landings) if all(t is not None for t in landings) else None  # type: ignore[type-var]
        metrics = RunMetrics(termination, end_s, last, None, *([math.nan] * 10), (), (),
                             collision=_collision(run), pairs=tuple(pairs), separations=separations(run),
                             ugvs=lone_ugvs(run, termination))
    metrics.detail = _detail(run, termination, end_s, controller)
    stats = vehicle_stats(run)
    extra = extra_columns(run.exp)
    return RunResult(
        run.exp, controller, metrics, ArrayRows(_rows(run, len(pairs), extra)), int(w.gi[GlobalInts.packets]),
        sum(s.accepted for s in stats), sum(sum(s.refused.values()) for s in stats), stats, len(pairs), extra,
        link_stats(w))


def link_stats(w: World) -> LinkStats | None:
    """The channel's counters (rvzcli.engine.channel), or None for a perfect link."""
    from rvzcli.engine.channel import Age, Counters  # numba: this module stays light to import

    c = w.ch.c
    if c[Counters.active] == 0:
        return None
    per = Counters.sent_1 - Counters.sent_0

    def both(first: int) -> tuple[int, int]:
        return int(c[first]), int(c[first + per])

    age = w.ch.age
    mean = tuple(float(a[Age.sum_s2] / a[Age.time_s]) if a[Age.time_s] > 0 else math.nan for a in age)
    largest = tuple(float(a[Age.max_s]) if a[Age.time_s] > 0 else math.nan for a in age)
    return LinkStats(both(Counters.sent_0), both(Counters.delivered_0), both(Counters.lost_0),
                     both(Counters.reordered_0), int(c[Counters.queued]), int(c[Counters.overflow]), mean, largest)


def extra_columns(exp: Experiment) -> tuple[str, ...]:
    """The timeseries' columns beyond TIMESERIES_COLUMNS: only with [sensors] / [wind] (so a run without
    them writes the file it always wrote)."""
    return (SENSOR_COLUMNS if exp.sensors.active else ()) + (WIND_COLUMNS if exp.wind.active else ())


def has_limits(exp: Experiment) -> bool:
    """Whether a vehicle has an actuator limit or a motor lag (metrics.csv then holds the limits' times)."""
    uav_keys = ("max_thrust_to_weight", "max_tilt_rad", "max_body_rate_rad_s", "motor_time_constant_s")
    ugv_keys = ("max_speed_m_s", "max_accel_m_s2", "max_yaw_rate_rad_s")
    return any(getattr(u, k) is not None for u in exp.uavs for k in uav_keys) or \
        any(getattr(g, k) is not None for g in exp.ugvs for k in ugv_keys)


def _rows(run: EngineRun, pairs: int, extra: tuple[str, ...]) -> np.ndarray:
    n = len(TIMESERIES_COLUMNS)
    rows = np.concatenate(run.rows) if run.rows else np.zeros((0, ROW_COLUMNS))
    keep = list(range(n))
    if SENSOR_COLUMNS[0] in extra:
        keep += list(range(n, n + len(SENSOR_COLUMNS)))
    if WIND_COLUMNS[0] in extra:
        keep += list(range(n + len(SENSOR_COLUMNS), ROW_COLUMNS))
    rows = rows[:, keep]
    if pairs == 1:
        return rows
    numbered = np.insert(rows, 1, 0.0, axis=1)
    numbered[:, 1] = np.tile(np.arange(1, pairs + 1, dtype=float), len(rows) // pairs)
    return numbered


def _pair_metrics(run: EngineRun, p: int, termination: Termination, end_s: float,
                  descent_start_s: float | None) -> RunMetrics:
    w = run.world
    a, g = int(w.pi[p, PairInts.uav]), int(w.pi[p, PairInts.ugv])
    ua, ug = w.vf[a], w.vf[g]
    rx, ry = w.pf[p, PairFloats.rendezvous_x_m], w.pf[p, PairFloats.rendezvous_y_m]
    pa, pg = (float(ua[0]), float(ua[2]), float(ua[4])), (float(ug[0]), float(ug[1]), 0.0)
    finite = termination not in (Termination.DIVERGED, Termination.UNREPRESENTABLE)
    landing = float(w.pf[p, PairFloats.landing_time_s])
    n_obs = len(run.exp.obstacles) if w.pi.shape[0] == 1 else 1  # several pairs: to any obstacle (inf: none)
    return RunMetrics(
        termination=termination, end_time_s=end_s, landing_time_s=None if math.isnan(landing) else landing,
        descent_start_s=descent_start_s,
        effort_ugv_controller=float(ug[VehicleFloats.effort_controller]),
        effort_ugv_total=float(ug[VehicleFloats.effort_total]),
        effort_uav_controller=float(ua[VehicleFloats.effort_controller]),
        effort_uav_total=float(ua[VehicleFloats.effort_total]),
        distance_ugv_m=float(ug[VehicleFloats.distance_m]), distance_uav_m=float(ua[VehicleFloats.distance_m]),
        final_uav_to_rendezvous_m=math.hypot(pa[0] - rx, pa[1] - ry) if finite else math.nan,
        final_ugv_to_rendezvous_m=math.hypot(pg[0] - rx, pg[1] - ry) if finite else math.nan,
        final_separation_m=math.hypot(pa[0] - pg[0], pa[1] - pg[1]) if finite else math.nan,
        final_uav_altitude_m=pa[2],
        min_clearance_uav_m=tuple(float(c) for c in w.minc[a, :n_obs]),
        min_clearance_ugv_m=tuple(float(c) for c in w.minc[g, :n_obs]),
        collision=_collision(run), clearance_to_any=w.pi.shape[0] > 1,
        limits=_limit_times(ua, ug) if has_limits(run.exp) else (), safety_filter=_filter_counts(run, a, g),
    )


def lone_ugvs(run: EngineRun, termination: Termination) -> tuple[UgvMetrics, ...]:
    """The metrics of each UGV that no UAV lands on (in no pair), in the engine's order (the file's)."""
    w, exp = run.world, run.exp
    finite = termination not in (Termination.DIVERGED, Termination.UNREPRESENTABLE)
    specs = {g.system_id: g for g in exp.ugvs}
    limits = has_limits(exp)
    cbf = exp.avoidance.method is not AvoidanceMethod.VIRTUAL_FORCE
    out = []
    for v in run.vehicles:
        if v.kind == KIND_UAV or v.pair >= 0:
            continue
        ug, vi = w.vf[v.index], w.vi[v.index]
        place = specs[v.system_id].slot_m
        out.append(UgvMetrics(
            v.system_id, float(ug[VehicleFloats.effort_controller]), float(ug[VehicleFloats.effort_total]),
            float(ug[VehicleFloats.distance_m]),
            math.hypot(float(ug[0]) - place[0], float(ug[1]) - place[1]) if finite else math.nan,
            float(np.min(w.minc[v.index])), float(w.sep[v.index, 0]),
            _vehicle_limit_times(ug, KIND_UGV) if limits else (),
            _vehicle_filter_counts(vi) if cbf else None))
    return tuple(out)


def separations(run: EngineRun) -> tuple[Separation, ...]:
    """The run's least separation between two vehicles and when (a UAV and the UGV it lands on are
    not measured), then each vehicle's least separation to any other (that vehicle named first), the
    closest first; empty when no two vehicles were measured."""
    w, vs = run.world, run.vehicles
    n = len(vs)

    def name(v: int) -> str:
        return f"{vs[v].name.upper()} {vs[v].system_id}"

    sep, who = w.sep, w.sep_who
    if not math.isfinite(sep[n, 0]):
        return ()
    own = sorted((Separation(name(v), name(int(who[v, 0])), float(sep[v, 0]), float(sep[v, 1]))
                  for v in range(n) if math.isfinite(sep[v, 0])), key=lambda s: s.distance_m)
    return (Separation(name(int(who[n, 0])), name(int(who[n, 1])), float(sep[n, 0]), float(sep[n, 1])), *own)


def _limit_times(ua: np.ndarray, ug: np.ndarray) -> tuple[tuple[str, float, str], ...]:
    """(metric, seconds, what) of the time each limit of the pair's UAV and UGV was active."""
    return _vehicle_limit_times(ua, KIND_UAV) + _vehicle_limit_times(ug, KIND_UGV)


def _vehicle_limit_times(vf: np.ndarray, kind: int) -> tuple[tuple[str, float, str], ...]:
    """(metric, seconds, what) of the time each limit of one vehicle (its w.vf row) was active."""
    first, table = (0, UAV_LIMIT_METRICS) if kind == KIND_UAV else (len(UAV_LIMIT_METRICS), UGV_LIMIT_METRICS)
    return tuple((LIMIT_METRIC_NAMES[first + i], float(vf[VehicleFloats.limited_0_s + i]), text)
                 for i, (_, text) in enumerate(table))


def _descent_starts(w: World) -> dict[int, float | None]:
    """Per pair whose UAV a descending controller commands, the time its descent started (None: never)."""
    from rvzcli.control.descent import Memory  # numba: this module stays light to import

    starts: dict[int, float | None] = {}
    ci, memory = w.ci, w.memory
    for c in range(ci.shape[0]):
        if ci[c, ControllerInts.descends] == 0:
            continue
        first, block = int(ci[c, ControllerInts.first_descent]), int(ci[c, ControllerInts.memory_block])
        for k in range(int(ci[c, ControllerInts.descents])):
            if first + k not in starts:  # the first controller that commands it
                started = float(memory[c, k * block + Memory.started_s])
                starts[first + k] = None if math.isnan(started) else started
    return starts


def _collision(run: EngineRun) -> str | None:
    w = run.world
    if int(w.gi[GlobalInts.termination]) != COLLISION:
        return None
    v = run.vehicles[int(w.gi[GlobalInts.who])]
    who = v.name.upper() if len(run.vehicles) == 2 else f"{v.name.upper()} {v.system_id}"
    if int(w.gi[GlobalInts.obstacle]) < 0:
        other = run.vehicles[int(w.gi[GlobalInts.other])]
        return f"{who} touched {other.name.upper()} {other.system_id}"
    return f"{who} entered obstacle {int(w.gi[GlobalInts.obstacle]) + 1}"


def _filter_counts(run: EngineRun, a: int, g: int) -> tuple[int, int, int, int] | None:
    """The safety filter's counts of a pair's UGV and UAV (None when the filter is off)."""
    if run.exp.avoidance.method is AvoidanceMethod.VIRTUAL_FORCE:
        return None
    return _vehicle_filter_counts(run.world.vi[g]) + _vehicle_filter_counts(run.world.vi[a])


def _vehicle_filter_counts(vi: np.ndarray) -> tuple[int, int]:
    """The link ticks in which the safety filter changed one vehicle's command, and had no solution."""
    return int(vi[VehicleInts.filtered]), int(vi[VehicleInts.filter_infeasible])


def _detail(run: EngineRun, termination: Termination, end_s: float, controller: str) -> str | None:
    where = None
    if termination in (Termination.UNREPRESENTABLE, Termination.DIVERGED):
        where = f"at t = {end_s:.3f} s"
    elif termination is Termination.STUCK:
        who = run.vehicles[int(run.world.gi[GlobalInts.who])]
        where = f"the {who.name} (system id {who.system_id}) at t = {end_s:.3f} s"
    elif termination is Termination.CONTROLLER_LOST:
        v = run.vehicles[int(run.world.gi[GlobalInts.who])]
        where = f"the {v.name.upper()}'s controller (vehicle system {v.system_id}), at t = {end_s:.3f} s"
    beyond = _beyond_margin(run.exp, controller) if termination is not Termination.LANDED else None
    return "; ".join(x for x in (where, beyond) if x) or None


def _beyond_margin(exp: Experiment, controller: str) -> str | None:
    """Why a delayed run that did not land may not have: its round trip against the loops' delay
    margins (rvzcli.analysis.delay), when it exceeds one."""
    tau = exp.link.round_trip_delay_s
    if tau <= 0:
        return None
    from rvzcli.analysis.delay import loop_margins  # scipy: only for such runs

    beyond = [m for m in loop_margins(exp) if m.name in (controller, "descent") and tau >= m.sampled_margin_s]
    if not beyond:
        return None
    loops = ", ".join(f"{m.name} {m.sampled_margin_s:.4g} s" for m in beyond)
    return f"the link's round trip {tau:.4g} s is beyond the delay margin of: {loops} (rvz stability)"


def vehicle_stats(run: EngineRun) -> list[VehicleStats]:
    return [_stats(run, v.index) for v in run.vehicles]


def _stats(run: EngineRun, v: int) -> VehicleStats:
    vi, vf = run.world.vi[v], run.world.vf[v]
    held = float(vf[VehicleFloats.held_s])
    if vi[VehicleInts.holding]:  # still holding at the end: the open hold counts until then
        held += float(run.world.g[Globals.end_s] - vf[VehicleFloats.hold_start_s])
    return VehicleStats(
        int(vi[VehicleInts.system_id]), "uav" if vi[VehicleInts.kind] == KIND_UAV else "ugv",
        int(vi[VehicleInts.accepted]), int(vi[VehicleInts.late]),
        {r: int(vi[REFUSED_FIRST + i]) for i, r in enumerate(REFUSAL_REASONS)}, int(vi[VehicleInts.holds]),
        float(vf[VehicleFloats.first_hold_s]), held)


class ArrayRows(Sequence[tuple[float, ...]]):
    """A run's timeseries rows: tuples of floats made only when first read (a sweep that reads only the
    metrics never pays for some 10,000 tuples)."""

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

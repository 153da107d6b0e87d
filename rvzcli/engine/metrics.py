"""Numbers from a run, measured on the true plant states (never on what crossed the link).

Efforts follow eq. (24), u_T = integral over [0, T] of (u_x^2 + u_y^2) dt, with T the end of the run
(the landing time when it lands). The integrand is the command each vehicle holds (zero-order hold
between link ticks), integrated at the plant step (rvzcli.engine.tick.step_vehicle). Two readings are
kept because the paper does not
say which it means: `effort_*_total` integrates the command actually applied, u_i + u_oa, which
eq. (15) / (18) call "the total control input" (the reading rvz compares with Tables I-II), and
`effort_*_controller` the controller's own term alone (u_i of eq. 16-17 / v_i of eq. 13-14).
For the UAV only the horizontal (x, y) components enter, as eq. (24) is written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum


class Termination(Enum):
    """Why a run ended; the value is the message shown to the user."""

    LANDED = "landed: the UAV is on the UGV within the landing tolerances"
    TIME_LIMIT = "time limit: [sim] duration_s reached before landing"
    COLLISION = "collision: a vehicle came within an obstacle's radius of its centre, or two vehicles touched"
    DIVERGED = "diverged: a state became non-finite or left [sim] divergence_distance_m"
    UNREPRESENTABLE = "diverged: a value is not representable on the wire (MAVLink float32 or integer field)"
    STUCK = "stuck: a vehicle stayed nearly still away from its goal for [sim] stuck_after_s"
    CONTROLLER_LOST = "controller lost: a vehicle's external controller answered no tick for --lost-limit (lock-step)"


@dataclass(frozen=True, slots=True)
class Metric:
    name: str
    value: float | str
    unit: str
    description: str


@dataclass(frozen=True, slots=True)
class Separation:
    """Two vehicles' least distance over a run (true states, 3-D; a UGV at z = 0) and when."""

    first: str  # "UAV 1"
    second: str
    distance_m: float
    time_s: float


@dataclass(frozen=True, slots=True)
class UgvMetrics:
    """A UGV that no UAV lands on (it is in no pair): the figures a pair's rows give its UGV, as
    metrics.csv rows with the prefix ugvN_ (N its system id)."""

    system_id: int
    effort_controller: float  # eq. (24) on its controller's own term, over the whole run [m^2/s]
    effort_total: float  # eq. (24) on its applied command [m^2/s]
    distance_m: float  # path length [m]
    final_to_place_m: float  # horizontal distance at the end to its place p_r + formation_offset_m [m]
    min_clearance_m: float  # least clearance to any obstacle over the run [m] (inf: no obstacle)
    min_separation_m: float  # least distance to any other vehicle [m] (inf: none measured)
    limits: tuple[tuple[str, float, str], ...] = ()  # with actuator limits: (metric, time active [s], what)
    safety_filter: tuple[int, int] | None = None  # link ticks: the filter changed its command, infeasible

    def rows(self) -> list[Metric]:
        """Its rows, named as a pair's rows name its UGV's."""
        rows = [
            Metric("effort_ugv_controller", self.effort_controller, "m^2/s",
                   "eq. (24) on the UGV controller's own term (u_g), until the end of the run"),
            Metric("effort_ugv_total", self.effort_total, "m^2/s",
                   "eq. (24) on the UGV's applied command u_g + u_oa (eq. 18), until the end of the run"),
            Metric("distance_ugv_m", self.distance_m, "m", "path length of the UGV"),
            Metric("final_ugv_to_rendezvous_m", self.final_to_place_m, "m",
                   "horizontal distance from the UGV to its place p_r + formation_offset_m at the end"),
            Metric("min_clearance_ugv_m", self.min_clearance_m, "m",
                   "least |p_g - p_o| - r over the run and every obstacle (UGV at z = 0; inf: no obstacle)"),
            Metric("min_separation_m", self.min_separation_m, "m",
                   "least distance from the UGV to any other vehicle over the run"),
        ]
        if self.safety_filter is not None:
            rows += [Metric("ugv_filtered_ticks", self.safety_filter[0], "ticks",
                            "link ticks in which the safety filter changed the UGV's command"),
                     Metric("ugv_filter_infeasible_ticks", self.safety_filter[1], "ticks",
                            "link ticks in which the filter had no solution: the UGV stopped")]
        rows += [Metric(name, value, "s", f"time {text}") for name, value, text in self.limits]
        return [Metric(f"ugv{self.system_id}_{m.name}", m.value, m.unit, m.description) for m in rows]


@dataclass(slots=True)
class RunMetrics:
    termination: Termination
    end_time_s: float
    landing_time_s: float | None
    descent_start_s: float | None
    effort_ugv_controller: float
    effort_ugv_total: float
    effort_uav_controller: float
    effort_uav_total: float
    distance_ugv_m: float
    distance_uav_m: float
    final_uav_to_rendezvous_m: float
    final_ugv_to_rendezvous_m: float
    final_separation_m: float
    final_uav_altitude_m: float
    min_clearance_uav_m: tuple[float, ...]
    min_clearance_ugv_m: tuple[float, ...]
    collision: str | None = None
    detail: str | None = None  # where the termination happened, when the message alone does not say
    pairs: tuple[RunMetrics, ...] = ()  # several pairs: each pair's own metrics (this object is the run's)
    clearance_to_any: bool = False  # min_clearance_* hold one value, to the nearest obstacle (several pairs)
    safety_filter: tuple[int, int, int, int] | None = None  # link ticks: UGV changed, infeasible; UAV the same
    separations: tuple[Separation, ...] = ()  # several pairs: the run's least, then each vehicle's, closest first
    limits: tuple[tuple[str, float, str], ...] = ()  # with actuator limits: (metric, time active [s], what)
    ugvs: tuple[UgvMetrics, ...] = ()  # fleets: the UGVs that no UAV lands on (in no pair), in the file's order

    def rows(self) -> list[Metric]:
        """metrics.csv's rows: one pair's as they always were; several pairs: the run's, then each
        pair's with the prefix pairN_ (N from 1, in the order of the file's UAVs), then each UGV's that
        no UAV lands on with the prefix ugvN_ (N its system id)."""
        if not self.pairs:  # one pair (with UGVs no UAV lands on: their rows after the pair's)
            return self.pair_rows() + (self.separation_rows() + [r for u in self.ugvs for r in u.rows()]
                                       if self.ugvs else [])
        rows = self.pair_rows()[:3] + self.separation_rows()
        for i, pair in enumerate(self.pairs):
            rows += [Metric(f"pair{i + 1}_{m.name}", m.value, m.unit, m.description) for m in pair.pair_rows()]
        for ugv in self.ugvs:
            rows += ugv.rows()
        return rows

    def separation_rows(self) -> list[Metric]:
        """The run's least distance between two vehicles and when (none measured: no rows)."""
        if not self.separations:
            return []
        s = self.separations[0]
        return [Metric("min_separation_m", s.distance_m, "m",
                       f"least distance between two vehicles ({s.first} and {s.second}), a UAV and the UGV it "
                       "lands on apart"),
                Metric("min_separation_time_s", s.time_s, "s", "when that least distance occurred")]

    def pair_rows(self) -> list[Metric]:
        nan = math.nan
        rows = [
            Metric("termination", self.termination.name.lower(), "", self.termination.value),
            Metric("end_time_s", self.end_time_s, "s", "simulated time when the run ended"),
            Metric("landing_time_s", self.landing_time_s if self.landing_time_s is not None else nan,
                   "s", "first time the horizontal UAV-UGV error and the altitude error are within "
                   "the landing tolerances (NaN: did not land)"),
            Metric("descent_start_s", self.descent_start_s if self.descent_start_s is not None else nan,
                   "s", "time the descent PD was triggered (NaN: never)"),
            Metric("effort_ugv_controller", self.effort_ugv_controller, "m^2/s",
                   "eq. (24) on the UGV controller's own term (u_g / v_g,e), until the end of the run"),
            Metric("effort_ugv_total", self.effort_ugv_total, "m^2/s",
                   "eq. (24) on the UGV's applied command u_g + u_oa (eq. 15/18), until the end of the run"),
            Metric("effort_uav_controller", self.effort_uav_controller, "m^2/s^3",
                   "eq. (24) on the UAV controller's own horizontal term (u_a / v_a)"),
            Metric("effort_uav_total", self.effort_uav_total, "m^2/s^3",
                   "eq. (24) on the UAV's applied horizontal command u_a + u_oa (eq. 15/18)"),
            Metric("distance_ugv_m", self.distance_ugv_m, "m", "path length of the UGV"),
            Metric("distance_uav_m", self.distance_uav_m, "m", "3-D path length of the UAV"),
            Metric("final_uav_to_rendezvous_m", self.final_uav_to_rendezvous_m, "m",
                   "horizontal distance from the UAV to p_r at the end"),
            Metric("final_ugv_to_rendezvous_m", self.final_ugv_to_rendezvous_m, "m",
                   "horizontal distance from the UGV to p_r at the end"),
            Metric("final_separation_m", self.final_separation_m, "m",
                   "horizontal UAV-UGV distance at the end"),
            Metric("final_uav_altitude_m", self.final_uav_altitude_m, "m", "UAV altitude at the end"),
        ]
        if self.safety_filter is not None:  # [avoidance] method with the CBF filter
            names = ("ugv_filtered", "ugv_filter_infeasible", "uav_filtered", "uav_filter_infeasible")
            meanings = ("the safety filter changed the UGV's command", "the filter had no solution: the UGV stopped",
                        "the safety filter changed the UAV's command", "the filter had no solution: the UAV braked")
            for name, value, meaning in zip(names, self.safety_filter, meanings, strict=True):
                rows.append(Metric(f"{name}_ticks", value, "ticks", f"link ticks in which {meaning}"))
        if self.clearance_to_any:  # several pairs: one figure per vehicle, to the nearest obstacle
            rows.append(Metric("min_clearance_uav_m", self.min_clearance_uav_m[0], "m",
                               "least |p_a - p_o| - r over the run and every obstacle"))
            rows.append(Metric("min_clearance_ugv_m", self.min_clearance_ugv_m[0], "m",
                               "least |p_g - p_o| - r over the run and every obstacle (UGV at z = 0)"))
            return rows + self.limit_rows()
        for i, c in enumerate(self.min_clearance_uav_m):
            rows.append(Metric(f"min_clearance_uav_obstacle{i + 1}_m", c, "m",
                               f"least |p_a - p_o{i + 1}| - r over the run"))
        for i, c in enumerate(self.min_clearance_ugv_m):
            rows.append(Metric(f"min_clearance_ugv_obstacle{i + 1}_m", c, "m",
                               f"least |p_g - p_o{i + 1}| - r over the run (UGV at z = 0)"))
        return rows + self.limit_rows()

    def limit_rows(self) -> list[Metric]:
        """With actuator limits: the time each was active (plant steps whose start had it active)."""
        return [Metric(name, value, "s", f"time {text}") for name, value, text in self.limits]



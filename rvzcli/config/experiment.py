"""Experiment files: TOML in, validated frozen dataclasses out, and back to TOML.

Every parameter of a run lives in the file with its unit in the key name; `rvzcli.config.schema`
declares every section and key, and this module walks that schema. Errors name the file, the
section and the key in one line (`ExperimentError`), so the CLI can print them and exit with code 2.

Several vehicles: `[uav]`/`[ugv]` tables hold one vehicle each; `[[uav]]`/`[[ugv]]` arrays of
tables hold several. Each UAV names the UGV it lands on (`lands_on`, a UGV system id); the pairs
are taken in the order of the UAV entries. Pair p (from 0) has its controllers at
`[link] joint_controller_id + 3p`, `uav_controller_id + 3p` and `ugv_controller_id + 3p`; a
vehicle's `controller_id` key replaces the id of its own consensus controller (the joint
controller commands both vehicles of a pair, so it has no per-vehicle key). Every vehicle and
controller id must be unique and at most 255.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import tomlkit

from rvzcli.config import fields as obstacle_fields
from rvzcli.config.schema import (
    SCHEMA,
    SECTIONS,
    Autopilot,
    BadValue,
    ControllerPlacement,
    Derived,
    JitterDistribution,
    Section,
)
from rvzcli.config.schema import section as schema_section
from rvzcli.core.errors import RvzError
from rvzcli.core.frames import Geodetic
from rvzcli.core.signals import Vec3
from rvzcli.core.world import AvoidanceMethod, AvoidanceParams, Clearance, Obstacle, Shape

__all__ = [
    "SECTIONS",
    "AvoidanceMethod",
    "AvoidanceParams",
    "Clearance",
    "ControllerIds",
    "Experiment",
    "ExperimentError",
    "Obstacle",
    "Shape",
    "UavSpec",
    "UgvSpec",
    "apply_overrides",
    "load_experiment",
    "load_raw",
    "parse_experiment",
    "parse_experiment_data",
    "read_experiment_text",
    "require_one_pair",
    "to_toml",
]

_V = TypeVar("_V")
IDS_PER_PAIR = 3  # joint, UAV consensus and UGV consensus controller


class ExperimentError(RvzError):
    """A problem with an experiment file; the message is one line naming the file and the key."""


@dataclass(frozen=True, slots=True)
class SimSpec:
    duration_s: float
    step_s: float
    epoch_unix_s: int
    divergence_distance_m: float
    seed: int | None = None  # None: 0 (left out of the file)
    stuck_after_s: float = 0.0  # deadlock detection; 0: off
    stuck_radius_m: float = 0.1
    stuck_goal_distance_m: float = 1.0


@dataclass(frozen=True, slots=True)
class LinkSpec:
    rate_hz: float
    heartbeat_hz: float
    joint_controller_id: int  # pair 0's; pair p adds 3p
    uav_controller_id: int
    ugv_controller_id: int
    lost_link_timeout_s: float  # rvz serve: hold after this long without an obeyed setpoint
    lost_link_brake_1_s: float  # rvz serve: the UAV's braking gain k while holding, a = -k v
    controller_placement: ControllerPlacement | None = None  # None or SEPARATE: their own systems; ONBOARD
    downlink_delay_s: float = 0.0  # vehicle -> controllers
    uplink_delay_s: float = 0.0  # controllers -> vehicle
    jitter_s: float = 0.0  # extra delay drawn on [0, jitter_s]
    jitter_distribution: JitterDistribution = JitterDistribution.UNIFORM
    loss_probability: float = 0.0  # long-run fraction lost (Gilbert-Elliott)
    loss_burst_length: float = 1.0  # 1: independent losses
    reorder: bool = False  # False: each sender's packets arrive in order

    @property
    def impaired(self) -> bool:
        """Whether packets can be delayed or lost (all defaults: a perfect link, today's runs)."""
        return self.round_trip_delay_s > 0 or self.jitter_s > 0 or self.loss_probability > 0

    @property
    def round_trip_delay_s(self) -> float:
        return self.downlink_delay_s + self.uplink_delay_s

    @property
    def tick_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True, slots=True)
class UavSpec:
    position_m: Vec3  # start, paper frame
    heading_rad: float  # initial yaw, counter-clockwise from east
    system_id: int
    mass_kg: float
    inertia_kg_m2: Vec3
    arm_length_m: float
    gravity_m_s2: float
    attitude_kp_1_s2: float
    attitude_kd_1_s: float
    yaw_kp_1_s2: float
    yaw_kd_1_s: float
    lands_on: int  # system id of the UGV it lands on (resolved: the only UGV when the file leaves it out)
    controller_id: int | None = None  # its consensus controller's system id; None: derived (ControllerIds)
    deck_slot_m: tuple[float, float] = (0.0, 0.0)  # s_i: its landing point's offset from its UGV (paper frame)
    max_thrust_to_weight: float | None = None  # actuator limits (rvzcli.onboard.limits); None: none
    max_tilt_rad: float | None = None  # None: 35 degrees
    max_body_rate_rad_s: float | None = None
    motor_time_constant_s: float | None = None  # None: 0, no lag
    drag_coefficient_kg_s: float | None = None  # None: 0, no drag
    autopilot: Autopilot | None = None  # whose flight modes (rvzcli.onboard.flight_modes); None: generic


@dataclass(frozen=True, slots=True)
class UgvSpec:
    position_m: tuple[float, float]  # start (x, y), paper frame; z = 0
    heading_rad: float
    system_id: int
    x_icr_m: float
    x0_m: float
    rendezvous_point_m: Vec3  # its p_r (resolved: [rendezvous] point_m when the file leaves it out)
    controller_id: int | None = None  # its consensus controller's system id; None: derived (ControllerIds)
    knows_rendezvous: bool = True  # b_j: its consensus controller knows p_r
    formation_offset_m: tuple[float, float] = (0.0, 0.0)  # d_j: it meets its UAVs at p_r + d_j

    @property
    def slot_m(self) -> tuple[float, float]:
        """Its place at the rendezvous, p_r + d_j (paper frame, x and y)."""
        return (self.rendezvous_point_m[0] + self.formation_offset_m[0],
                self.rendezvous_point_m[1] + self.formation_offset_m[1])
    max_speed_m_s: float | None = None  # actuator limits (rvzcli.onboard.limits); None: none
    max_accel_m_s2: float | None = None
    max_yaw_rate_rad_s: float | None = None
    autopilot: Autopilot | None = None  # whose flight modes (rvzcli.onboard.flight_modes); None: generic


@dataclass(frozen=True, slots=True)
class RendezvousSpec:
    point_m: Vec3
    landing_altitude_m: float
    landing_altitude_tolerance_m: float
    landing_position_tolerance_m: float


@dataclass(frozen=True, slots=True)
class ConsensusSpec:
    k1: float
    k2: float
    k3: float
    k4: float
    k5: float = 0.03  # fleets: gain on the formation errors to the graph neighbours
    ugv_graph: tuple[tuple[int, int], ...] = ()  # undirected edges between UGV system ids


@dataclass(frozen=True, slots=True)
class JointSpec:
    k_r: float
    lqr_q: tuple[float, float]
    lqr_r: tuple[float, float]


@dataclass(frozen=True, slots=True)
class DescentSpec:
    kp: float
    kd: float
    trigger_distance_m: float


@dataclass(frozen=True, slots=True)
class SensorsSpec:
    """[sensors]: what LOCAL_POSITION_NED reports is truth + bias + noise (paper frame; rvzcli.onboard.sensors)."""

    position_noise_m: Vec3 = (0.0, 0.0, 0.0)
    velocity_noise_m_s: Vec3 = (0.0, 0.0, 0.0)
    position_bias_walk_m_sqrt_s: float = 0.0
    velocity_bias_walk_m_s_sqrt_s: float = 0.0

    @property
    def active(self) -> bool:
        return any(v != 0.0 for v in (*self.position_noise_m, *self.velocity_noise_m_s,
                                      self.position_bias_walk_m_sqrt_s, self.velocity_bias_walk_m_s_sqrt_s))


@dataclass(frozen=True, slots=True)
class WindSpec:
    """[wind]: steady wind and Dryden turbulence (rvzcli.models.wind)."""

    velocity_m_s: Vec3 = (0.0, 0.0, 0.0)
    turbulence_intensity_m_s: Vec3 = (0.0, 0.0, 0.0)
    turbulence_scale_length_m: Vec3 = (36.5, 36.5, 5.0)
    turbulence_airspeed_m_s: float | None = None  # None: the steady wind's speed, at least 1 m/s

    @property
    def active(self) -> bool:
        return any(v != 0.0 for v in (*self.velocity_m_s, *self.turbulence_intensity_m_s))

    @property
    def airspeed_m_s(self) -> float:
        if self.turbulence_airspeed_m_s is not None:
            return self.turbulence_airspeed_m_s
        return max(1.0, math.hypot(*self.velocity_m_s))


class ControllerIds(NamedTuple):
    """The MAVLink system ids of one pair's controllers."""

    joint: int
    uav: int  # the UAV's consensus controller
    ugv: int  # the UGV's consensus controller


# The dataclass each section's keys build (field names = key names; a test checks they agree).
SECTION_TYPES: dict[str, type] = {
    "sim": SimSpec, "link": LinkSpec, "uav": UavSpec, "ugv": UgvSpec, "rendezvous": RendezvousSpec,
    "obstacles": Obstacle, "avoidance": AvoidanceParams, "consensus": ConsensusSpec, "joint": JointSpec,
    "descent": DescentSpec, "home": Geodetic, "sensors": SensorsSpec, "wind": WindSpec,
    "field": obstacle_fields.FieldSpec,
}


@dataclass(frozen=True, slots=True, init=False)
class Experiment:
    name: str
    description: str
    sim: SimSpec
    link: LinkSpec
    uavs: tuple[UavSpec, ...]
    ugvs: tuple[UgvSpec, ...]
    rendezvous: RendezvousSpec
    obstacles: tuple[Obstacle, ...]
    avoidance: AvoidanceParams
    consensus: ConsensusSpec
    joint: JointSpec
    descent: DescentSpec
    home: Geodetic  # where the paper frame's origin is on the Earth (GLOBAL_POSITION_INT)
    source: str = field(default="<memory>", compare=False)
    sensors: SensorsSpec = SensorsSpec()  # [sensors]: left out, exact reports
    wind: WindSpec = WindSpec()  # [wind]: left out, still air

    def __init__(self, name: str, description: str, sim: SimSpec, link: LinkSpec, uavs: Sequence[UavSpec],
                 ugvs: Sequence[UgvSpec], rendezvous: RendezvousSpec, obstacles: Sequence[Obstacle],
                 avoidance: AvoidanceParams, consensus: ConsensusSpec, joint: JointSpec, descent: DescentSpec,
                 home: Geodetic, source: str = "<memory>", *, uav: UavSpec | None = None,
                 ugv: UgvSpec | None = None, sensors: SensorsSpec = SensorsSpec(),
                 wind: WindSpec = WindSpec()) -> None:
        """`uav=`/`ugv=` replace the only vehicle, so single-pair code's
        `dataclasses.replace(exp, uav=...)` keeps working (an error when there are several)."""
        if uav is not None:
            _only(uavs, "UAV", source)  # replacing the only UAV needs there to be only one
            uavs = (uav,)
        if ugv is not None:
            _only(ugvs, "UGV", source)
            ugvs = (ugv,)
        given = locals()
        for f in fields(Experiment):
            value = given[f.name]
            object.__setattr__(self, f.name, tuple(value) if f.name in ("uavs", "ugvs", "obstacles") else value)

    @property
    def uav(self) -> UavSpec:
        """The only UAV; an ExperimentError when the file has several (single-pair code)."""
        return _only(self.uavs, "UAV", self.source)

    @property
    def ugv(self) -> UgvSpec:
        """The only UGV; an ExperimentError when the file has several (single-pair code)."""
        return _only(self.ugvs, "UGV", self.source)

    @property
    def pairs(self) -> tuple[tuple[UavSpec, UgvSpec], ...]:
        """(UAV, the UGV it lands on), in the order of the UAV entries; pair p is index p. Several
        UAVs may land on one UGV (it is then in several pairs)."""
        by_id = {g.system_id: g for g in self.ugvs}
        return tuple((u, by_id[u.lands_on]) for u in self.uavs)

    @property
    def ugv_order(self) -> tuple[UgvSpec, ...]:
        """The UGVs in the engine's order: those that UAVs land on, in the order of their first UAV,
        then the others in the file's order (one UAV per UGV: the pairs' order)."""
        by_id = {g.system_id: g for g in self.ugvs}
        carrying = dict.fromkeys(u.lands_on for u in self.uavs)
        return tuple(by_id[i] for i in carrying) + tuple(g for g in self.ugvs if g.system_id not in carrying)

    @property
    def is_fleet(self) -> bool:
        """More than independent pairs: a UGV graph, a UGV with several UAVs or none, vehicles that
        avoid each other, or a formation offset or deck slot."""
        return bool(self.consensus.ugv_graph) or len(self.ugvs) != len(self.uavs) \
            or self.avoidance.vehicle_safe_distance_m > 0 or self.avoidance.vehicle_radius_m > 0 \
            or any(g.formation_offset_m != (0.0, 0.0) or not g.knows_rendezvous for g in self.ugvs) \
            or any(u.deck_slot_m != (0.0, 0.0) for u in self.uavs)

    def ugv_controller_id(self, ugv_index: int) -> int:
        """System id of the consensus controller of the UGV `ugv_index` (from 0) of `ugv_order`:
        [link] ugv_controller_id + 3 * ugv_index, or the UGV's own `controller_id` (onboard: its id)."""
        ugv, li = self.ugv_order[ugv_index], self.link
        if li.controller_placement is ControllerPlacement.ONBOARD:
            return ugv.system_id
        return ugv.controller_id if ugv.controller_id is not None else li.ugv_controller_id + IDS_PER_PAIR * ugv_index

    def controller_ids(self, pair_index: int) -> ControllerIds:
        """System ids of pair `pair_index`'s (from 0) controllers: [link] ids + 3 * pair_index, or
        the vehicle's own `controller_id` for its consensus controller (the UGV's: `ugv_controller_id`)."""
        uav, ugv = self.pairs[pair_index]
        step, li = IDS_PER_PAIR * pair_index, self.link
        ugv_id = self.ugv_controller_id([g.system_id for g in self.ugv_order].index(ugv.system_id))
        if li.controller_placement is ControllerPlacement.ONBOARD:  # on the companion computers (component 191)
            return ControllerIds(ugv.system_id, uav.system_id, ugv_id)
        return ControllerIds(
            li.joint_controller_id + step,
            uav.controller_id if uav.controller_id is not None else li.uav_controller_id + step,
            ugv_id,
        )

    def without_obstacles(self) -> Experiment:
        return replace(self, name=f"{self.name}-no-obstacles", obstacles=())

    def replace(self, overrides: Mapping[str, Any] | None = None, /, **keys: Any) -> Experiment:
        """This experiment with dotted keys replaced, as `rvz sweep --set` takes them
        (`exp.replace({"consensus.k1": 0.05, "obstacles.2.position_m.z": 2.0})`), validated as a file
        is; an invalid value raises the file's ExperimentError, naming `<source> with KEY=VALUE`."""
        return override_experiment(self, {**(overrides or {}), **keys})

    @property
    def substeps_per_tick(self) -> int:
        return round(self.link.tick_s / self.sim.step_s)


def require_one_pair(exp: Experiment) -> Experiment:
    """`exp` if it has one UAV and one UGV, else its one-line ExperimentError. The engine flies one
    pair for now; commands that write a run call this before they write anything."""
    _only(exp.uavs, "UAV", exp.source)
    _only(exp.ugvs, "UGV", exp.source)
    return exp


def _only(vehicles: Sequence[_V], kind: str, source: str) -> _V:
    if len(vehicles) != 1:
        raise ExperimentError(f"{source}: this experiment has {len(vehicles)} {kind}s; this command flies "
                              f"exactly one UAV-UGV pair")
    return vehicles[0]


# ----------------------------------------------------------------------------------------- reading


def _error(source: str, label: str, key: str | None, message: str) -> ExperimentError:
    """'<file>: [section] key: message'; `label` is the section as the file spells it ("uav 2")."""
    where = f"[{label}]" + (f" {key}" if key else "")
    return ExperimentError(f"{source}: {where}: {message}")


def read_experiment_text(path: Path) -> str:
    """An experiment file's text (UTF-8, a byte-order mark allowed); a missing, unreadable or
    non-regular file (a FIFO, a device) is one ExperimentError line."""
    try:
        if path.exists() and not path.is_file():
            raise ExperimentError(f"{path}: not a regular file")
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ExperimentError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ExperimentError(f"{path}: cannot read: {exc}") from None


def load_experiment(path: Path) -> Experiment:
    """Read and validate an experiment file."""
    return parse_experiment(read_experiment_text(path), str(path))


def parse_experiment(text: str, source: str = "<string>") -> Experiment:
    return parse_experiment_data(load_raw(text, source), source)


def load_raw(text: str, source: str = "<string>") -> dict[str, Any]:
    """The TOML document as plain Python data, before validation (for overrides, then
    `parse_experiment_data`)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"{source}: not valid TOML: {exc}") from None


def read_table(declared: Section, table: Any, label: str, source: str) -> dict[str, Any]:
    """One table's keys, checked and converted as the schema declares; a key left out gets its
    default (None for a Derived one, resolved by the caller). Missing, mistyped and unknown keys
    are one ExperimentError line."""
    if not isinstance(table, Mapping):
        raise _error(source, label, None, "must be a table")
    values: dict[str, Any] = {}
    for key in declared.keys:
        if key.name not in table:
            if key.required:
                raise _error(source, label, key.name, "missing key")
            values[key.name] = None if isinstance(key.default, Derived) else key.default
            continue
        try:
            values[key.name] = key.parse(table[key.name])
        except BadValue as exc:
            raise _error(source, label, key.name, str(exc)) from None
    unknown = sorted(set(table) - set(declared.key_names))
    if unknown:
        raise _error(source, label, unknown[0], "unknown key (check its spelling against experiments/scenario1.toml)")
    return values


def section_entries(data: Mapping[str, Any], declared: Section, source: str) -> list[tuple[str, Any]]:
    """(label, table) of each entry of a section: one for a table, one per entry of an array
    ("obstacles 2"), none for an optional section left out."""
    name = declared.name
    raw = data.get(name)
    if raw is None:
        if declared.required:
            raise ExperimentError(f"{source}: [{name}]: missing section")
        return []
    if not declared.array or (declared.table_allowed and isinstance(raw, Mapping)):
        return [(name, raw)]
    if not isinstance(raw, list):
        spelling = f"a table ([{name}]) or an array of tables" if declared.table_allowed else "an array of tables"
        raise ExperimentError(f"{source}: [[{name}]]: must be {spelling} ([[{name}]])")
    if declared.required and not raw:
        raise ExperimentError(f"{source}: [[{name}]]: must have at least one entry")
    return [(f"{name} {index + 1}", table) for index, table in enumerate(raw)]


def _read_section(data: Mapping[str, Any], name: str, source: str) -> list[tuple[str, dict[str, Any]]]:
    declared = schema_section(name)
    return [(label, read_table(declared, table, label, source))
            for label, table in section_entries(data, declared, source)]


def _read_single(data: Mapping[str, Any], name: str, source: str) -> Any:
    """A one-table section as its dataclass (an optional one left out: its defaults)."""
    tables = _read_section(data, name, source)
    if not tables:
        return SECTION_TYPES[name]()
    [(_, values)] = tables
    return SECTION_TYPES[name](**values)


def parse_experiment_data(data: Mapping[str, Any], source: str = "<data>") -> Experiment:
    """Validate raw TOML data (as `tomllib` gives it) into an Experiment; the same checks as a file."""
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ExperimentError(f"{source}: [{unknown[0]}]: unknown section")
    for declared in SCHEMA:
        section_entries(data, declared, source)  # every required section is there, each of the right shape
    [(_, names)] = _read_section(data, "experiment", source)
    sim, link = _read_single(data, "sim", source), _read_single(data, "link", source)
    _check_link(link, sim, source)
    rendezvous = _read_single(data, "rendezvous", source)
    if rendezvous.point_m[2] != 0.0:  # the UGV drives on z = 0 and the UAV lands on it: p_r is a ground point
        raise ExperimentError(f"{source}: [rendezvous] point_m: z must be 0 (p_r is where the UGV meets the UAV "
                              f"on the ground), got {rendezvous.point_m[2]:g}")
    uavs, ugvs = _read_vehicles(data, rendezvous.point_m, source)
    obstacles = [_obstacle(values, label, source) for label, values in _read_section(data, "obstacles", source)]
    obstacles += _field(data, uavs, ugvs, source)
    _check_obstacles(obstacles, uavs, ugvs, source)
    singles = {name: _read_single(data, name, source) for name in ("avoidance", "consensus", "joint", "descent",
                                                                    "home", "sensors", "wind")}
    if singles["wind"].active and not any(u.drag_coefficient_kg_s for _, u in uavs):
        raise _error(source, "wind", None, "the wind acts on a UAV through its drag: set [uav] "
                     "drag_coefficient_kg_s > 0")
    _check_graph(singles["consensus"], ugvs, source)
    exp = Experiment(names["name"], names["description"], sim, link, [u for _, u in uavs], [g for _, g in ugvs],
                     rendezvous, obstacles, source=source, **singles)
    _check_system_ids(exp, [label for label, _ in uavs], [label for label, _ in ugvs])
    return exp


def _check_link(link: LinkSpec, sim: SimSpec, source: str) -> None:
    ticks = (1.0 / link.rate_hz) / sim.step_s
    if ticks < 0.999 or abs(ticks - round(ticks)) > 1e-6 * ticks:
        raise _error(source, "link", "rate_hz", f"the link period 1/rate_hz = {1 / link.rate_hz:g} s must be a "
                     f"whole multiple of [sim] step_s = {sim.step_s:g} s")
    if link.heartbeat_hz > link.rate_hz:
        raise _error(source, "link", "heartbeat_hz", "must not exceed rate_hz")


def _read_vehicles(data: Mapping[str, Any], default_point: Vec3,
                   source: str) -> tuple[list[tuple[str, UavSpec]], list[tuple[str, UgvSpec]]]:
    """(label, spec) of every UAV and UGV, with `lands_on` and `rendezvous_point_m` resolved."""
    uav_tables, ugv_tables = _read_section(data, "uav", source), _read_section(data, "ugv", source)
    _check_unique(source, [(f"[{label}] system_id", t["system_id"]) for label, t in (*uav_tables, *ugv_tables)])
    ugvs = [(label, UgvSpec(**_resolved(values, "rendezvous_point_m", default_point)))
            for label, values in ugv_tables]
    ugv_ids = [g.system_id for _, g in ugvs]
    slots: dict[tuple[int, tuple[float, float]], str] = {}  # (UGV system id, deck slot) -> the UAV's label
    uavs = []
    for label, values in uav_tables:
        uav = UavSpec(**_resolved(values, "lands_on", _lands_on(values["lands_on"], ugv_ids, label, source)))
        if uav.position_m[2] <= 0:
            raise _error(source, label, "position_m",
                         f"the UAV must start above the ground (z > 0), got z = {uav.position_m[2]:g}")
        slot = (uav.lands_on, uav.deck_slot_m)
        if slot in slots:
            raise _error(source, label, "deck_slot_m", f"[{slots[slot]}] already lands on UGV {uav.lands_on}'s deck "
                         f"slot {list(uav.deck_slot_m)} (UAV {uav.system_id} and the other need different slots)")
        slots[slot] = label
        uavs.append((label, uav))
    return uavs, ugvs


def _check_graph(consensus: ConsensusSpec, ugvs: Sequence[tuple[str, UgvSpec]], source: str) -> None:
    """[consensus] ugv_graph names known UGVs, and every UGV is joined to one that knows p_r."""
    ids = {g.system_id for _, g in ugvs}
    neighbours: dict[int, set[int]] = {i: set() for i in ids}
    for a, b in consensus.ugv_graph:
        unknown = [i for i in (a, b) if i not in ids]
        if unknown:
            raise _error(source, "consensus", "ugv_graph", f"edge [{a}, {b}] names {unknown[0]}, which is no UGV's "
                         f"system id (UGV system ids: {', '.join(str(i) for i in sorted(ids))})")
        neighbours[a].add(b)
        neighbours[b].add(a)
    informed = {g.system_id for _, g in ugvs if g.knows_rendezvous}
    reached, frontier = set(informed), list(informed)
    while frontier:
        for k in neighbours[frontier.pop()] - reached:
            reached.add(k)
            frontier.append(k)
    for label, g in ugvs:
        if g.system_id not in reached:
            raise _error(source, label, "knows_rendezvous", f"UGV {g.system_id} is not joined on [consensus] ugv_graph "
                         "to any UGV that knows p_r (knows_rendezvous = true), so it cannot find the rendezvous")


def _resolved(values: dict[str, Any], key: str, default: Any) -> dict[str, Any]:
    """`values` with a Derived key left out of the file (None) set to `default`."""
    return {**values, key: default} if values[key] is None else values


def _lands_on(value: int | None, ugv_ids: Sequence[int], label: str, source: str) -> int:
    """A UAV's `lands_on`, checked; left out, the only UGV."""
    ids = ", ".join(str(i) for i in ugv_ids)
    if value is None:
        if len(ugv_ids) == 1:
            return ugv_ids[0]
        raise _error(source, label, "lands_on", f"missing key (required when there are several UGVs: {ids})")
    if value not in ugv_ids:
        raise _error(source, label, "lands_on", f"no UGV has system id {value} (UGV system ids: {ids})")
    return value


def _field(data: Mapping[str, Any], uavs: Sequence[tuple[str, UavSpec]], ugvs: Sequence[tuple[str, UgvSpec]],
           source: str) -> list[Obstacle]:
    """The obstacles of the [field] section, if the file has one (rvzcli.config.fields)."""
    entries = _read_section(data, "field", source)
    if not entries:
        return []
    spec = obstacle_fields.FieldSpec(**entries[0][1])
    for key in ("radius_range_m", "height_range_m"):
        low, high = getattr(spec, key)
        if low > high:
            raise _error(source, "field", key, f"the first entry is the least, got [{low:g}, {high:g}]")
    region = spec.region_m
    if region is not None and not (region[0] < region[2] and region[1] < region[3]):
        raise _error(source, "field", "region_m", "must be [x_min, y_min, x_max, y_max] with x_min < x_max and "
                     f"y_min < y_max, got {list(region)}")
    starts = [u.position_m[:2] for _, u in uavs] + [g.position_m for _, g in ugvs]
    points = [g.rendezvous_point_m[:2] for _, g in ugvs]
    return obstacle_fields.generate(spec, starts, points, (ugvs[0][1].position_m, ugvs[0][1].rendezvous_point_m[:2]))


_SHAPE_KEYS = {Shape.SPHERE: ("radius_m",), Shape.CYLINDER: ("radius_m", "height_m"),
               Shape.BOX: ("size_m", "yaw_rad")}


def _obstacle(values: dict[str, Any], label: str, source: str) -> Obstacle:
    """One [[obstacles]] entry: the keys its shape needs are there, the others left out."""
    shape = values["shape"]
    for key in ("radius_m", "height_m", "size_m"):
        if key in _SHAPE_KEYS[shape] and values[key] is None:
            raise _error(source, label, key, f"missing key (a {shape.value} needs it)")
        if key not in _SHAPE_KEYS[shape] and values[key] is not None:
            raise _error(source, label, key, f"a {shape.value} has no {key} (a {shape.value} takes "
                         f"{', '.join(_SHAPE_KEYS[shape])})")
    if shape is not Shape.BOX and values["yaw_rad"] != 0.0:
        raise _error(source, label, "yaw_rad", f"a {shape.value} has no yaw_rad (only a box does)")
    return Obstacle(**values)


def obstacle_distance(obstacle: Obstacle, p: Sequence[float]) -> float:
    """The signed distance [m] from point p to the obstacle's surface at t = 0 (rvzcli.core.shapes)."""
    if obstacle.shape is Shape.SPHERE:
        return math.dist(p, obstacle.position_m) - obstacle.radius_m  # type: ignore[operator]
    from rvzcli.core.shapes import row, surface  # numba: only for the shapes that need it

    return float(surface.distance(row.obstacle_rows([obstacle])[0], *(float(c) for c in p))[0])


def _check_obstacles(obstacles: Sequence[Obstacle], uavs: Sequence[tuple[str, UavSpec]],
                     ugvs: Sequence[tuple[str, UgvSpec]], source: str) -> None:
    """No obstacle may contain a vehicle's start (the virtual force is singular inside)."""
    starts = [("UAV" if len(uavs) == 1 else f"UAV {u.system_id}", u.position_m) for _, u in uavs]
    starts += [("UGV" if len(ugvs) == 1 else f"UGV {g.system_id}", (g.position_m[0], g.position_m[1], 0.0))
               for _, g in ugvs]
    for index, obstacle in enumerate(obstacles):
        for who, p in starts:
            if obstacle_distance(obstacle, p) <= 0.0:
                raise _error(source, f"obstacles {index + 1}", "position_m",
                             f"the obstacle already contains the {who}'s start {list(p)}")


def _check_system_ids(exp: Experiment, uav_labels: Sequence[str], ugv_labels: Sequence[str]) -> None:
    """Every vehicle and controller has its own system id, 1..255."""
    ids = [(f"[{label}] system_id", u.system_id) for label, u in zip(uav_labels, exp.uavs, strict=True)]
    ids += [(f"[{label}] system_id", g.system_id) for label, g in zip(ugv_labels, exp.ugvs, strict=True)]
    ugv_label = {g.system_id: label for label, g in zip(ugv_labels, exp.ugvs, strict=True)}
    onboard = exp.link.controller_placement is ControllerPlacement.ONBOARD  # they share their vehicles' ids
    order = [g.system_id for g in exp.ugv_order]
    named: set[int] = set()  # UGVs whose controller id is listed (a UGV of several pairs once)
    for p, (uav, ugv) in enumerate([] if onboard else exp.pairs):
        own = {"uav": (uav.controller_id, uav_labels[p]), "ugv": (ugv.controller_id, ugv_label[ugv.system_id])}
        for role, value in exp.controller_ids(p)._asdict().items():
            if role == "ugv" and ugv.system_id in named:
                continue
            if role == "ugv":
                named.add(ugv.system_id)
            step = IDS_PER_PAIR * (order.index(ugv.system_id) if role == "ugv" else p)
            override, label = own.get(role, (None, ""))
            if override is not None:
                ids.append((f"[{label}] controller_id", value))
            elif step == 0:
                ids.append((f"[link] {role}_controller_id", value))
            else:
                ids.append((f"pair {p + 1}'s {role} controller ([link] {role}_controller_id + {step})", value))
    for j, g in enumerate([] if onboard else exp.ugv_order):
        if g.system_id not in named:
            where = f"[{ugv_label[g.system_id]}] controller_id" if g.controller_id is not None else \
                f"[{ugv_label[g.system_id]}]'s controller ([link] ugv_controller_id + {IDS_PER_PAIR * j})"
            ids.append((where, exp.ugv_controller_id(j)))
    _check_unique(exp.source, ids)


def _check_unique(source: str, ids: Sequence[tuple[str, int]]) -> None:
    seen: dict[int, str] = {}
    for key, value in ids:
        if value > 255:
            raise ExperimentError(f"{source}: {key}: would be system id {value}; MAVLink has 255 system ids per link")
        if value in seen:
            raise ExperimentError(f"{source}: {key}: system id {value} is already used by {seen[value]}")
        seen[value] = key
# --------------------------------------------------------------------------------------- overrides

VECTOR_COMPONENTS = ("x", "y", "z")


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any], source: str = "<data>") -> dict[str, Any]:
    """A deep copy of raw TOML data with dotted keys replaced; validate the result with
    `parse_experiment_data`.

    Keys: `section.key` (`consensus.k4`), `obstacles.N.key` with N counted from 1 as in the error
    messages (`obstacles.2.position_m`; likewise `uav.N.key` and `ugv.N.key` when the file lists
    several vehicles as [[uav]]/[[ugv]]), and a `.x`/`.y`/`.z` suffix for one entry of a vector
    (`uav.position_m.z`, `obstacles.1.position_m.x`).
    """
    out = copy.deepcopy(dict(data))
    for dotted, value in overrides.items():
        _set_dotted(out, dotted, value, source)
    return out


def override_text(value: Any) -> str:
    """An override value as messages and sweep.csv write it: numbers as repr, text as is, else JSON."""
    if isinstance(value, float | int) and not isinstance(value, bool):
        return repr(value)
    return value if isinstance(value, str) else json.dumps(value)


def overridden_source(source: str, overrides: Mapping[str, Any]) -> str:
    """`scenario1.toml with consensus.k4=0.1, descent.kp=0.02`: how errors name an overridden experiment."""
    text = ", ".join(f"{k}={override_text(v)}" for k, v in overrides.items())
    return f"{source} with {text}" if text else source


def override_experiment(exp: Experiment, overrides: Mapping[str, Any]) -> Experiment:
    """`exp` with dotted keys replaced: its TOML data, `apply_overrides`, the file's validation."""
    source = overridden_source(exp.source, overrides)
    return parse_experiment_data(apply_overrides(load_raw(to_toml(exp), source), overrides, source), source)


def _set_dotted(data: dict[str, Any], dotted: str, value: Any, source: str) -> None:
    def error(message: str) -> ExperimentError:
        return ExperimentError(f"{source}: {dotted}: {message}")

    parts = dotted.split(".")
    if len(parts) < 2 or not all(parts):
        raise error("a key is section.key, e.g. consensus.k4 or obstacles.1.position_m")
    section, rest = parts[0], parts[1:]
    if section == "obstacles" or (section in SECTIONS and isinstance(data.get(section), list)):
        entries = data.get(section, [])
        count = len(entries) if isinstance(entries, list) else 0
        if not rest[0].isdigit() or not 1 <= int(rest[0]) <= count:
            what = "obstacles" if section == "obstacles" else f"[[{section}]] entries"
            raise error(f"{what} are numbered 1 to {count} in this experiment, got {rest[0]!r}")
        table, rest = entries[int(rest[0]) - 1], rest[1:]
    elif section in SECTIONS and isinstance(data.get(section), dict):
        table = data[section]
    elif section in SECTIONS and section not in data and not schema_section(section).required:
        table = data[section] = {}  # an optional section the file leaves out ([sensors], [wind])
    else:
        raise error(f"the experiment has no section [{section}] (sections: {', '.join(SECTIONS)})")
    if not isinstance(table, dict):
        raise error(f"[{section}] entry {parts[1]} is not a table")
    if len(rest) == 1:
        table[rest[0]] = value
        return
    if len(rest) != 2 or rest[1] not in VECTOR_COMPONENTS:
        raise error("after the key only a vector component x, y or z may follow")
    key, index = rest[0], VECTOR_COMPONENTS.index(rest[1])
    current = table.get(key)
    declared = schema_section(section).key(key) if section in SECTIONS else None
    if current is None and declared is not None and isinstance(declared.default, tuple):
        current = list(declared.default)  # a vector the file leaves at its default ([wind] velocity_m_s)
    if not isinstance(current, list) or index >= len(current):
        raise error(f"{key} is not a vector with a {rest[1]} component")
    table[key] = [*current[:index], value, *current[index + 1:]]




# ----------------------------------------------------------------------------------------- writing


def _derived_default(exp: Experiment, section: str, key: str) -> Any:
    """What a Derived key resolves to when the file leaves it out: a one-vehicle [uav]/[ugv] table
    leaves such a key out when it has that value (so it is written as before several vehicles
    existed); [[uav]]/[[ugv]] entries spell out lands_on and rendezvous_point_m."""
    several = len(exp.uavs) > 1 or len(exp.ugvs) > 1
    if (section, key) == ("ugv", "rendezvous_point_m") and not several:
        return exp.rendezvous.point_m
    if (section, key) == ("uav", "lands_on") and not several:
        return exp.ugvs[0].system_id
    return None  # controller_id: None in the dataclass means derived


def _table_of(exp: Experiment, declared: Section, spec: Any) -> dict[str, Any]:
    table = {}
    for key in declared.keys:
        value = getattr(spec, key.name)
        if isinstance(key.default, Derived) and value == _derived_default(exp, declared.name, key.name):
            continue
        if key.quiet and value == key.default:
            continue
        table[key.name] = key.kind.to_toml(value)
    return table


def _section_specs(exp: Experiment, name: str) -> tuple[Any, ...]:
    """The objects holding a section's keys: the Experiment itself for [experiment]."""
    if name == "experiment":
        return (exp,)
    value = getattr(exp, {"uav": "uavs", "ugv": "ugvs"}.get(name, name))
    return value if isinstance(value, tuple) else (value,)


def to_toml(exp: Experiment) -> str:
    """The fully resolved experiment, in the same layout as the files in experiments/: one vehicle
    each as [uav]/[ugv] tables, several as [[uav]]/[[ugv]] arrays; obstacles last."""
    doc = tomlkit.document()
    doc.add(tomlkit.comment(f"Resolved experiment as run by rvz (from {exp.source})."))
    for declared in (*(s for s in SCHEMA if s.name not in ("obstacles", "field")), schema_section("obstacles")):
        specs = _section_specs(exp, declared.name)
        if not declared.required and not declared.array and specs == (SECTION_TYPES[declared.name](),):
            continue  # an optional section at its defaults is left out, as the file may leave it out
        tables = [_table_of(exp, declared, spec) for spec in specs]
        if declared.array and not (declared.table_allowed and len(tables) == 1):
            entries = tomlkit.aot()
            for table in tables:
                entries.append(tomlkit.item(table))
            doc[declared.name] = entries
        else:
            doc[declared.name] = tables[0]
    return tomlkit.dumps(doc)

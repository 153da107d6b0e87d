"""Experiment files: TOML in, validated frozen dataclasses out, and back to TOML.

Every parameter of a run lives in the file with its unit in the key name. Errors name the file and
the key in one line (`ExperimentError`), so the CLI can print them and exit with code 2.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import tomlkit

from rvzcli.control.avoidance import AvoidanceParams, Clearance, Obstacle
from rvzcli.core.errors import RvzError
from rvzcli.core.frames import Geodetic
from rvzcli.core.signals import Vec3


class ExperimentError(RvzError):
    """A problem with an experiment file; the message is one line naming the file and the key."""


@dataclass(frozen=True, slots=True)
class SimSpec:
    duration_s: float
    step_s: float
    epoch_unix_s: int
    divergence_distance_m: float


@dataclass(frozen=True, slots=True)
class LinkSpec:
    rate_hz: float
    heartbeat_hz: float
    joint_controller_id: int
    uav_controller_id: int
    ugv_controller_id: int
    lost_link_timeout_s: float  # rvz serve: hold after this long without an obeyed setpoint
    lost_link_brake_1_s: float  # rvz serve: the UAV's braking gain k while holding, a = -k v

    @property
    def tick_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True, slots=True)
class UavSpec:
    position_m: Vec3
    heading_rad: float
    system_id: int
    mass_kg: float
    inertia_kg_m2: Vec3
    arm_length_m: float
    gravity_m_s2: float
    attitude_kp_1_s2: float
    attitude_kd_1_s: float
    yaw_kp_1_s2: float
    yaw_kd_1_s: float


@dataclass(frozen=True, slots=True)
class UgvSpec:
    position_m: tuple[float, float]
    heading_rad: float
    system_id: int
    x_icr_m: float
    x0_m: float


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
class Experiment:
    name: str
    description: str
    sim: SimSpec
    link: LinkSpec
    uav: UavSpec
    ugv: UgvSpec
    rendezvous: RendezvousSpec
    obstacles: tuple[Obstacle, ...]
    avoidance: AvoidanceParams
    consensus: ConsensusSpec
    joint: JointSpec
    descent: DescentSpec
    home: Geodetic  # where the paper frame's origin is on the Earth (GLOBAL_POSITION_INT)
    source: str = field(default="<memory>", compare=False)

    def without_obstacles(self) -> Experiment:
        return replace(self, name=f"{self.name}-no-obstacles", obstacles=())

    @property
    def substeps_per_tick(self) -> int:
        return round(self.link.tick_s / self.sim.step_s)


# ----------------------------------------------------------------------------------------- reading


class _Section:
    """Reads typed keys from one TOML table and remembers which ones were used."""

    def __init__(self, source: str, name: str, table: Any) -> None:
        self.source, self.name = source, name
        if not isinstance(table, Mapping):
            raise self.error(None, "must be a table")
        self.table = table
        self.used: set[str] = set()

    def error(self, key: str | None, message: str) -> ExperimentError:
        where = f"[{self.name}]" + (f" {key}" if key else "")
        return ExperimentError(f"{self.source}: {where}: {message}")

    def _get(self, key: str) -> Any:
        if key not in self.table:
            raise self.error(key, "missing key")
        self.used.add(key)
        return self.table[key]

    def number(self, key: str, check: Callable[[float], bool] | None = None, rule: str = "") -> float:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"must be a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        if check is not None and not check(value):
            raise self.error(key, f"must be {rule}, got {value:g}")
        return value

    def positive(self, key: str) -> float:
        return self.number(key, lambda v: v > 0, "> 0")

    def non_negative(self, key: str) -> float:
        return self.number(key, lambda v: v >= 0, ">= 0")

    def integer(self, key: str, low: int, high: int) -> int:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {value!r}")
        if not low <= value <= high:
            raise self.error(key, f"must be between {low} and {high}, got {value}")
        return value

    def vector(self, key: str, length: int, check: Callable[[float], bool] | None = None,
               rule: str = "") -> tuple[float, ...]:
        value = self._get(key)
        if not isinstance(value, list) or len(value) != length:
            raise self.error(key, f"must be a list of {length} numbers, got {value!r}")
        out = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(item):
                raise self.error(key, f"must be a list of {length} finite numbers, got {value!r}")
            if check is not None and not check(float(item)):
                raise self.error(key, f"every entry must be {rule}, got {value!r}")
            out.append(float(item))
        return tuple(out)

    def text(self, key: str, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        if default is not None and key not in self.table:
            return default
        value = self._get(key)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {value!r}")
        if choices and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def finish(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.error(unknown[0], "unknown key (check its spelling against experiments/scenario1.toml)")


SECTIONS = ("experiment", "sim", "link", "uav", "ugv", "rendezvous", "obstacles", "avoidance",
            "consensus", "joint", "descent", "home")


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


def parse_experiment_data(data: Mapping[str, Any], source: str = "<data>") -> Experiment:
    """Validate raw TOML data (as `tomllib` gives it) into an Experiment; the same checks as a file."""
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ExperimentError(f"{source}: [{unknown[0]}]: unknown section")
    for name in SECTIONS:
        if name not in data and name != "obstacles":
            raise ExperimentError(f"{source}: [{name}]: missing section")

    def section(name: str, table: Any = None) -> _Section:
        return _Section(source, name, data[name] if table is None else table)

    s = section("experiment")
    name, description = s.text("name"), s.text("description", default="")
    s.finish()

    s = section("sim")
    sim = SimSpec(s.positive("duration_s"), s.positive("step_s"),
                  s.integer("epoch_unix_s", 0, 2**40), s.positive("divergence_distance_m"))
    s.finish()

    s = section("link")
    link = LinkSpec(s.positive("rate_hz"), s.positive("heartbeat_hz"),
                    s.integer("joint_controller_id", 1, 255), s.integer("uav_controller_id", 1, 255),
                    s.integer("ugv_controller_id", 1, 255), s.positive("lost_link_timeout_s"),
                    s.positive("lost_link_brake_1_s"))
    ticks = (1.0 / link.rate_hz) / sim.step_s
    if ticks < 0.999 or abs(ticks - round(ticks)) > 1e-6 * ticks:
        raise s.error("rate_hz", f"the link period 1/rate_hz = {1 / link.rate_hz:g} s must be a whole "
                      f"multiple of [sim] step_s = {sim.step_s:g} s")
    if link.heartbeat_hz > link.rate_hz:
        raise s.error("heartbeat_hz", "must not exceed rate_hz")
    s.finish()

    s = section("uav")
    uav = UavSpec(
        position_m=s.vector("position_m", 3), heading_rad=s.number("heading_rad"),
        system_id=s.integer("system_id", 1, 255), mass_kg=s.positive("mass_kg"),
        inertia_kg_m2=s.vector("inertia_kg_m2", 3, lambda v: v > 0, "> 0"),
        arm_length_m=s.positive("arm_length_m"), gravity_m_s2=s.positive("gravity_m_s2"),
        attitude_kp_1_s2=s.positive("attitude_kp_1_s2"), attitude_kd_1_s=s.positive("attitude_kd_1_s"),
        yaw_kp_1_s2=s.positive("yaw_kp_1_s2"), yaw_kd_1_s=s.positive("yaw_kd_1_s"),
    )  # type: ignore[arg-type]
    if uav.position_m[2] <= 0:
        raise s.error("position_m", f"the UAV must start above the ground (z > 0), got z = {uav.position_m[2]:g}")
    s.finish()

    s = section("ugv")
    ugv = UgvSpec(
        position_m=s.vector("position_m", 2), heading_rad=s.number("heading_rad"),  # type: ignore[arg-type]
        system_id=s.integer("system_id", 1, 255), x_icr_m=s.number("x_icr_m"),
        x0_m=s.number("x0_m", lambda v: abs(v) > 1e-9, "non-zero (eq. 9 divides by x0)"),
    )
    s.finish()

    ids = {"[uav] system_id": uav.system_id, "[ugv] system_id": ugv.system_id,
           "[link] joint_controller_id": link.joint_controller_id,
           "[link] uav_controller_id": link.uav_controller_id,
           "[link] ugv_controller_id": link.ugv_controller_id}
    seen: dict[int, str] = {}
    for key, value in ids.items():
        if value in seen:
            raise ExperimentError(f"{source}: {key}: system id {value} is already used by {seen[value]}")
        seen[value] = key

    s = section("rendezvous")
    rendezvous = RendezvousSpec(
        point_m=s.vector("point_m", 3), landing_altitude_m=s.positive("landing_altitude_m"),  # type: ignore[arg-type]
        landing_altitude_tolerance_m=s.positive("landing_altitude_tolerance_m"),
        landing_position_tolerance_m=s.positive("landing_position_tolerance_m"),
    )
    if rendezvous.point_m[2] != 0.0:  # the UGV drives on z = 0 and the UAV lands on it: p_r is a ground point
        raise s.error("point_m", f"z must be 0 (p_r is where the UGV meets the UAV on the ground), "
                      f"got {rendezvous.point_m[2]:g}")
    s.finish()

    obstacles = []
    raw_obstacles = data.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        raise ExperimentError(f"{source}: [[obstacles]]: must be an array of tables ([[obstacles]])")
    for index, table in enumerate(raw_obstacles):
        s = section(f"obstacles {index + 1}", table)
        position = s.vector("position_m", 3)
        obstacle = Obstacle(position, s.positive("radius_m"))  # type: ignore[arg-type]
        s.finish()
        starts = {"UAV": uav.position_m, "UGV": (ugv.position_m[0], ugv.position_m[1], 0.0)}
        for who, p in starts.items():
            if math.dist(p, position) <= obstacle.radius_m:
                raise s.error("position_m", f"the obstacle already contains the {who}'s start {list(p)}")
        obstacles.append(obstacle)

    s = section("avoidance")
    avoidance = AvoidanceParams(
        fcr=s.non_negative("fcr"), safe_distance_m=s.positive("safe_distance_m"),
        clearance=Clearance(s.text("clearance", choices=tuple(c.value for c in Clearance))),
    )
    s.finish()

    s = section("consensus")
    consensus = ConsensusSpec(*(s.positive(k) for k in ("k1", "k2", "k3", "k4")))
    s.finish()

    s = section("joint")
    joint = JointSpec(
        k_r=s.non_negative("k_r"),
        lqr_q=s.vector("lqr_q", 2, lambda v: v > 0, "> 0 (Q must make the plant detectable)"),  # type: ignore[arg-type]
        lqr_r=s.vector("lqr_r", 2, lambda v: v > 0, "> 0 (R must be positive definite)"),  # type: ignore[arg-type]
    )
    s.finish()

    s = section("descent")
    descent = DescentSpec(s.positive("kp"), s.positive("kd"), s.positive("trigger_distance_m"))
    s.finish()

    s = section("home")
    home = Geodetic(s.number("latitude_deg", lambda v: -90.0 < v < 90.0, "strictly between -90 and 90"),
                    s.number("longitude_deg", lambda v: -180.0 <= v <= 180.0, "between -180 and 180"),
                    s.number("altitude_m", lambda v: -1000.0 <= v <= 100_000.0, "between -1000 and 100000"))
    s.finish()

    return Experiment(name, description, sim, link, uav, ugv, rendezvous, tuple(obstacles), avoidance,
                      consensus, joint, descent, home, source)


# --------------------------------------------------------------------------------------- overrides

VECTOR_COMPONENTS = ("x", "y", "z")


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any], source: str = "<data>") -> dict[str, Any]:
    """A deep copy of raw TOML data with dotted keys replaced; validate the result with
    `parse_experiment_data`.

    Keys: `section.key` (`consensus.k4`), `obstacles.N.key` with N counted from 1 as in the error
    messages (`obstacles.2.position_m`), and a `.x`/`.y`/`.z` suffix for one entry of a vector
    (`uav.position_m.z`, `obstacles.1.position_m.x`).
    """
    out = copy.deepcopy(dict(data))
    for dotted, value in overrides.items():
        _set_dotted(out, dotted, value, source)
    return out


def _set_dotted(data: dict[str, Any], dotted: str, value: Any, source: str) -> None:
    def error(message: str) -> ExperimentError:
        return ExperimentError(f"{source}: {dotted}: {message}")

    parts = dotted.split(".")
    if len(parts) < 2 or not all(parts):
        raise error("a key is section.key, e.g. consensus.k4 or obstacles.1.position_m")
    section, rest = parts[0], parts[1:]
    if section == "obstacles":
        obstacles = data.get("obstacles", [])
        count = len(obstacles) if isinstance(obstacles, list) else 0
        if not rest[0].isdigit() or not 1 <= int(rest[0]) <= count:
            raise error(f"obstacles are numbered 1 to {count} in this experiment, got {rest[0]!r}")
        table, rest = obstacles[int(rest[0]) - 1], rest[1:]
    elif section in SECTIONS and isinstance(data.get(section), dict):
        table = data[section]
    else:
        raise error(f"the experiment has no section [{section}] (sections: {', '.join(SECTIONS)})")
    if len(rest) == 1:
        table[rest[0]] = value
        return
    if len(rest) != 2 or rest[1] not in VECTOR_COMPONENTS:
        raise error("after the key only a vector component x, y or z may follow")
    key, index = rest[0], VECTOR_COMPONENTS.index(rest[1])
    current = table.get(key)
    if not isinstance(current, list) or index >= len(current):
        raise error(f"{key} is not a vector with a {rest[1]} component")
    table[key] = [*current[:index], value, *current[index + 1:]]


# ----------------------------------------------------------------------------------------- writing


def to_toml(exp: Experiment) -> str:
    """The fully resolved experiment, in the same layout as the files in experiments/."""
    doc = tomlkit.document()
    doc.add(tomlkit.comment(f"Resolved experiment as run by rvz (from {exp.source})."))
    doc["experiment"] = {"name": exp.name, "description": exp.description}
    s = exp.sim
    doc["sim"] = {"duration_s": s.duration_s, "step_s": s.step_s, "epoch_unix_s": s.epoch_unix_s,
                  "divergence_distance_m": s.divergence_distance_m}
    li = exp.link
    doc["link"] = {"rate_hz": li.rate_hz, "heartbeat_hz": li.heartbeat_hz,
                   "joint_controller_id": li.joint_controller_id,
                   "uav_controller_id": li.uav_controller_id, "ugv_controller_id": li.ugv_controller_id,
                   "lost_link_timeout_s": li.lost_link_timeout_s, "lost_link_brake_1_s": li.lost_link_brake_1_s}
    u = exp.uav
    doc["uav"] = {"position_m": list(u.position_m), "heading_rad": u.heading_rad,
                  "system_id": u.system_id, "mass_kg": u.mass_kg,
                  "inertia_kg_m2": list(u.inertia_kg_m2), "arm_length_m": u.arm_length_m,
                  "gravity_m_s2": u.gravity_m_s2, "attitude_kp_1_s2": u.attitude_kp_1_s2,
                  "attitude_kd_1_s": u.attitude_kd_1_s, "yaw_kp_1_s2": u.yaw_kp_1_s2,
                  "yaw_kd_1_s": u.yaw_kd_1_s}
    g = exp.ugv
    doc["ugv"] = {"position_m": list(g.position_m), "heading_rad": g.heading_rad,
                  "system_id": g.system_id, "x_icr_m": g.x_icr_m, "x0_m": g.x0_m}
    r = exp.rendezvous
    doc["rendezvous"] = {"point_m": list(r.point_m), "landing_altitude_m": r.landing_altitude_m,
                         "landing_altitude_tolerance_m": r.landing_altitude_tolerance_m,
                         "landing_position_tolerance_m": r.landing_position_tolerance_m}
    a = exp.avoidance
    doc["avoidance"] = {"fcr": a.fcr, "safe_distance_m": a.safe_distance_m,
                        "clearance": a.clearance.value}
    c = exp.consensus
    doc["consensus"] = {"k1": c.k1, "k2": c.k2, "k3": c.k3, "k4": c.k4}
    j = exp.joint
    doc["joint"] = {"k_r": j.k_r, "lqr_q": list(j.lqr_q), "lqr_r": list(j.lqr_r)}
    d = exp.descent
    doc["descent"] = {"kp": d.kp, "kd": d.kd, "trigger_distance_m": d.trigger_distance_m}
    h = exp.home
    doc["home"] = {"latitude_deg": h.latitude_deg, "longitude_deg": h.longitude_deg,
                   "altitude_m": h.altitude_m}
    obstacles = tomlkit.aot()
    for o in exp.obstacles:
        obstacles.append(tomlkit.item({"position_m": list(o.position_m), "radius_m": o.radius_m}))
    doc["obstacles"] = obstacles
    return tomlkit.dumps(doc)

"""Every section and key of an experiment file, declared once.

`SCHEMA` is the single table of what a file may hold: for each key its kind (and so its checks and
error messages), unit, default or REQUIRED, meaning and the paper equation it stands for. The
parser (`rvzcli.config.experiment`) walks it, `to_toml` writes by it and `rvz keys` prints it; the
reference docs/experiment-keys.md is generated from it. Adding a key is one `Key(...)` line here
(plus the field of the same name in the section's dataclass, which a test checks).

This module imports nothing of rvz beyond `rvzcli.core`, so `rvz keys` stays light.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import Any

from rvzcli.core.world import AvoidanceMethod, Clearance, FieldPreset, Shape


class BadValue(ValueError):
    """A value that does not fit its key; the message is what follows '[section] key: '."""


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()  # the `default` of a key that every file must set


@dataclass(frozen=True, slots=True)
class Derived:
    """The default of a key that is worked out from the rest of the file (`how` says from what)."""

    how: str


@dataclass(frozen=True, slots=True)
class Rule:
    """A condition on a number (or on every entry of a vector); `text` completes "must be ..."."""

    text: str
    holds: Callable[[float], bool]


POSITIVE = Rule("> 0", lambda v: v > 0)
NON_NEGATIVE = Rule(">= 0", lambda v: v >= 0)


def between(low: float, high: float, strict: bool = False) -> Rule:
    if strict:
        return Rule(f"strictly between {low:g} and {high:g}", lambda v: low < v < high)
    return Rule(f"between {low:g} and {high:g}", lambda v: low <= v <= high)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


# ------------------------------------------------------------------------------------------ kinds


class Kind:
    """How a key's TOML value is checked and converted, described and written back."""

    def parse(self, value: Any, check: Rule | None) -> Any:
        raise NotImplementedError

    def describe(self, check: Rule | None) -> str:
        raise NotImplementedError

    def to_toml(self, value: Any) -> Any:
        return value


class Number(Kind):
    def parse(self, value: Any, check: Rule | None) -> float:
        if not _is_number(value):
            raise BadValue(f"must be a number, got {type(value).__name__} {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise BadValue(f"must be finite, got {number}")
        if check is not None and not check.holds(number):
            raise BadValue(f"must be {check.text}, got {number:g}")
        return number

    def describe(self, check: Rule | None) -> str:
        return "number" + (f", {check.text}" if check else "")


@dataclass(frozen=True, slots=True)
class Integer(Kind):
    low: int
    high: int

    def parse(self, value: Any, check: Rule | None) -> int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise BadValue(f"must be an integer, got {value!r}")
        if not self.low <= value <= self.high:
            raise BadValue(f"must be between {self.low} and {self.high}, got {value}")
        if check is not None and not check.holds(value):
            raise BadValue(f"must be {check.text}, got {value}")
        return value

    def describe(self, check: Rule | None) -> str:
        return f"integer, {self.low} to {self.high}" + (f", {check.text}" if check else "")


@dataclass(frozen=True, slots=True)
class Vector(Kind):
    length: int

    def parse(self, value: Any, check: Rule | None) -> tuple[float, ...]:
        n = self.length
        if not isinstance(value, list) or len(value) != n:
            raise BadValue(f"must be a list of {n} numbers, got {value!r}")
        if not all(_is_number(item) and math.isfinite(item) for item in value):
            raise BadValue(f"must be a list of {n} finite numbers, got {value!r}")
        if check is not None and not all(check.holds(float(item)) for item in value):
            raise BadValue(f"every entry must be {check.text}, got {value!r}")
        return tuple(float(item) for item in value)

    def describe(self, check: Rule | None) -> str:
        return f"{self.length} numbers" + (f", each {check.text}" if check else "")

    def to_toml(self, value: Any) -> Any:
        return list(value)


class Text(Kind):
    def parse(self, value: Any, check: Rule | None) -> str:
        if not isinstance(value, str):
            raise BadValue(f"must be a string, got {value!r}")
        return value

    def describe(self, check: Rule | None) -> str:
        return "string"


class ControllerPlacement(StrEnum):
    """Where the controllers run, which decides their MAVLink system ids ([link] controller_placement)."""

    SEPARATE = "separate"
    ONBOARD = "onboard"


class Autopilot(StrEnum):
    """Whose arming and flight modes a vehicle imitates ([uav] / [ugv] autopilot; rvzcli.onboard.flight_modes)."""

    GENERIC = "generic"
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


_AUTOPILOT = ('whose arming and flight modes the vehicle has: "generic" follows every setpoint it accepts, '
              'armed from the start; "px4" follows them only armed in OFFBOARD, "ardupilot" only armed in '
              "GUIDED, starting in hold (README: 'Autopilots: PX4 and ArduPilot')")


@dataclass(frozen=True, slots=True)
class Choice(Kind):
    """One of an Enum's values, given as its string; parsed into the Enum member."""

    options: type[Enum]

    def parse(self, value: Any, check: Rule | None) -> Enum:
        names = tuple(str(member.value) for member in self.options)
        if not isinstance(value, str):
            raise BadValue(f"must be a string, got {value!r}")
        if value not in names:
            raise BadValue(f"must be one of {', '.join(names)}, got {value!r}")
        return self.options(value)

    def describe(self, check: Rule | None) -> str:
        return "one of " + ", ".join(f'"{member.value}"' for member in self.options)

    def to_toml(self, value: Any) -> Any:
        return value.value


class Flag(Kind):
    def parse(self, value: Any, check: Rule | None) -> bool:
        if not isinstance(value, bool):
            raise BadValue(f"must be true or false, got {value!r}")
        return value

    def describe(self, check: Rule | None) -> str:
        return "true or false"


NUMBER, TEXT, FLAG = Number(), Text(), Flag()
VEC2, VEC3, VEC4 = Vector(2), Vector(3), Vector(4)
SYSTEM_ID = Integer(1, 255)


# ------------------------------------------------------------------------------- keys and sections


@dataclass(frozen=True, slots=True)
class Key:
    name: str
    kind: Kind
    unit: str  # "" for a pure number
    meaning: str
    paper: str = ""  # the paper's symbol and equation, if it has one
    default: Any = REQUIRED  # REQUIRED, a value (as parsed), or Derived(...)
    check: Rule | None = None
    quiet: bool = False  # written back (to_toml) only when it differs from its default (a key added later)

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def parse(self, value: Any) -> Any:
        return self.kind.parse(value, self.check)

    def type_text(self) -> str:
        return self.kind.describe(self.check)

    def default_text(self) -> str:
        if self.required:
            return "required"
        if isinstance(self.default, Derived):
            return self.default.how
        return repr(self.kind.to_toml(self.default)).replace("'", '"')


@dataclass(frozen=True, slots=True)
class Section:
    name: str
    keys: tuple[Key, ...]
    array: bool = False  # an array of tables, [[name]]
    doc: str = ""
    table_allowed: bool = False  # an array section that may also be written as one table, [name]
    required: bool = True  # False: the section may be left out (an array: no entries)

    def key(self, name: str) -> Key | None:
        return next((k for k in self.keys if k.name == name), None)

    @property
    def key_names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.keys)

    @property
    def heading(self) -> str:
        if self.array and self.table_allowed:
            return f"[{self.name}] or [[{self.name}]]"
        return f"[[{self.name}]]" if self.array else f"[{self.name}]"


# ------------------------------------------------------------------------------------------ SCHEMA
#
# Sections in the order of the files in experiments/. Units: SI; "rad" angles; a vector's unit is
# that of each entry. Positions are in the paper frame (x east, y north, z up).

_UAV_GAIN = "of the UAV autopilot's attitude PD (roll and pitch), an angular-acceleration gain"
_ONE_OF_SEVERAL = "required in [[uav]] arrays when there are several UGVs"

SCHEMA: tuple[Section, ...] = (
    Section("experiment", (
        Key("name", TEXT, "", "the experiment's name; run directories are named after it"),
        Key("description", TEXT, "", "free text, copied into the resolved experiment.toml", default=""),
    ), doc="What the experiment is called."),
    Section("sim", (
        Key("duration_s", NUMBER, "s", "longest simulated time; a run that has not landed by then ends as timed out",
            check=POSITIVE),
        Key("step_s", NUMBER, "s", "RK4 step of the plants (the autopilots run at every RK4 stage)",
            check=POSITIVE),
        Key("epoch_unix_s", Integer(0, 2**40), "s", "Unix time of t = 0: the tlog's time stamps start here"),
        Key("divergence_distance_m", NUMBER, "m", "a vehicle this far from the origin has diverged; the run stops",
            check=POSITIVE),
        Key("seed", Integer(0, 2**62), "", "seed of every random draw of the run (sensor noise and bias, "
            "turbulence): the same file and seed give the same tlog", default=Derived("0")),
        Key("stuck_after_s", NUMBER, "s", "deadlock detection: a vehicle that stays within stuck_radius_m of one "
            "point for this long while farther than stuck_goal_distance_m from its goal (UGV: its p_r; UAV: its "
            "UGV, horizontally) ends the run as stuck; 0: off", default=0.0, check=NON_NEGATIVE, quiet=True),
        Key("stuck_radius_m", NUMBER, "m", "'nearly stopped': the vehicle has not left a circle of this radius "
            "(horizontal) about where it was stuck_after_s ago (oscillating in place counts as stopped)",
            default=0.1, check=POSITIVE, quiet=True),
        Key("stuck_goal_distance_m", NUMBER, "m", "'away from its goal': horizontal distance to the goal above "
            "this", default=1.0, check=POSITIVE, quiet=True),
    ), doc="Simulated time and the integrator."),
    Section("link", (
        Key("rate_hz", NUMBER, "Hz", "telemetry and setpoint rate; 1/rate_hz must be a whole multiple of "
            "[sim] step_s", check=Rule("> 0 and at most 1000 (time_boot_ms counts milliseconds: faster ticks "
                                       "would share a time stamp)", lambda v: 0 < v <= 1000)),
        Key("heartbeat_hz", NUMBER, "Hz", "HEARTBEAT rate of every vehicle and controller; at most rate_hz",
            check=POSITIVE),
        Key("joint_controller_id", SYSTEM_ID, "", "MAVLink system id of the joint controller of pair 1; "
            "pair p (from 1) gets this + 3 (p - 1)", paper="Fig. 1"),
        Key("uav_controller_id", SYSTEM_ID, "", "system id of pair 1's UAV consensus controller; pair p gets "
            "this + 3 (p - 1) unless its [[uav]] sets controller_id", paper="Fig. 2"),
        Key("ugv_controller_id", SYSTEM_ID, "", "system id of pair 1's UGV consensus controller; pair p gets "
            "this + 3 (p - 1) unless its [[ugv]] sets controller_id", paper="Fig. 2"),
        Key("lost_link_timeout_s", NUMBER, "s", "rvz serve: a vehicle holds after this long without an obeyed "
            "setpoint", check=POSITIVE),
        Key("lost_link_brake_1_s", NUMBER, "1/s", "rvz serve: while holding, the UAV brakes with a = -k v "
            "(this is k); the UGV stops", check=POSITIVE),
        Key("controller_placement", Choice(ControllerPlacement), "", '"separate": every controller is a MAVLink '
            'system of its own (the ids above); "onboard": each runs on the companion computer of a vehicle it '
            "commands (that vehicle's system id, component 191; the joint one on the UGV), so a link's 255 "
            "system ids carry up to 127 pairs instead of 51", default=Derived("separate")),
    ), doc="The MAVLink link: rates and the controllers' system ids."),
    Section("uav", (
        Key("position_m", VEC3, "m", "start position; z > 0 (above the ground)", paper="p_a0 (Sec. IV-B)"),
        Key("heading_rad", NUMBER, "rad", "initial yaw, counter-clockwise from east; held by the yaw loop",
            paper="psi_a(0)"),
        Key("system_id", SYSTEM_ID, "", "MAVLink system id of the UAV; unique among vehicles and controllers"),
        Key("mass_kg", NUMBER, "kg", "quadrotor mass", paper="m, eq. (2), (5)", check=POSITIVE),
        Key("inertia_kg_m2", VEC3, "kg m^2", "moments of inertia I_x, I_y, I_z", paper="eq. (2)",
            check=POSITIVE),
        Key("arm_length_m", NUMBER, "m", "arm length", paper="l, eq. (2)", check=POSITIVE),
        Key("gravity_m_s2", NUMBER, "m/s^2", "gravitational acceleration", paper="g, eq. (2), (5)",
            check=POSITIVE),
        Key("attitude_kp_1_s2", NUMBER, "1/s^2", "proportional gain " + _UAV_GAIN, check=POSITIVE),
        Key("attitude_kd_1_s", NUMBER, "1/s", "derivative gain " + _UAV_GAIN, check=POSITIVE),
        Key("yaw_kp_1_s2", NUMBER, "1/s^2", "proportional gain of the yaw hold", check=POSITIVE),
        Key("yaw_kd_1_s", NUMBER, "1/s", "derivative gain of the yaw hold", check=POSITIVE),
        Key("lands_on", SYSTEM_ID, "", "system_id of the UGV this UAV lands on (its pair); " + _ONE_OF_SEVERAL,
            default=Derived("the only UGV")),
        Key("controller_id", SYSTEM_ID, "", "system id of this UAV's consensus controller",
            default=Derived("[link] uav_controller_id + 3 (p - 1), p = this pair")),
        Key("max_thrust_to_weight", NUMBER, "", "actuator limit: the total thrust U1 is at most this times m g",
            check=Rule("> 1 (the UAV must be able to hover)", lambda v: v > 1), default=Derived("no limit")),
        Key("max_tilt_rad", NUMBER, "rad", "actuator limit: the desired tilt sqrt(theta_d^2 + phi_d^2) is capped "
            "here (and with it the realised tilt)", check=between(0.0, math.pi / 2, strict=True),
            default=Derived("0.6109 (35 degrees, rvz's cap before it was a key)")),
        Key("max_body_rate_rad_s", NUMBER, "rad/s", "actuator limit: the attitude loop's desired roll, pitch and yaw "
            "rates are capped here", check=POSITIVE, default=Derived("no limit")),
        Key("motor_time_constant_s", NUMBER, "s", "the motors' first-order lag: the thrust follows U1 with this time "
            "constant", check=NON_NEGATIVE, default=Derived("0 (no lag)")),
        Key("drag_coefficient_kg_s", NUMBER, "kg/s", "linear (rotor) drag: the force -c (v - w) on the UAV, v its "
            "velocity, w the wind ([wind])", check=NON_NEGATIVE, default=Derived("0 (no drag)")),
        Key("autopilot", Choice(Autopilot), "", _AUTOPILOT, default=Derived("generic")),
    ), array=True, table_allowed=True,
       doc="The quadrotor(s). One UAV: a [uav] table; several: [[uav]] entries, one per pair, in pair order."),
    Section("ugv", (
        Key("position_m", VEC2, "m", "start position (x, y; the UGV is at z = 0)", paper="p_g0 (Sec. IV-B)"),
        Key("heading_rad", NUMBER, "rad", "initial heading, counter-clockwise from east", paper="psi_g(0), eq. (8)"),
        Key("system_id", SYSTEM_ID, "", "MAVLink system id of the UGV; unique among vehicles and controllers"),
        Key("x_icr_m", NUMBER, "m", "the plant's instantaneous-centre-of-rotation offset", paper="x_ICR, eq. (8)"),
        Key("x0_m", NUMBER, "m", "the tracked point's offset used by the autopilot; non-zero",
            paper="x0, eq. (9)", check=Rule("non-zero (eq. 9 divides by x0)", lambda v: abs(v) > 1e-9)),
        Key("rendezvous_point_m", VEC3, "m", "where this UGV meets its UAV",
            paper="p_r, eq. (14), (16)", default=Derived("[rendezvous] point_m")),
        Key("controller_id", SYSTEM_ID, "", "system id of this UGV's consensus controller",
            default=Derived("[link] ugv_controller_id + 3 (p - 1), p = this pair")),
        Key("max_speed_m_s", NUMBER, "m/s", "actuator limit: the tracked point's velocity v_g is at most this fast",
            check=POSITIVE, default=Derived("no limit")),
        Key("max_accel_m_s2", NUMBER, "m/s^2", "actuator limit: v_g changes by at most this times [sim] step_s per "
            "step", check=POSITIVE, default=Derived("no limit")),
        Key("max_yaw_rate_rad_s", NUMBER, "rad/s", "actuator limit: eq. (9)'s yaw rate is clipped here",
            check=POSITIVE, default=Derived("no limit")),
        Key("autopilot", Choice(Autopilot), "", _AUTOPILOT, default=Derived("generic")),
    ), array=True, table_allowed=True,
       doc="The skid-steered ground vehicle(s). One UGV: a [ugv] table; several: [[ugv]] entries."),
    Section("rendezvous", (
        Key("point_m", VEC3, "m", "the rendezvous point (the default of every UGV's rendezvous_point_m)",
            paper="p_r, eq. (14), (16)"),
        Key("landing_altitude_m", NUMBER, "m", "UAV altitude at which it is on the UGV's deck", check=POSITIVE),
        Key("landing_altitude_tolerance_m", NUMBER, "m", "landed when the altitude is within this of "
            "landing_altitude_m ...", check=POSITIVE),
        Key("landing_position_tolerance_m", NUMBER, "m", "... and the horizontal UAV-UGV distance is below this",
            check=POSITIVE),
    ), doc="Where the vehicles meet and when the UAV has landed."),
    Section("obstacles", (
        Key("position_m", VEC3, "m", "obstacle centre (at t = 0 if it moves); must not contain a vehicle's start",
            paper="p_o, eq. (11)"),
        Key("radius_m", NUMBER, "m", "radius of a sphere or a cylinder", paper="r, eq. (11)", check=POSITIVE,
            default=Derived("required for a sphere or a cylinder; a box has none")),
        Key("shape", Choice(Shape), "", '"sphere" (the paper\'s); "cylinder": vertical, radius_m and height_m, '
            'from z - height_m/2 to z + height_m/2; "box": size_m and yaw_rad', default=Shape.SPHERE, quiet=True),
        Key("height_m", NUMBER, "m", "a cylinder's height", check=POSITIVE, default=Derived("required for a cylinder")),
        Key("size_m", VEC3, "m", "a box's edges along its own x, y, z axes", check=POSITIVE,
            default=Derived("required for a box")),
        Key("yaw_rad", NUMBER, "rad", "a box's rotation about z, counter-clockwise from east", default=0.0,
            quiet=True),
        Key("velocity_m_s", VEC3, "m/s", "constant velocity: the centre is position_m + velocity_m_s t",
            default=(0.0, 0.0, 0.0), quiet=True),
    ), array=True, required=False, doc="Obstacles, one [[obstacles]] entry each; none if left out. "
       "Every vehicle avoids every obstacle."),
    Section("field", (
        Key("preset", Choice(FieldPreset), "", '"forest": trees (vertical cylinders on the ground) at random in '
            'region_m; "corridor": two walls along the UGV\'s straight path to p_r, trees between them; '
            '"wall-with-gap": a wall across that path with one gap at a random place'),
        Key("seed", Integer(0, 2**63 - 1), "", "the field's random draws (numpy default_rng(seed)); the same seed "
            "gives the same field", default=0),
        Key("region_m", VEC4, "m", "forest: where the trees stand, [x_min, y_min, x_max, y_max]",
            default=Derived("the box around every start and rendezvous point, 1 m wider on each side")),
        Key("count", Integer(0, 100_000), "", "how many trees", default=Derived("density_per_m2 x the area")),
        Key("density_per_m2", NUMBER, "1/m^2", "trees per square metre of region_m (corridor: of the corridor)",
            default=0.1, check=NON_NEGATIVE),
        Key("radius_range_m", VEC2, "m", "[least, largest] tree radius, drawn uniformly", default=(0.15, 0.4),
            check=POSITIVE),
        Key("height_range_m", VEC2, "m", "[least, largest] tree height, drawn uniformly", default=(3.0, 8.0),
            check=POSITIVE),
        Key("min_gap_m", NUMBER, "m", "least horizontal gap between two trees' (and a tree's and a wall's "
            "centre line's) surfaces", default=0.5, check=NON_NEGATIVE),
        Key("clear_radius_m", NUMBER, "m", "no tree within this (horizontally) of a vehicle's start or a "
            "rendezvous point", default=1.0, check=NON_NEGATIVE),
        Key("corridor_width_m", NUMBER, "m", "corridor: the free width between the walls", default=2.0,
            check=POSITIVE),
        Key("gap_width_m", NUMBER, "m", "wall-with-gap: the gap's width", default=1.2, check=POSITIVE),
        Key("wall_length_m", NUMBER, "m", "wall-with-gap: the wall's length", default=6.0, check=POSITIVE),
        Key("wall_height_m", NUMBER, "m", "height of the walls (boxes on the ground)", default=2.0, check=POSITIVE),
        Key("wall_thickness_m", NUMBER, "m", "thickness of the walls", default=0.3, check=POSITIVE),
    ), required=False, doc="A generated obstacle field (rvzcli.config.fields), added to the [[obstacles]]; the "
       "resolved experiment.toml of a run lists its obstacles as [[obstacles]] instead."),
    Section("avoidance", (
        Key("fcr", NUMBER, "m^4/s (UGV), m^4/s^2 (UAV)", "repelling force constant of the virtual force",
            paper="F_cr, eq. (12)", check=NON_NEGATIVE),
        Key("safe_distance_m", NUMBER, "m", "the virtual force acts while the clearance d is in (0, q)",
            paper="q, eq. (12)", check=POSITIVE),
        Key("clearance", Choice(Clearance), "", '"paper": d = |p - p_o| - r^2 as printed; '
            '"radius": d = |p - p_o| - r (spheres; for cylinders and boxes d is always the distance to the '
            'surface)', paper="d_io, eq. (11)"),
        Key("method", Choice(AvoidanceMethod), "", '"virtual_force": eq. (12) added to the command; "cbf": the '
            "controller's own command through the control-barrier-function safety filter (no virtual force); "
            '"virtual_force+cbf": the command with the virtual force, then the filter', default=AvoidanceMethod.
            VIRTUAL_FORCE, paper="ref. [14]", quiet=True),
        Key("cbf_margin_m", NUMBER, "m", "the filter's barrier is h = d - margin (d: distance to the obstacle's "
            "surface): it keeps this much clearance, room for what its model leaves out (the telemetry's age, "
            "the UAV's attitude lag)", default=0.2, check=NON_NEGATIVE, quiet=True),
        Key("cbf_ugv_gain_1_s", NUMBER, "1/s", "UGV (single integrator): the class-K gain alpha of dh/dt >= "
            "-alpha h; the UGV may approach an obstacle at most alpha h m/s", default=1.0, check=POSITIVE,
            quiet=True),
        Key("cbf_uav_gains_1_s", VEC2, "1/s", "UAV (double integrator), exponential CBF: the poles (alpha_1, "
            "alpha_2) of d2h/dt2 >= -(alpha_1 + alpha_2) dh/dt - alpha_1 alpha_2 h, so h stays >= 0 when h(0) >= 0 "
            "and dh/dt(0) >= -alpha_1 h(0)", default=(1.0, 2.0), check=POSITIVE, quiet=True),
        Key("cbf_brake_1_s", NUMBER, "1/s", "when the filter has no solution (its QP is infeasible): the UAV "
            "brakes, a = -k v (this is k); the UGV stops", default=2.0, check=POSITIVE, quiet=True),
    ), doc="Obstacle avoidance: the virtual force and the safety filter."),
    Section("consensus", (
        Key("k1", NUMBER, "1/s", "UGV gain on the UAV-UGV error p_a - p_g", paper="K_1, eq. (16)", check=POSITIVE),
        Key("k2", NUMBER, "1/s", "UGV gain on the rendezvous error p_r - p_g", paper="K_2, eq. (16)",
            check=POSITIVE),
        Key("k3", NUMBER, "1/s^2", "UAV gain on the UGV-UAV error p_g - p_a", paper="K_3, eq. (17)",
            check=POSITIVE),
        Key("k4", NUMBER, "1/s", "UAV velocity damping", paper="K_4, eq. (17)", check=POSITIVE),
    ), doc="Gains of the distributed consensus controllers (Fig. 2)."),
    Section("joint", (
        Key("k_r", NUMBER, "1/s", "weight on the UGV's rendezvous error", paper="K_rx = K_ry, eq. (14)",
            check=NON_NEGATIVE),
        Key("lqr_q", VEC2, "", "LQR state weights on [e, xdot_a], giving K_jc", paper="K_jc, eq. (13)",
            check=Rule("> 0 (Q must make the plant detectable)", lambda v: v > 0)),
        Key("lqr_r", VEC2, "", "LQR input weights on [v_g, v_a], giving K_jc", paper="K_jc, eq. (13)",
            check=Rule("> 0 (R must be positive definite)", lambda v: v > 0)),
    ), doc="The extended joint controller (Fig. 1); its gain K_jc is designed by LQR."),
    Section("descent", (
        Key("kp", NUMBER, "1/s^2", "proportional gain of the altitude PD during the descent",
            paper="descent PD (Sec. III, [10])", check=POSITIVE),
        Key("kd", NUMBER, "1/s", "derivative gain of the altitude PD", paper="descent PD (Sec. III, [10])",
            check=POSITIVE),
        Key("trigger_distance_m", NUMBER, "m", "the descent starts (and latches) when the horizontal UAV-UGV "
            "distance first drops below this", check=POSITIVE),
    ), doc="The UAV's descent onto the UGV."),
    Section("sensors", (
        Key("position_noise_m", VEC3, "m", "standard deviation of the white noise on the position each vehicle "
            "reports (x, y, z, paper frame), drawn every tick", check=NON_NEGATIVE, default=(0.0, 0.0, 0.0)),
        Key("velocity_noise_m_s", VEC3, "m/s", "standard deviation of the white noise on the reported velocity "
            "(x, y, z)", check=NON_NEGATIVE, default=(0.0, 0.0, 0.0)),
        Key("position_bias_walk_m_sqrt_s", NUMBER, "m/sqrt(s)", "the reported position's bias is a random walk: "
            "its standard deviation grows as this times sqrt(t), on each axis", check=NON_NEGATIVE, default=0.0),
        Key("velocity_bias_walk_m_s_sqrt_s", NUMBER, "m/s/sqrt(s)", "the same for the reported velocity's bias",
            check=NON_NEGATIVE, default=0.0),
    ), required=False, doc="What LOCAL_POSITION_NED (and GLOBAL_POSITION_INT) report: truth + bias + noise, "
       "every vehicle its own random stream from [sim] seed. Left out: exact reports."),
    Section("wind", (
        Key("velocity_m_s", VEC3, "m/s", "the steady wind: the air's velocity (x, y, z, paper frame)",
            default=(0.0, 0.0, 0.0)),
        Key("turbulence_intensity_m_s", VEC3, "m/s", "Dryden turbulence (MIL-F-8785C): the gusts' standard "
            "deviations sigma_u, sigma_v, sigma_w (along the steady wind, across it, vertical)", check=NON_NEGATIVE,
            default=(0.0, 0.0, 0.0)),
        Key("turbulence_scale_length_m", VEC3, "m", "Dryden scale lengths L_u, L_v, L_w (the defaults: "
            "MIL-F-8785C's low-altitude model at 5 m, L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, h in ft)",
            check=POSITIVE, default=(36.5, 36.5, 5.0)),
        Key("turbulence_airspeed_m_s", NUMBER, "m/s", "V of the Dryden filters (Taylor's frozen turbulence: time "
            "constants L / V)", check=POSITIVE, default=Derived("the steady wind's speed, at least 1 m/s")),
    ), required=False, doc="Wind on the UAV, through [uav] drag_coefficient_kg_s. Left out: still air."),
    Section("home", (
        Key("latitude_deg", NUMBER, "deg", "WGS-84 latitude of the paper frame's origin",
            check=between(-90.0, 90.0, strict=True)),
        Key("longitude_deg", NUMBER, "deg", "WGS-84 longitude of the origin", check=between(-180.0, 180.0)),
        Key("altitude_m", NUMBER, "m", "altitude of the z = 0 plane above mean sea level",
            check=between(-1000.0, 100_000.0)),
    ), doc="Where the paper frame is on the Earth (GLOBAL_POSITION_INT, maps in ground stations)."),
)

SECTIONS: tuple[str, ...] = tuple(s.name for s in SCHEMA)


def section(name: str) -> Section:
    """The declared section called `name` (KeyError if there is none)."""
    for declared in SCHEMA:
        if declared.name == name:
            return declared
    raise KeyError(name)

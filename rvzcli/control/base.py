"""What a rendezvous controller is to the engine: a plug-in with roles, and the channels they share.

A controller plug-in is one file in `rvzcli/control/plugins/` (or anywhere, named by path) that
defines `CONTROLLER = ControllerPlugin(...)`. It declares, per role it plays in a UAV-UGV pair, which
vehicles it hears (their LOCAL_POSITION_NED, decoded from the wire: all it knows of them), which it
commands (SET_POSITION_TARGET_LOCAL_NED: an acceleration to a UAV, a velocity to a UGV), the system
id it speaks as, and its parameters (read from its experiment-file section). The engine calls its
`update` once per link tick per role instance:

    update(time_s, role, known, params, memory, obstacles, out) -> number of commands written

- `known[i]`: what it last received from the i-th vehicle of `role.hears` (`Known` columns, paper
  frame, float32 values off the wire; NaN until a first report arrived);
- `params`: the `Common` block (avoidance, descent, the pair's rendezvous point), then its own;
- `memory`: its persistent state (the descent's `Memory` first, then what it declares);
- `out[j]`: its command for the j-th vehicle of `role.commands` (`Command` columns: its own term
  and the virtual force, kept apart for the metrics; the vehicle receives their sum);
- returns len(role.commands), or 0 while it lacks telemetry.

Compiled plug-ins decorate `update` with `compiled_update` (numba, this fixed signature, cached) and
run inside the engine's compiled loop; a plain Python `update` (ControllerPlugin(compiled=False))
is called by the engine tick by tick with the same arrays.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.control import descent, safety_filter
from rvzcli.control.avoidance import virtual_force
from rvzcli.control.vehicle_avoidance import vehicle_force
from rvzcli.core.layout import end, layout
from rvzcli.core.numerics import hypot2

if TYPE_CHECKING:
    from rvzcli.config.experiment import Experiment

Known = layout("Known", ["time_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s"])
Command = layout("Command", ["feedback_x", "feedback_y", "feedback_z", "avoidance_x", "avoidance_y",
                             "avoidance_z", "filter"])
"""A command: the controller's own term, and what avoidance added to it (the virtual force, and the
safety filter's change); `filter`: what the safety filter did (safety_filter.UNCHANGED, CHANGED,
INFEASIBLE: braking)."""
Common = layout("ControllerCommon", [
    "fcr", "safe_distance_m", "paper_clearance",  # virtual force, eq. (11)-(12); paper_clearance 1 or 0
    "descent_kp", "descent_kd", "trigger_distance_m", "landing_altitude_m",  # the descent PD
    "rendezvous_x_m", "rendezvous_y_m",  # the pair's p_r (only the roles that know it read it)
    "avoidance_method",  # safety_filter.VIRTUAL_FORCE, CBF, VIRTUAL_FORCE_CBF
    "cbf_margin_m", "cbf_ugv_gain_1_s", "cbf_uav_alpha_1_s", "cbf_uav_alpha_2_s", "cbf_brake_1_s",  # the filter
    "vehicle_radius_m", "vehicle_safe_distance_m",  # the other vehicles as moving obstacles (0: off)
])
COMMON_SIZE = end(Common)

f8, i8 = nt.float64, nt.int64
F8, F8_2 = nt.float64[::1], nt.float64[:, ::1]
UPDATE_SIGNATURE = i8(f8, i8, F8_2, F8, F8, F8_2, F8_2)
UPDATE_TYPE = nt.FunctionType(UPDATE_SIGNATURE)


def compiled_update(fn: Callable[..., int]) -> Callable[..., int]:
    """Compile a controller's update with the engine's fixed signature (cached on disk). An update
    that allocates nothing (keep scratch in `memory`) is compiled without reference counting, which
    the engine's own phases do without too; one that allocates arrays still works, a little slower."""
    from numba.core.errors import TypingError

    try:
        return njit(UPDATE_SIGNATURE, cache=True, _nrt=False)(fn)
    except TypingError:
        return njit(UPDATE_SIGNATURE, cache=True)(fn)


GROUPS = ("uav", "ugv", "carried", "neighbours", "others", "uavs", "ugvs")
"""What a role may hear or command, each a group of vehicles seen from one role instance:
"uav" its UAV, "ugv" its UGV (the one its UAV lands on), "carried" every UAV landing on its UGV,
"neighbours" its UGV's neighbours on [consensus] ugv_graph, "others" every vehicle it must avoid
(all but its own and, UAV and UGV, the one it lands on / that land on it; none while
[avoidance] vehicle_safe_distance_m = 0), "uavs" / "ugvs" every UAV / UGV of the run."""
PER = ("pair", "uav", "ugv", "fleet")
"""How many instances a role has: one per pair (UAV and the UGV it lands on), per UAV, per UGV, or
one for the whole run."""


@dataclass(frozen=True, slots=True)
class Role:
    """One part a controller plays (consensus: one per vehicle; joint: one for the whole fleet)."""

    name: str
    speaks_as: str  # which controller id it uses: "joint", "uav" or "ugv" (its pair's, its UGV's)
    hears: tuple[str, ...]  # groups (GROUPS): the rows of `known`, group after group, in order
    commands: tuple[str, ...]  # groups: the rows of `out`, in the order the setpoints are sent
    descends: bool = False  # runs the descent PD of every UAV it commands (and announces each start)
    per: str = ""  # PER; "" derived from speaks_as: "uav" per UAV, "ugv" per UGV, "joint" per pair

    @property
    def instances(self) -> str:
        return self.per or {"uav": "uav", "ugv": "ugv"}.get(self.speaks_as, "pair")


@dataclass(frozen=True, slots=True)
class RoleInstance:
    """One instance of a role in a run, as `ControllerPlugin.fleet_parameters` sees it. Vehicles are
    the engine's indices: UAVs 0 .. A - 1 (Experiment.uavs' order), then the UGVs
    (Experiment.ugv_order: vehicle A + j is ugv_order[j])."""

    role: int  # index in the plug-in's roles
    pair: int  # its pair (a UGV's first; -1: a UGV no UAV lands on)
    uav: int  # its UAV's vehicle index, -1 if none
    ugv: int  # its UGV's vehicle index, -1 if none (a fleet role)
    heard: tuple[int, ...]  # vehicle of each row of `known`
    commanded: tuple[int, ...]  # vehicle of each row of `out`
    groups: dict[str, tuple[int, int]]  # hears' group -> (first row of `known`, count)


@dataclass(frozen=True, slots=True)
class ControllerPlugin:
    name: str
    description: str  # one line, for --help
    roles: tuple[Role, ...]
    update: Callable[..., int]
    parameters: Callable[[Experiment, int], Sequence[float]]  # its own params for pair p (after Common)
    section: str | None = None  # the experiment-file section it reads, if any
    memory_size: int = descent.MEMORY_SIZE  # per UAV it commands, for a role that descends
    compiled: bool = True
    fleet_parameters: Callable[[Experiment, RoleInstance], Sequence[float]] | None = None  # replaces
    # `parameters` when given: its own params for one role instance (their count may differ between instances)


@njit(cache=True, _nrt=False)
def heard_all(known: np.ndarray) -> bool:
    """Every vehicle the role hears has reported at least once."""
    for i in range(known.shape[0]):
        if known[i, Known.time_s] != known[i, Known.time_s]:  # NaN: not yet
            return False
    return True


@njit(cache=True, _nrt=False)
def ugv_command(own: np.ndarray, feedback_x: float, feedback_y: float, obstacles: np.ndarray,
                params: np.ndarray, out: np.ndarray) -> None:
    """The UGV's velocity command: feedback plus the planar virtual force (UGV at z = 0), eq. (15)/(18);
    then, with [avoidance] method "cbf" / "virtual_force+cbf", the safety filter."""
    method = params[Common.avoidance_method]
    fx = fy = 0.0
    if method != safety_filter.CBF:
        fx, fy, _ = virtual_force(own[Known.x_m], own[Known.y_m], 0.0, obstacles, params[Common.fcr],
                                  params[Common.safe_distance_m], params[Common.paper_clearance] != 0.0)
    out[Command.feedback_x], out[Command.feedback_y], out[Command.feedback_z] = feedback_x, feedback_y, 0.0
    out[Command.avoidance_x], out[Command.avoidance_y], out[Command.avoidance_z] = fx, fy, 0.0
    out[Command.filter] = safety_filter.UNCHANGED
    if method != safety_filter.VIRTUAL_FORCE:
        ux, uy, did = safety_filter.filter_ugv(
            own[Known.x_m], own[Known.y_m], obstacles, params[Common.cbf_margin_m], params[Common.cbf_ugv_gain_1_s],
            feedback_x + fx, feedback_y + fy)
        out[Command.avoidance_x], out[Command.avoidance_y], out[Command.filter] = ux - feedback_x, uy - feedback_y, did


@njit(cache=True, _nrt=False)
def uav_command(time_s: float, own: np.ndarray, ugv: np.ndarray, feedback_x: float, feedback_y: float,
                obstacles: np.ndarray, params: np.ndarray, memory: np.ndarray, out: np.ndarray) -> None:
    """The UAV's acceleration command: horizontal feedback, the descent PD, the 3-D virtual force;
    then, with [avoidance] method "cbf" / "virtual_force+cbf", the safety filter."""
    uav_command_to(time_s, own, ugv[Known.x_m], ugv[Known.y_m], feedback_x, feedback_y, obstacles, params, memory,
                   out)


@njit(cache=True, _nrt=False)
def uav_command_to(time_s: float, own: np.ndarray, target_x: float, target_y: float, feedback_x: float,
                   feedback_y: float, obstacles: np.ndarray, params: np.ndarray, memory: np.ndarray,
                   out: np.ndarray) -> None:
    """uav_command with the landing point (target_x, target_y) [m, paper frame] given: its UGV's
    position plus its deck slot; the descent starts when the UAV is within the trigger distance of it."""
    ax, ay, az = own[Known.x_m], own[Known.y_m], own[Known.z_m]
    separation = hypot2(ax - target_x, ay - target_y)
    vertical = descent.vertical_acceleration(
        time_s, az, own[Known.vz_m_s], separation, memory, params[Common.descent_kp], params[Common.descent_kd],
        params[Common.trigger_distance_m], params[Common.landing_altitude_m])
    method = params[Common.avoidance_method]
    fx = fy = fz = 0.0
    if method != safety_filter.CBF:
        fx, fy, fz = virtual_force(ax, ay, az, obstacles, params[Common.fcr], params[Common.safe_distance_m],
                                   params[Common.paper_clearance] != 0.0)
    out[Command.feedback_x], out[Command.feedback_y], out[Command.feedback_z] = feedback_x, feedback_y, vertical
    out[Command.avoidance_x], out[Command.avoidance_y], out[Command.avoidance_z] = fx, fy, fz
    out[Command.filter] = safety_filter.UNCHANGED
    if method != safety_filter.VIRTUAL_FORCE:
        p = params
        u0, u1, u2, did = safety_filter.filter_uav(
            ax, ay, az, own[Known.vx_m_s], own[Known.vy_m_s], own[Known.vz_m_s], obstacles, p[Common.cbf_margin_m],
            p[Common.cbf_uav_alpha_1_s], p[Common.cbf_uav_alpha_2_s], p[Common.cbf_brake_1_s],
            feedback_x + fx, feedback_y + fy, vertical + fz)
        out[Command.avoidance_x], out[Command.avoidance_y] = u0 - feedback_x, u1 - feedback_y
        out[Command.avoidance_z], out[Command.filter] = u2 - vertical, did



@njit(cache=True, _nrt=False)
def add_vehicle_force(own: np.ndarray, known: np.ndarray, first: int, count: int, params: np.ndarray,
                      out: np.ndarray, planar: bool) -> None:
    """Add to `out`'s virtual force the repulsion of the vehicles in known[first:first + count]
    (rvzcli.control.vehicle_avoidance, in 3-D; `planar`: a UGV keeps the x, y part)."""
    if count == 0 or params[Common.vehicle_safe_distance_m] <= 0.0:
        return
    fx, fy, fz = vehicle_force(own[Known.x_m], own[Known.y_m], own[Known.z_m], known, first, count, params[Common.fcr],
                               params[Common.vehicle_safe_distance_m], params[Common.vehicle_radius_m])
    out[Command.avoidance_x] += fx
    out[Command.avoidance_y] += fy
    if not planar:
        out[Command.avoidance_z] += fz


def _no_update(time_s: float, role: int, known: np.ndarray, params: np.ndarray, memory: np.ndarray,
               obstacles: np.ndarray, out: np.ndarray) -> int:
    return 0


@functools.cache
def no_update() -> Callable[..., int]:
    """The update of a run with no controller in the process (never called: it has no roles),
    compiled when first wanted (not when this module is imported: a run with a plug-in never needs it)."""
    return compiled_update(_no_update)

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

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.control import descent, safety_filter
from rvzcli.control.avoidance import virtual_force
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


@dataclass(frozen=True, slots=True)
class Role:
    """One part a controller plays in a pair (consensus: one per vehicle; joint: one for both)."""

    name: str
    speaks_as: str  # which of the pair's controller ids it uses: "joint", "uav" or "ugv"
    hears: tuple[str, ...]  # "uav" / "ugv": the rows of `known`, in order
    commands: tuple[str, ...]  # "uav" / "ugv": the rows of `out`, in the order the setpoints are sent
    descends: bool = False  # runs the UAV's descent PD (and announces its start)


@dataclass(frozen=True, slots=True)
class ControllerPlugin:
    name: str
    description: str  # one line, for --help
    roles: tuple[Role, ...]
    update: Callable[..., int]
    parameters: Callable[[Experiment, int], Sequence[float]]  # its own params for pair p (after Common)
    section: str | None = None  # the experiment-file section it reads, if any
    memory_size: int = descent.MEMORY_SIZE
    compiled: bool = True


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
    ax, ay, az = own[Known.x_m], own[Known.y_m], own[Known.z_m]
    separation = hypot2(ax - ugv[Known.x_m], ay - ugv[Known.y_m])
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



@compiled_update
def no_update(time_s: float, role: int, known: np.ndarray, params: np.ndarray, memory: np.ndarray,
              obstacles: np.ndarray, out: np.ndarray) -> int:
    """The update of a run with no controller in the process (never called: it has no roles)."""
    return 0

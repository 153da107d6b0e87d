"""The one loop that owns time.

Per link tick (1 / [link] rate_hz): the vehicles report (HEARTBEAT at [link] heartbeat_hz,
LOCAL_POSITION_NED, ATTITUDE) -> the link logs and delivers -> the controllers update from what they
received and send SET_POSITION_TARGET_LOCAL_NED -> the link logs and delivers -> the vehicles latch
the setpoints -> the plants advance by [sim] step_s until the next tick, while the metrics integrate
and the termination conditions are checked at every plant step.

An optional `Transport` (rvzcli.live.transport) carries the link beyond the process: it sees every packet sent
and is called once per tick after the telemetry, to pace the run and to bring in what peers sent
(for `rvz serve`, the setpoints of an external controller). Without one, nothing changes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from rvzcli.config.experiment import Experiment
from rvzcli.control.avoidance import AvoidanceParams
from rvzcli.control.base import Command, Controller, UavChannel, UgvChannel
from rvzcli.control.consensus import ConsensusGains, UavConsensusController, UgvConsensusController
from rvzcli.control.descent import Descent, DescentParams
from rvzcli.control.joint import JointController, lqr_gain
from rvzcli.core.errors import RvzError
from rvzcli.core.signals import SetpointKind, Vec3
from rvzcli.engine.metrics import MetricsAccumulator, RunMetrics, Termination
from rvzcli.link.bus import Link
from rvzcli.link.endpoints import ControllerEndpoint, VehicleEndpoint
from rvzcli.link.tlog import TlogWriter
from rvzcli.models.quadrotor import QuadrotorParams
from rvzcli.models.skid_steer import SkidSteerParams
from rvzcli.onboard.uav_autopilot import AttitudeGains, QuadrotorVehicle
from rvzcli.onboard.ugv_autopilot import SkidSteerVehicle


class ControllerChoice(StrEnum):
    JOINT = "joint"
    CONSENSUS = "consensus"


class ExternalController(StrEnum):
    """No controller in the process: the vehicles obey setpoints from beyond it (`rvz serve`)."""

    EXTERNAL = "external"


class Engine(StrEnum):
    """How `simulate` runs the loop. Both give the same run; `plain` is the reference."""

    AUTO = "auto"  # compiled when it is available, else plain (with a warning)
    COMPILED = "compiled"
    PLAIN = "plain"


TIMESERIES_COLUMNS = (
    "time_s",
    "uav_x_m", "uav_y_m", "uav_z_m", "ugv_x_m", "ugv_y_m", "ugv_heading_rad",
    "e_x_m", "e_y_m", "e_r_x_m", "e_r_y_m",
    "ugv_u_x", "ugv_u_y", "ugv_oa_x", "ugv_oa_y",
    "uav_u_x", "uav_u_y", "uav_u_z", "uav_oa_x", "uav_oa_y", "uav_oa_z",
)
"""Per link tick: true positions [m] (paper frame), e = p_a - p_g and e_r = p_r - p_g (horizontal),
each controller's own term (u) and the virtual force (oa) it added; UGV [m/s], UAV [m/s^2]."""

_ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(slots=True)
class Participants:
    uav: QuadrotorVehicle
    ugv: SkidSteerVehicle
    uav_link: VehicleEndpoint
    ugv_link: VehicleEndpoint
    controllers: list[ControllerEndpoint]


def build_participants(exp: Experiment, choice: ControllerChoice | ExternalController) -> Participants:
    u, g = exp.uav, exp.ugv
    uav = QuadrotorVehicle(
        QuadrotorParams(u.mass_kg, *u.inertia_kg_m2, u.arm_length_m, u.gravity_m_s2),
        AttitudeGains(u.attitude_kp_1_s2, u.attitude_kd_1_s, u.yaw_kp_1_s2, u.yaw_kd_1_s),
        u.position_m, u.heading_rad,
    )
    ugv = SkidSteerVehicle(SkidSteerParams(g.x_icr_m), g.x0_m, g.position_m, g.heading_rad)
    if choice is ExternalController.EXTERNAL:  # each vehicle obeys the joint controller's id or its own
        li = exp.link
        return Participants(
            uav, ugv,
            VehicleEndpoint(uav, u.system_id, (li.joint_controller_id, li.uav_controller_id), home=exp.home),
            VehicleEndpoint(ugv, g.system_id, (li.joint_controller_id, li.ugv_controller_id), home=exp.home),
            [])
    avoidance: AvoidanceParams = exp.avoidance
    descent = Descent(DescentParams(exp.descent.kp, exp.descent.kd, exp.descent.trigger_distance_m,
                                    exp.rendezvous.landing_altitude_m))
    ugv_channel = UgvChannel(g.system_id, exp.obstacles, avoidance)
    uav_channel = UavChannel(u.system_id, exp.obstacles, avoidance, descent)
    rendezvous_xy = (exp.rendezvous.point_m[0], exp.rendezvous.point_m[1])
    controllers: list[Controller]
    if choice is ControllerChoice.JOINT:
        gain = lqr_gain(exp.joint.lqr_q, exp.joint.lqr_r)
        controllers = [JointController(exp.link.joint_controller_id, gain, exp.joint.k_r,
                                       rendezvous_xy, ugv_channel, uav_channel)]
    else:
        c = exp.consensus
        gains = ConsensusGains(c.k1, c.k2, c.k3, c.k4)
        controllers = [
            UgvConsensusController(exp.link.ugv_controller_id, u.system_id, gains, rendezvous_xy,
                                   ugv_channel),
            UavConsensusController(exp.link.uav_controller_id, g.system_id, gains, uav_channel),
        ]
    vehicle_ids = (u.system_id, g.system_id)
    controller_ids = [c.system_id for c in controllers]
    return Participants(
        uav, ugv,
        VehicleEndpoint(uav, u.system_id, controller_ids, home=exp.home),
        VehicleEndpoint(ugv, g.system_id, controller_ids, home=exp.home),
        [ControllerEndpoint(c, vehicle_ids) for c in controllers],
    )


@dataclass(slots=True)
class RunResult:
    experiment: Experiment
    controller: ControllerChoice | ExternalController
    metrics: RunMetrics
    timeseries: Sequence[tuple[float, ...]]  # one row per link tick, TIMESERIES_COLUMNS
    packets: int
    setpoints_accepted: int
    setpoints_rejected: int


ProgressCallback = Callable[[float, float], None]


class Transport(Protocol):
    """Carries a run's link beyond the process (rvzcli.live.transport); without one the run is self-contained."""

    def forward(self, packet: bytes, time_s: float) -> None:
        """Every packet an endpoint transmits (the link's tap)."""

    def start(self, link: Link, parts: Participants) -> None: ...

    def exchange(self, time_s: float) -> Mapping[int, Command]:
        """After the vehicles' telemetry of the tick at `time_s`: pace, take in and answer what arrived.
        Returns, by vehicle system id, the commands they hold that no in-process controller made."""

    def finish(self, time_s: float, termination: Termination) -> None: ...


ENGINE_VARIABLE = "RVZ_ENGINE"


def resolve_engine(engine: Engine) -> Engine:
    """`auto` becomes what the environment variable RVZ_ENGINE says (auto, compiled or plain), if set."""
    if engine is not Engine.AUTO:
        return engine
    value = os.environ.get(ENGINE_VARIABLE, "").strip().lower()
    if not value:
        return Engine.AUTO
    try:
        return Engine(value)
    except ValueError:
        raise RvzError(f"{ENGINE_VARIABLE}={value!r}: expected one of auto, compiled, plain") from None


def simulate(
    exp: Experiment, choice: ControllerChoice | ExternalController, tlog: TlogWriter | None = None,
    progress: ProgressCallback | None = None, transport: Transport | None = None, *,
    engine: Engine = Engine.AUTO,
) -> RunResult:
    """Run one experiment to landing, collision, divergence or the time limit.

    `engine` picks the loop: the compiled kernel (rvzcli.compiled, the default when numba works) or
    the plain Python loop below, which is the reference; both give the same packets and metrics.
    `auto` falls back to the plain loop, with a warning, when the kernel cannot be used. A run with
    a `transport` (a live UDP link) or an external controller always uses the plain loop, whose
    link the transport taps.
    """
    engine = resolve_engine(engine)
    live = transport is not None or isinstance(choice, ExternalController)
    if engine is Engine.COMPILED and live:
        raise RvzError("the compiled engine runs only self-contained runs (no --link, no external controller)")
    if engine is not Engine.PLAIN and not live:
        from rvzcli.engine.compiled import simulate_compiled  # imports numba only when it is wanted

        result = simulate_compiled(exp, choice, tlog, progress, required=engine is Engine.COMPILED)
        if result is not None:
            return result
    return simulate_plain(exp, choice, tlog, progress, transport)


def simulate_plain(
    exp: Experiment, choice: ControllerChoice | ExternalController, tlog: TlogWriter | None = None,
    progress: ProgressCallback | None = None, transport: Transport | None = None,
) -> RunResult:
    """The reference loop: every participant a Python object, every packet made by pymavlink."""
    parts = build_participants(exp, choice)
    link = Link(exp.sim.epoch_unix_s * 1_000_000, tlog, transport.forward if transport is not None else None)
    vehicle_links = (parts.uav_link, parts.ugv_link)
    for endpoint in (*vehicle_links, *parts.controllers):
        link.attach(endpoint)
    if transport is not None:
        transport.start(link, parts)

    uav_id, ugv_id = exp.uav.system_id, exp.ugv.system_id
    rx, ry, _ = exp.rendezvous.point_m
    landing_z = exp.rendezvous.landing_altitude_m
    z_tol = exp.rendezvous.landing_altitude_tolerance_m
    xy_tol = exp.rendezvous.landing_position_tolerance_m
    bound = exp.sim.divergence_distance_m
    dt = exp.sim.step_s
    substeps = exp.substeps_per_tick
    tick = substeps * dt
    heartbeat_every = max(1, round(exp.link.rate_hz / exp.link.heartbeat_hz))
    n_ticks = math.ceil(exp.sim.duration_s / tick - 1e-9)
    progress_every = max(1, round(1.0 / tick))  # report about once per simulated second

    acc = MetricsAccumulator(exp.obstacles)
    rows: list[tuple[float, ...]] = []
    held: dict[int, Command] = {}
    termination = Termination.TIME_LIMIT
    landing_time: float | None = None
    collision: str | None = None
    t = 0.0
    uav, ugv = parts.uav, parts.ugv
    acc.check_clearance(uav.position_m, ugv.position_m)

    for k in range(n_ticks):
        t = k * tick
        heartbeat = k % heartbeat_every == 0
        for endpoint in vehicle_links:
            link.transmit(endpoint, endpoint.telemetry_packets(t, heartbeat), t)
        if transport is not None:
            held.update(transport.exchange(t))
        for endpoint in parts.controllers:
            commands = endpoint.controller.update(t, endpoint.known)
            # packed in the order sent: each packet takes the endpoint's next sequence number
            packets = [endpoint.heartbeat_packet()] if heartbeat else []
            packets += endpoint.command_packets(commands, t)
            link.transmit(endpoint, packets, t)
            for command in commands:
                held[command.target_system] = command
        rows.append(_row(t, uav.position_m, ugv.position_m, ugv.state[2], rx, ry,
                         held.get(ugv_id), held.get(uav_id)))
        ugv_cmd, uav_cmd = held.get(ugv_id), held.get(uav_id)
        ugv_fb, ugv_tot = (ugv_cmd.feedback, ugv_cmd.total) if ugv_cmd else (_ZERO, _ZERO)
        uav_fb, uav_tot = (uav_cmd.feedback, uav_cmd.total) if uav_cmd else (_ZERO, _ZERO)

        ended = False
        for j in range(substeps):
            pa0, pg0 = uav.position_m, ugv.position_m
            uav.step(dt)
            ugv.step(dt)
            t = k * tick + (j + 1) * dt
            pa, pg = uav.position_m, ugv.position_m
            acc.add_efforts(dt, ugv_fb, ugv_tot, uav_fb, uav_tot)
            acc.add_motion(pa0, pa, pg0, pg)
            if not (uav.is_finite() and ugv.is_finite()) or max(map(abs, (*pa, *pg))) > bound:
                termination, ended = Termination.DIVERGED, True
                break
            collision = acc.check_clearance(pa, pg)
            if collision is not None:
                termination, ended = Termination.COLLISION, True
                break
            if math.hypot(pa[0] - pg[0], pa[1] - pg[1]) < xy_tol and abs(pa[2] - landing_z) < z_tol:
                termination, landing_time, ended = Termination.LANDED, t, True
                break
        if progress is not None and (ended or k % progress_every == 0):
            progress(t, exp.sim.duration_s)
        if ended:
            break
    if transport is not None:
        transport.finish(t, termination)

    descent_start = next((c.controller.descent_started_s for c in parts.controllers
                          if c.controller.descent_started_s is not None), None)
    return finish_run(
        exp, choice, termination, t, landing_time, descent_start, collision, acc, uav.position_m,
        ugv.position_m, rows, link.packets,
        parts.uav_link.setpoints_accepted + parts.ugv_link.setpoints_accepted,
        sum(parts.uav_link.setpoints_rejected.values()) + sum(parts.ugv_link.setpoints_rejected.values()),
    )


def finish_run(
    exp: Experiment, choice: ControllerChoice | ExternalController, termination: Termination, end_time_s: float,
    landing_time: float | None, descent_start: float | None, collision: str | None,
    acc: MetricsAccumulator, pa: Vec3, pg: Vec3, rows: Sequence[tuple[float, ...]], packets: int,
    accepted: int, rejected: int,
) -> RunResult:
    """The RunResult of a finished loop (either engine), from its accumulators and final positions."""
    rx, ry, _ = exp.rendezvous.point_m
    finite = termination is not Termination.DIVERGED
    metrics = RunMetrics(
        termination=termination, end_time_s=end_time_s, landing_time_s=landing_time,
        descent_start_s=descent_start,
        effort_ugv_controller=acc.effort_ugv_controller, effort_ugv_total=acc.effort_ugv_total,
        effort_uav_controller=acc.effort_uav_controller, effort_uav_total=acc.effort_uav_total,
        distance_ugv_m=acc.distance_ugv_m, distance_uav_m=acc.distance_uav_m,
        final_uav_to_rendezvous_m=math.hypot(pa[0] - rx, pa[1] - ry) if finite else math.nan,
        final_ugv_to_rendezvous_m=math.hypot(pg[0] - rx, pg[1] - ry) if finite else math.nan,
        final_separation_m=math.hypot(pa[0] - pg[0], pa[1] - pg[1]) if finite else math.nan,
        final_uav_altitude_m=pa[2],
        min_clearance_uav_m=tuple(acc.min_clearance_uav),
        min_clearance_ugv_m=tuple(acc.min_clearance_ugv),
        collision=collision,
    )
    return RunResult(exp, choice, metrics, rows, packets, accepted, rejected)


def _row(t: float, pa: Vec3, pg: Vec3, heading: float, rx: float, ry: float,
         ugv_cmd: Command | None, uav_cmd: Command | None) -> tuple[float, ...]:
    gu, go = (ugv_cmd.feedback, ugv_cmd.avoidance) if ugv_cmd else (_ZERO, _ZERO)
    au, ao = (uav_cmd.feedback, uav_cmd.avoidance) if uav_cmd else (_ZERO, _ZERO)
    return (
        t, pa[0], pa[1], pa[2], pg[0], pg[1], heading,
        pa[0] - pg[0], pa[1] - pg[1], rx - pg[0], ry - pg[1],
        gu[0], gu[1], go[0], go[1], au[0], au[1], au[2], ao[0], ao[1], ao[2],
    )


__all__ = ["TIMESERIES_COLUMNS", "ControllerChoice", "Engine", "ExternalController", "RunResult", "SetpointKind",
           "Transport", "simulate", "simulate_plain"]

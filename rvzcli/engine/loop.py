"""The one loop that owns time: builds a run's world, advances it tick by tick with the compiled
rules (rvzcli.engine.tick), writes the tlog as it goes, and returns a `RunResult`.

Without a live peer and with a compiled controller plug-in, the compiled loop runs about one
simulated second per call (the tlog records and progress are written in between); with a
`Transport` (a live UDP link) or a plain-Python plug-in, the same compiled phases run one tick at
a time so that packets can cross to and from the outside between them.
"""

from __future__ import annotations

import math

import numpy as np

from rvzcli.config.experiment import Experiment
from rvzcli.control import registry
from rvzcli.control.base import ControllerPlugin, no_update
from rvzcli.control.choice import EXTERNAL, ControllerChoice
from rvzcli.core.errors import RvzError
from rvzcli.core.lazy_jit import typed
from rvzcli.engine import tick as T
from rvzcli.engine.interfaces import ProgressCallback, Transport
from rvzcli.engine.layout import RUNNING, ControllerInts, GlobalInts, Globals
from rvzcli.engine.results import TIMESERIES_COLUMNS, RunResult, build_result, termination_of
from rvzcli.engine.world import build_world
from rvzcli.link.tlog import TlogWriter
from rvzcli.onboard.state import VehicleInts

TICKS_PER_CALL_S = 5.0  # simulated seconds per call: the tlog and progress are written in between
COMPILED_CALL_S = 60.0  # the same for one pair when no peer is live (a fleet of N pairs: 1/N of it), as
# each call from Python costs ~0.1 ms and its buffers stay under ~15 MB (mostly untouched) per pair
MAX_RATE_HZ = 1000.0  # time_boot_ms has 1 ms resolution: faster ticks could not be told apart
class EngineError(RvzError):
    pass


def validate(exp: Experiment, transport: Transport | None = None) -> None:
    """Refuse, in one line, values that make a run impossible before it starts."""
    if transport is not None and exp.link.impaired:
        raise EngineError(f"{exp.source}: [link] delay, jitter and loss are simulated in-process only; with a "
                          "live link (--link, rvz serve) the network is the link: set them to 0")
    if exp.link.rate_hz > MAX_RATE_HZ:
        raise EngineError(f"{exp.source}: [link] rate_hz = {exp.link.rate_hz:g}: at most {MAX_RATE_HZ:g} Hz "
                          "(MAVLink's time_boot_ms counts milliseconds, so faster ticks would share a time stamp)")


class EngineRun:
    """One run's world and the tlog it writes; the seam a live transport works through."""

    def __init__(self, exp: Experiment, plugin: ControllerPlugin | None, tlog: TlogWriter | None,
                 ticks_per_call: int, keep_packets: bool = False, keep_rows: bool = True) -> None:
        """`keep_packets`: buffer the packets even without a tlog (a live transport forwards them);
        `keep_rows` False: no timeseries rows (a metrics-only run)."""
        self.exp, self.plugin, self.tlog = exp, plugin, tlog
        self.world, self.vehicles = build_world(exp, plugin, ticks_per_call=ticks_per_call,
                                                write_tlog=tlog is not None or keep_packets, keep_rows=keep_rows)
        self.rows: list[np.ndarray] = []
        self._tick_start = 0  # tlog bytes when the current tick began
        self._views: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | None = None

    def controller_views(self) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Per controller role instance: its role and its views of the world (known rows, parameters,
        memory, command rows), as a plain-Python `update` takes them; made once (they never move)."""
        if self._views is None:
            w = self.world
            self._views = [(int(ci[ControllerInts.role]), w.known[c, :ci[ControllerInts.n_heard]], w.cparams[c],
                            w.memory[c], w.out[c, :ci[ControllerInts.n_commands]]) for c, ci in enumerate(w.ci)]
        return self._views

    def flush(self) -> None:
        """Write the buffered tlog records and keep the buffered rows."""
        gi = self.world.gi
        if self.tlog is not None and gi[GlobalInts.tlog_records]:
            self.tlog.write_records(memoryview(self.world.tbuf[:gi[GlobalInts.tlog_bytes]]),
                                    int(gi[GlobalInts.tlog_records]))  # written from the buffer, no copy
        if gi[GlobalInts.rows]:
            self.rows.append(self.world.rows[:gi[GlobalInts.rows]].copy())
        gi[GlobalInts.tlog_bytes] = gi[GlobalInts.tlog_records] = gi[GlobalInts.rows] = 0
        self._tick_start = 0

    # ---------------------------------------------------------------------- the live seam
    def begin_tick(self, k: int) -> None:
        self._tick_start = int(self.world.gi[GlobalInts.tlog_bytes])
        T.begin_tick(self.world, k)

    def tick_packets(self) -> list[bytes]:
        """The packets logged since the current tick began (the vehicles' telemetry)."""
        data = self.world.tbuf[self._tick_start:self.world.gi[GlobalInts.tlog_bytes]].tobytes()
        packets, i = [], 0
        while i < len(data):
            length = data[i + 9] + 12 + (13 if data[i + 10] & 1 else 0)
            packets.append(data[i + 8:i + 8 + length])
            i += 8 + length
        return packets

    def inject(self, packet: bytes, k: int, signature_verdict: int = 0) -> int:
        """A packet from beyond the process: logged, and obeyed if it is a setpoint a vehicle accepts;
        returns that vehicle's index, or -1."""
        n = len(packet)
        if n > self.world.pkt.shape[0]:
            return -1
        self.world.pkt[:n] = np.frombuffer(packet, np.uint8)
        return int(T.inject(self.world, n, signature_verdict, k))

    def log(self, packet: bytes, k: int) -> None:
        """A packet sent beyond the process (a service's answer): logged at tick k's time."""
        n = len(packet)
        self.world.pkt[:n] = np.frombuffer(packet, np.uint8)
        T.log_packet(self.world, n, T.tlog_stamp(self.world, T.tick_time(self.world, k)))

    def next_seq(self, vehicle: int) -> int:
        return int(T.next_seq(self.world.vi[vehicle], VehicleInts.seq))


def simulate(
    exp: Experiment, choice: str, tlog: TlogWriter | None = None, progress: ProgressCallback | None = None,
    transport: Transport | None = None, *, engine: object = None, timeseries: bool = True,
) -> RunResult:
    """Run one experiment to landing, collision, divergence or the time limit.

    `choice` names a controller plug-in (rvzcli.control.registry: "consensus", "joint", ..., or a
    path to a plug-in file), or "external": no controller in the process (the vehicles obey what a
    `transport` brings in). `engine` is accepted for compatibility and ignored: there is one engine.
    `timeseries` False: the result has no timeseries rows (a sweep's metrics-only run: the same metrics,
    without recording and copying some 8,000 rows).
    """
    validate(exp, transport)
    plugin = None if str(choice) == EXTERNAL else registry.get(str(choice))
    tick_s = exp.substeps_per_tick * exp.sim.step_s
    n_ticks = math.ceil(exp.sim.duration_s / tick_s - 1e-9)
    stepped = transport is not None or (plugin is not None and not plugin.compiled)
    chunk_s = TICKS_PER_CALL_S if stepped else COMPILED_CALL_S / len(exp.pairs)
    per_call = max(1, min(n_ticks, round(chunk_s / tick_s)))
    run = EngineRun(exp, plugin, tlog, per_call, keep_packets=transport is not None, keep_rows=timeseries)
    w = run.world
    T.check_termination(w, 0.0)  # the start counts for the least clearances too
    w.gi[GlobalInts.termination] = RUNNING  # (a start inside an obstacle is refused by the schema)
    if transport is not None:
        transport.start(run)
    try:
        _run_ticks(run, n_ticks, per_call, progress, transport, stepped)
    except BaseException as error:  # a live run stops between two ticks (signals wait for its safe points)
        if transport is not None:
            abort = getattr(transport, "abort", None)
            if abort is not None:
                abort(run, error)  # the peers are told
            run.flush()  # the tlog holds every whole packet up to here
        raise
    end_s = float(run.world.g[Globals.end_s])
    termination = termination_of(run.world)
    if transport is not None:
        transport.finish(run, end_s, termination)
        run.flush()
    return build_result(run, str(choice), termination, end_s)


def _run_ticks(run: EngineRun, n_ticks: int, per_call: int, progress: ProgressCallback | None,
               transport: Transport | None, stepped: bool) -> None:
    """Every tick to the end of the run, writing the tlog and reporting progress in between;
    `stepped`: phase by phase from Python (a live peer or a plain-Python controller)."""
    plugin, exp = run.plugin, run.exp
    update = plugin.update if plugin is not None else no_update()
    k = 0
    while k < n_ticks:
        k = _step_ticks(run, k, min(n_ticks, k + per_call), transport) if stepped else \
            int(T.run_ticks(run.world, k, min(n_ticks, k + per_call), update))
        run.flush()
        if progress is not None:
            progress(float(run.world.g[Globals.end_s]), exp.sim.duration_s)
        if run.world.gi[GlobalInts.termination] != RUNNING:
            break


def _step_ticks(run: EngineRun, k: int, k_end: int, transport: Transport | None) -> int:
    """Ticks k .. k_end - 1 phase by phase (a live peer, or a plain-Python controller)."""
    w, plugin = run.world, run.plugin
    while k < k_end and T.room_for_tick(w):
        run.begin_tick(k)
        if transport is not None:
            transport.exchange(run, k, float(T.tick_time(w, k)))
            if w.gi[GlobalInts.termination] != RUNNING:  # the link ended the run (lock-step: controller lost)
                break
        if plugin is not None:
            controllers_turn(run, k)
        k += 1
        if T.end_tick(w, k - 1) != RUNNING:
            break
    return k


def controllers_turn(run: EngineRun, k: int) -> None:
    """Every controller's update and setpoints in tick k, from what it heard (its `known` rows): the
    compiled plug-in inside the compiled tick, a plain-Python one called here (also `rvz fly`'s turn)."""
    w, plugin = run.world, run.plugin
    assert plugin is not None
    if plugin.compiled:
        typed(T.controllers_tick, T.CONTROLLERS_TICK_SIGNATURE)(w, k, plugin.update)
        return
    t = float(T.tick_time(w, k))
    update = plugin.update
    for c, (role, known, params, memory, out) in enumerate(run.controller_views()):
        T.send_commands(w, c, k, int(update(t, role, known, params, memory, w.obstacles, out)))


__all__ = ["EXTERNAL", "TIMESERIES_COLUMNS", "ControllerChoice", "EngineRun", "RunResult", "Transport", "simulate"]

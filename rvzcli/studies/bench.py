"""`rvz bench`: the engine's speed on this machine, each figure printed against its target.

Targets (for a 2-core machine, from the engine issue):
- a full scenario-1 consensus run with the MAVLink link and the tlog: >= 4,000x real time;
- `rvz simulate` as a whole process with a warm numba cache: <= 0.5 s; `rvz --help`: <= 0.25 s;
- 1,000 metrics-only runs of varied experiments on every core: <= 15 s;
- fleets of independent pairs with the tlog: 10 pairs >= 400x, 100 pairs >= 40x, and the wall time
  per simulated second printed against the number of pairs (1 ... 100), with how linear it is;
- a plain-Python controller plug-in (experiments/python_controller.py): >= 200x.
Times are medians of several repetitions after a warm-up (numba's cache load is reported apart).
The machine's load average is printed with them: on a shared machine it moves every figure.
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from rvzcli.config.experiment import Experiment, load_experiment
from rvzcli.config.scenarios import scenario_path
from rvzcli.control import registry
from rvzcli.control.choice import ControllerChoice
from rvzcli.engine import tick as T
from rvzcli.engine.layout import GlobalInts
from rvzcli.engine.loop import EngineRun, simulate
from rvzcli.engine.results import RunResult
from rvzcli.link.tlog import TlogWriter
from rvzcli.studies.bench_options import Engine
from rvzcli.studies.fleets import independent_pairs

FULL_RUN_TARGET_X = 4000.0
PROCESS_TARGET_S, HELP_TARGET_S = 0.5, 0.25
SWEEP_TARGET_RUNS, SWEEP_TARGET_S = 1000, 15.0
FLEET_TARGETS_X = {10: 400.0, 100: 40.0}
FLEET_PAIRS = (1, 2, 5, 10, 20, 50, 100)
FLEET_SIMULATED_S = 20.0
PLUGIN_TARGET_X = 200.0
PLUGIN_FILE = Path(__file__).resolve().parents[2] / "experiments" / "python_controller.py"


@dataclass(frozen=True, slots=True)
class RunTiming:
    """Wall-clock seconds of several repetitions of one run, and the simulated seconds it covers."""

    wall_s: tuple[float, ...]
    simulated_s: float
    packets: int

    @property
    def median_s(self) -> float:
        return statistics.median(self.wall_s)

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.median_s


def _run(exp: Experiment, choice: str, tlog_dir: Path | None) -> RunResult:
    if tlog_dir is None:
        return simulate(exp, choice)
    with TlogWriter(tlog_dir / "run.tlog") as tlog:
        return simulate(exp, choice, tlog)


def time_run(exp: Experiment, choice: str, with_tlog: bool, repeats: int) -> RunTiming:
    """Median-ready timings of `simulate` (a warm-up run first, not counted)."""
    with tempfile.TemporaryDirectory(prefix="rvz-bench-") as tmp:
        tlog_dir = Path(tmp) if with_tlog else None
        result = _run(exp, choice, tlog_dir)
        walls = []
        for _ in range(repeats):
            start = time.perf_counter()
            result = _run(exp, choice, tlog_dir)
            walls.append(time.perf_counter() - start)
    return RunTiming(tuple(walls), result.metrics.end_time_s, result.packets)


def warm_up(exp: Experiment, choice: str) -> float:
    """Seconds of the first, short run in this process (numba loads the compiled engine)."""
    short = dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, duration_s=1.0))
    start = time.perf_counter()
    simulate(short, choice)
    return time.perf_counter() - start


def process_times(repeats: int) -> tuple[float, float]:
    """Median wall seconds of `rvz --help` and of `rvz simulate` (scenario 1) as whole processes."""
    command = [sys.executable, "-m", "rvzcli"]
    with tempfile.TemporaryDirectory(prefix="rvz-bench-") as tmp:
        def timed(args: list[str]) -> float:
            start = time.perf_counter()
            subprocess.run([*command, *args], check=True, capture_output=True, cwd=tmp, timeout=120)
            return time.perf_counter() - start

        timed(["simulate", "--out", "warm", "-q"])  # the numba cache is warm from here on
        help_s = statistics.median(timed(["--help"]) for _ in range(repeats))
        run_s = statistics.median(timed(["simulate", "--out", f"run{i}", "-q"]) for i in range(repeats))
    return help_s, run_s


# ------------------------------------------------------------------------------------------ sweeps

def sweep_cases(base: Experiment, n_runs: int, seed: int = 6) -> list[tuple[Experiment, ControllerChoice]]:
    """`n_runs` varied experiments: both controllers, start positions and gains drawn around `base`.

    The draws are fixed by `seed`, so a sweep is the same on every machine. Ranges: UAV start
    +-0.5 m in x and y, UGV start +-0.3 m, consensus gains and descent trigger +-10 %.
    """
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n_runs):
        dx, dy, gx, gy = rng.uniform(-1.0, 1.0, 4)
        k_scale, trigger_scale = rng.uniform(0.9, 1.1, 2)
        u, g, c = base.uav, base.ugv, base.consensus
        exp = dataclasses.replace(
            base,
            name=f"{base.name}-sweep{i}",
            uavs=(dataclasses.replace(u, position_m=(u.position_m[0] + 0.5 * dx, u.position_m[1] + 0.5 * dy,
                                                     u.position_m[2])),),
            ugvs=(dataclasses.replace(g, position_m=(g.position_m[0] + 0.3 * gx, g.position_m[1] + 0.3 * gy)),),
            consensus=dataclasses.replace(c, k1=c.k1 * k_scale, k3=c.k3 * k_scale),
            descent=dataclasses.replace(base.descent,
                                        trigger_distance_m=base.descent.trigger_distance_m * trigger_scale),
        )
        cases.append((exp, ControllerChoice.JOINT if i % 2 else ControllerChoice.CONSENSUS))
    return cases


def _sweep_one(case: tuple[Experiment, ControllerChoice]) -> tuple[float, float]:
    """One metrics-only run: its simulated seconds and the CPU seconds it took in this worker."""
    exp, choice = case
    start = time.process_time()
    simulated = simulate(exp, choice, timeseries=False).metrics.end_time_s
    return simulated, time.process_time() - start


def _warm_worker() -> None:
    warm_up(load_experiment(scenario_path(1)), ControllerChoice.CONSENSUS)


def _hold(seconds: float) -> None:
    time.sleep(seconds)


@dataclass(frozen=True, slots=True)
class SweepTiming:
    runs: int
    workers: int
    wall_s: float
    simulated_s: float
    cpu_s: float  # CPU seconds of the runs themselves, summed over the workers

    @property
    def runs_per_s(self) -> float:
        return self.runs / self.wall_s

    @property
    def cpu_per_run_s(self) -> float:
        return self.cpu_s / self.runs


def time_sweep(base: Experiment, n_runs: int, workers: int | None = None) -> SweepTiming:
    """`n_runs` metrics-only runs on a process pool (one worker per core), each worker warmed up first."""
    workers = workers or os.cpu_count() or 1
    cases = sweep_cases(base, n_runs)
    with ProcessPoolExecutor(max_workers=workers, initializer=_warm_worker) as pool:
        list(pool.map(_hold, [0.2] * workers))  # start (and so warm up) every worker
        start = time.perf_counter()
        results = list(pool.map(_sweep_one, cases, chunksize=max(1, n_runs // (8 * workers))))
        wall = time.perf_counter() - start
    return SweepTiming(n_runs, workers, wall, sum(r[0] for r in results), sum(r[1] for r in results))


# ------------------------------------------------------------------------------------------ fleets

@dataclass(frozen=True, slots=True)
class FleetTiming:
    pairs: int
    wall_s: float
    simulated_s: float
    packets: int

    @property
    def ms_per_simulated_s(self) -> float:
        return 1000.0 * self.wall_s / self.simulated_s

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.wall_s


def time_fleets(pair_counts: Sequence[int], repeats: int, simulated_s: float = FLEET_SIMULATED_S
                ) -> list[FleetTiming]:
    """Consensus fleets of independent scenario-1 pairs (rvzcli.studies.fleets), tlog written."""
    timings = []
    for pairs in pair_counts:
        exp = independent_pairs(scenario_path(1), pairs, spacing_m=20.0)
        exp = dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, duration_s=simulated_s))
        run = time_run(exp, ControllerChoice.CONSENSUS, True, repeats)
        timings.append(FleetTiming(pairs, run.median_s, run.simulated_s, run.packets))
    return timings


def linearity(timings: Sequence[FleetTiming]) -> tuple[float, float, float]:
    """Least-squares line of wall ms per simulated second against pairs: slope, intercept, and the
    ratio of the largest fleet's measured cost to the line's (1.0: linear)."""
    x = np.array([t.pairs for t in timings], float)
    y = np.array([t.ms_per_simulated_s for t in timings])
    slope, intercept = np.polyfit(x[:-1], y[:-1], 1) if len(x) > 2 else np.polyfit(x, y, 1)
    return float(slope), float(intercept), float(y[-1] / (slope * x[-1] + intercept))


# ------------------------------------------------------------------------------------ engine phases
# (numba caches these with the tick's phases compiled in: edit this file when the world's layouts change,
# so that the cache is renewed)

@njit(cache=True)
def _telemetry_loop(w, ticks: int) -> None:  # type: ignore[no-untyped-def]
    for k in range(ticks):
        T.begin_tick(w, k)
        w.gi[GlobalInts.tlog_bytes] = 0


@njit(cache=True)
def _controllers_loop(w, ticks: int, update) -> None:  # type: ignore[no-untyped-def]
    for k in range(ticks):
        T.controllers_tick(w, k, update)
        w.gi[GlobalInts.tlog_bytes] = 0


@njit(cache=True)
def _plants_loop(w, ticks: int) -> None:  # type: ignore[no-untyped-def]
    for k in range(ticks):
        T.advance(w, k)


def phase_split(exp: Experiment, choice: str) -> dict[str, float]:
    """Seconds a full run spends in each phase of the compiled tick, each phase timed alone as often
    as the run calls it (rvzcli.engine.tick): the vehicles' telemetry (encode, log, decode, deliver),
    the controllers' turns (update, setpoints, the vehicles' checks), the plants with their metrics
    and termination checks."""
    plugin = registry.get(choice)
    ticks = len(simulate(exp, choice).timeseries)
    loops: dict[str, Callable[..., None]] = {
        "vehicles' telemetry": lambda w, n: _telemetry_loop(w, n),
        "controllers": lambda w, n: _controllers_loop(w, n, plugin.update),
        "plants, metrics, termination": lambda w, n: _plants_loop(w, n),
    }
    parts = {}
    for name, loop in loops.items():
        loop(EngineRun(exp, plugin, None, ticks).world, 2)  # compile (or load) the timing loop
        world = EngineRun(exp, plugin, None, ticks).world
        T.begin_tick(world, 0)
        start = time.perf_counter()
        loop(world, ticks)
        parts[name] = time.perf_counter() - start
    return parts


# ------------------------------------------------------------------------------------------ report

@dataclass(frozen=True, slots=True)
class BenchReport:
    engine: str
    warm_up_s: float
    with_tlog: RunTiming
    without_tlog: RunTiming
    process: tuple[float, float] | None  # rvz --help, rvz simulate [s]
    sweep: SweepTiming | None
    fleets: list[FleetTiming]
    plugin: RunTiming | None
    phases: dict[str, float]
    load_before: tuple[float, float, float]
    load_after: tuple[float, float, float]


def run_benchmark(engine: Engine, repeats: int = 5, sweep_runs: int = 200, profile: bool = True,
                  say: Callable[[str], None] = lambda _m: None, fleet_pairs: Sequence[int] = FLEET_PAIRS,
                  processes: bool = True) -> BenchReport:
    load_before = os.getloadavg()
    exp = load_experiment(scenario_path(1))
    choice = ControllerChoice.CONSENSUS
    say("warm-up")
    warm = warm_up(exp, choice)
    say("full run with tlog")
    with_tlog = time_run(exp, choice, True, repeats)
    say("full run without tlog")
    without_tlog = time_run(exp, choice, False, repeats)
    process = None
    if processes:
        say("whole processes (rvz --help, rvz simulate)")
        process = process_times(max(1, min(repeats, 3)))
    sweep = None
    if sweep_runs > 0:
        say(f"sweep of {sweep_runs} runs")
        sweep = time_sweep(exp, sweep_runs)
    say(f"fleets of {', '.join(map(str, fleet_pairs))} pairs")
    fleets = time_fleets(fleet_pairs, max(1, min(repeats, 3)))
    say("plain-Python plug-in")
    plugin = time_run(exp, str(PLUGIN_FILE), True, max(1, min(repeats, 3))) if PLUGIN_FILE.is_file() else None
    phases: dict[str, float] = {}
    if profile:
        say("engine phases")
        phases = phase_split(exp, choice)
    return BenchReport(str(engine), warm, with_tlog, without_tlog, process, sweep, fleets, plugin, phases,
                       load_before, os.getloadavg())


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def format_report(report: BenchReport) -> list[str]:
    w, n = report.with_tlog, report.without_tlog
    before, after = report.load_before, report.load_after
    lines = [
        f"engine: one, compiled ({report.engine}); {os.cpu_count()} cores, load average (1, 5, 15 min) before "
        f"{before[0]:.2f} {before[1]:.2f} {before[2]:.2f}, after {after[0]:.2f} {after[1]:.2f} {after[2]:.2f}; "
        f"times are medians of {len(w.wall_s)} runs after a warm-up",
        f"warm-up (first 1-s run in the process, incl. loading the compiled engine): {report.warm_up_s:.3f} s",
        f"scenario 1 consensus, {w.simulated_s:.2f} s simulated, {w.packets} MAVLink packets",
        f"  with link + tlog:    {w.median_s:.3f} s  = {w.real_time_factor:7.0f}x real time "
        f"(target >= {FULL_RUN_TARGET_X:.0f}x: {_verdict(w.real_time_factor >= FULL_RUN_TARGET_X)}) "
        f"runs: {_fmt_list(w.wall_s)}",
        f"  with link, no tlog:  {n.median_s:.3f} s  = {n.real_time_factor:7.0f}x real time "
        f"runs: {_fmt_list(n.wall_s)}",
    ]
    if report.process is not None:
        help_s, run_s = report.process
        lines.append(f"whole processes: rvz --help {help_s:.3f} s (target <= {HELP_TARGET_S:g} s: "
                     f"{_verdict(help_s <= HELP_TARGET_S)}), rvz simulate {run_s:.3f} s (target <= "
                     f"{PROCESS_TARGET_S:g} s: {_verdict(run_s <= PROCESS_TARGET_S)})")
    lines += _sweep_lines(report.sweep) + _fleet_lines(report.fleets)
    if report.plugin is not None:
        p = report.plugin
        lines.append(f"plain-Python plug-in (experiments/python_controller.py, scenario 1, tlog): {p.median_s:.3f} s "
                     f"= {p.real_time_factor:.0f}x real time (target >= {PLUGIN_TARGET_X:.0f}x: "
                     f"{_verdict(p.real_time_factor >= PLUGIN_TARGET_X)})")
    if report.phases:
        lines.append("inside the compiled tick (each phase timed alone over a full run):")
        lines += [f"  {name:<32} {sec * 1000:7.1f} ms" for name, sec in report.phases.items()]
    return lines


def _sweep_lines(s: SweepTiming | None) -> list[str]:
    if s is None:
        return []
    projected = SWEEP_TARGET_RUNS / s.runs_per_s
    idle = SWEEP_TARGET_RUNS * s.cpu_per_run_s / s.workers
    return [
        f"sweep: {s.runs} metrics-only runs ({s.simulated_s:.0f} s simulated) on {s.workers} workers in "
        f"{s.wall_s:.2f} s = {s.runs_per_s:.1f} runs/s; {SWEEP_TARGET_RUNS} runs in {projected:.1f} s "
        f"(target <= {SWEEP_TARGET_S:.0f} s: {_verdict(projected <= SWEEP_TARGET_S)})",
        f"  CPU per run {s.cpu_per_run_s * 1000:.0f} ms: on {s.workers} otherwise idle cores "
        f"{SWEEP_TARGET_RUNS} runs would take {idle:.1f} s (the wall figure above includes other load)",
    ]


def _fleet_lines(fleets: Sequence[FleetTiming]) -> list[str]:
    if not fleets:
        return []
    lines = [f"fleets of independent pairs (consensus, {fleets[0].simulated_s:.0f} s simulated, tlog):",
             "  pairs   wall [s]   ms per simulated s   real time   packets"]
    for f in fleets:
        target = FLEET_TARGETS_X.get(f.pairs)
        verdict = f"  (target >= {target:.0f}x: {_verdict(f.real_time_factor >= target)})" if target else ""
        lines.append(f"  {f.pairs:5d} {f.wall_s:10.3f} {f.ms_per_simulated_s:20.2f} {f.real_time_factor:10.0f}x "
                     f"{f.packets:9d}{verdict}")
    if len(fleets) >= 3:
        slope, intercept, ratio = linearity(fleets)
        lines.append(f"  line through all but the largest: {slope:.3f} ms per pair + {intercept:.3f} ms; the "
                     f"largest costs {ratio:.2f}x the line's value (1.00: linear)")
    return lines


def _fmt_list(values: Sequence[float]) -> str:
    return " ".join(f"{v:.3f}" for v in values)

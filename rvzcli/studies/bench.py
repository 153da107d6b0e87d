"""The speed benchmark (README, "Speed"): real-time factors, sweep throughput and where the time goes.

Figures, each printed against its target (the targets are for a 2-core machine):
- a full scenario-1 consensus run with the MAVLink link and the tlog written: >= 300x real time;
- the same run without the tlog: >= 1,000x real time;
- a sweep of metrics-only runs of varied experiments on every core, extrapolated to 1,000 runs:
  under 60 s.
Every time is the median of several repetitions, measured after a warm-up run (so a compiled
kernel's compilation, or its load from the cache, is reported apart and not counted in the runs).
"""

from __future__ import annotations

import cProfile
import dataclasses
import os
import pstats
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rvzcli.config.experiment import Experiment, load_experiment
from rvzcli.config.scenarios import scenario_path
from rvzcli.engine.loop import ControllerChoice, Engine, RunResult, simulate
from rvzcli.link.tlog import TlogWriter

FULL_RUN_TLOG_TARGET_X = 300.0
FULL_RUN_NO_TLOG_TARGET_X = 1000.0
SWEEP_TARGET_RUNS = 1000
SWEEP_TARGET_S = 60.0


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


def _run(exp: Experiment, choice: ControllerChoice, engine: Engine, tlog_dir: Path | None) -> RunResult:
    if tlog_dir is None:
        return simulate(exp, choice, engine=engine)
    with TlogWriter(tlog_dir / "run.tlog") as tlog:
        return simulate(exp, choice, tlog, engine=engine)


def time_run(exp: Experiment, choice: ControllerChoice, engine: Engine, with_tlog: bool,
             repeats: int) -> RunTiming:
    """Median-ready timings of `simulate` (a warm-up run first, not counted)."""
    with tempfile.TemporaryDirectory(prefix="rvz-bench-") as tmp:
        tlog_dir = Path(tmp) if with_tlog else None
        result = _run(exp, choice, engine, tlog_dir)
        walls = []
        for _ in range(repeats):
            start = time.perf_counter()
            result = _run(exp, choice, engine, tlog_dir)
            walls.append(time.perf_counter() - start)
    return RunTiming(tuple(walls), result.metrics.end_time_s, result.packets)


def warm_up(exp: Experiment, choice: ControllerChoice, engine: Engine) -> float:
    """Seconds of the first, short run in this process (compiles or loads a compiled kernel)."""
    short = dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, duration_s=1.0))
    start = time.perf_counter()
    simulate(short, choice, engine=engine)
    return time.perf_counter() - start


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
            uav=dataclasses.replace(u, position_m=(u.position_m[0] + 0.5 * dx, u.position_m[1] + 0.5 * dy,
                                                   u.position_m[2])),
            ugv=dataclasses.replace(g, position_m=(g.position_m[0] + 0.3 * gx, g.position_m[1] + 0.3 * gy)),
            consensus=dataclasses.replace(c, k1=c.k1 * k_scale, k3=c.k3 * k_scale),
            descent=dataclasses.replace(base.descent,
                                        trigger_distance_m=base.descent.trigger_distance_m * trigger_scale),
        )
        cases.append((exp, ControllerChoice.JOINT if i % 2 else ControllerChoice.CONSENSUS))
    return cases


def _sweep_one(case: tuple[Experiment, ControllerChoice, Engine]) -> tuple[float, float]:
    """One metrics-only run: its simulated seconds and the CPU seconds it took in this worker."""
    exp, choice, engine = case
    start = time.process_time()
    simulated = simulate(exp, choice, engine=engine).metrics.end_time_s
    return simulated, time.process_time() - start


def _warm_worker(engine: Engine) -> None:
    warm_up(load_experiment(scenario_path(1)), ControllerChoice.CONSENSUS, engine)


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


def time_sweep(base: Experiment, n_runs: int, engine: Engine, workers: int | None = None) -> SweepTiming:
    """Metrics-only runs (no tlog, no files) of `sweep_cases` on a process pool, one per core.

    The pool's workers are started and warmed up (kernel loaded) before the clock starts."""
    workers = workers or os.cpu_count() or 1
    cases = [(exp, choice, engine) for exp, choice in sweep_cases(base, n_runs)]
    with ProcessPoolExecutor(max_workers=workers, initializer=_warm_worker, initargs=(engine,)) as pool:
        list(pool.map(_hold, [0.2] * workers))  # start (and so warm up) every worker
        start = time.perf_counter()
        results = list(pool.map(_sweep_one, cases, chunksize=max(1, n_runs // (8 * workers))))
        wall = time.perf_counter() - start
    return SweepTiming(n_runs, workers, wall, sum(r[0] for r in results), sum(r[1] for r in results))


# ----------------------------------------------------------------------------------------- profile

CATEGORIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("compiled kernel", ("rvzcli/engine/kernel.py", "rvzcli/engine/compiled.py")),
    ("plant + autopilots", ("rvzcli/models/", "rvzcli/onboard/")),
    ("controllers", ("rvzcli/control/",)),
    ("avoidance", ("rvzcli/control/avoidance.py",)),
    ("MAVLink encode/decode", ("pymavlink/", "fastcrc", "rvzcli/link/bus.py", "rvzcli/link/endpoints.py",
                               "rvzcli/core/frames.py")),
    ("logging (tlog)", ("rvzcli/link/tlog.py",)),
    ("metrics", ("rvzcli/engine/metrics.py",)),
    ("loop (sim.py)", ("rvzcli/engine/loop.py",)),
)


def _category(filename: str) -> str:
    path = filename.replace(os.sep, "/")
    for name, markers in CATEGORIES:
        if any(marker in path for marker in markers):
            return name
    return "other"


def profile_breakdown(exp: Experiment, choice: ControllerChoice, engine: Engine
                      ) -> tuple[dict[str, float], list[tuple[str, float, int]]]:
    """Where one full run with the tlog spends its time, from cProfile.

    Own time (tottime) of every function goes to the category of its module; the time of built-in
    functions (math.cos, file writes, a compiled kernel's entry...) goes to their callers' categories
    in proportion to the calls. Returns shares of the total per category and the top entries."""
    with tempfile.TemporaryDirectory(prefix="rvz-profile-") as tmp:
        profiler = cProfile.Profile()
        profiler.enable()
        _run(exp, choice, engine, Path(tmp))
        profiler.disable()
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    seconds: dict[str, float] = {}
    for (filename, _line, _name), (_cc, _nc, tottime, _ct, callers) in stats.items():
        if filename != "~":
            cat = _category(filename)
            seconds[cat] = seconds.get(cat, 0.0) + tottime
            continue
        caller_tt = {caller: c[2] for caller, c in callers.items()}
        total = sum(caller_tt.values())
        for (caller_file, _l, _n), share in caller_tt.items():
            cat = _category(caller_file)
            seconds[cat] = seconds.get(cat, 0.0) + (tottime * share / total if total > 0 else 0.0)
        if not caller_tt:
            seconds["other"] = seconds.get("other", 0.0) + tottime
    grand = sum(seconds.values()) or 1.0
    shares = {k: v / grand for k, v in sorted(seconds.items(), key=lambda kv: -kv[1])}
    top = sorted(((f"{Path(f).name}:{line}({name})", v[2], v[1]) for (f, line, name), v in stats.items()),
                 key=lambda row: -row[1])[:12]
    return shares, top


# ------------------------------------------------------------------------------------------ report

@dataclass(frozen=True, slots=True)
class BenchReport:
    engine: str
    warm_up_s: float
    with_tlog: RunTiming
    without_tlog: RunTiming
    sweep: SweepTiming | None
    shares: dict[str, float]
    top: list[tuple[str, float, int]]
    kernel_split: dict[str, float]
    load_before: tuple[float, float, float]
    load_after: tuple[float, float, float]


def run_benchmark(engine: Engine, repeats: int = 5, sweep_runs: int = 200, profile: bool = True,
                  say: Callable[[str], None] = lambda _m: None) -> BenchReport:
    load_before = os.getloadavg()
    exp = load_experiment(scenario_path(1))
    choice = ControllerChoice.CONSENSUS
    say("warm-up")
    warm = warm_up(exp, choice, engine)
    say("full run with tlog")
    with_tlog = time_run(exp, choice, engine, True, repeats)
    say("full run without tlog")
    without_tlog = time_run(exp, choice, engine, False, repeats)
    sweep = None
    if sweep_runs > 0:
        say(f"sweep of {sweep_runs} runs")
        sweep = time_sweep(exp, sweep_runs, engine)
    shares: dict[str, float] = {}
    top: list[tuple[str, float, int]] = []
    split: dict[str, float] = {}
    if profile:
        say("profile")
        shares, top = profile_breakdown(exp, choice, engine)
        split = kernel_split(exp, choice, engine)
    return BenchReport(str(engine), warm, with_tlog, without_tlog, sweep, shares, top, split, load_before,
                       os.getloadavg())


def kernel_split(exp: Experiment, choice: ControllerChoice, engine: Engine) -> dict[str, float]:
    """Inside a compiled kernel the profiler sees nothing; time its parts on their own instead."""
    try:
        from rvzcli.engine.compiled import component_split
    except ImportError:
        return {}
    return component_split(exp, choice, engine)


def format_report(report: BenchReport) -> list[str]:
    def verdict(ok: bool) -> str:
        return "met" if ok else "NOT met"

    w, n = report.with_tlog, report.without_tlog
    before, after = report.load_before, report.load_after
    lines = [
        f"engine: {report.engine}; {os.cpu_count()} cores, load average (1, 5, 15 min) before "
        f"{before[0]:.2f} {before[1]:.2f} {before[2]:.2f}, after {after[0]:.2f} {after[1]:.2f} {after[2]:.2f}; "
        f"times are medians of {len(w.wall_s)} runs after a warm-up",
        f"warm-up (first 1-s run in the process, incl. kernel compile or cache load): {report.warm_up_s:.3f} s",
        f"scenario 1 consensus, {w.simulated_s:.2f} s simulated, {w.packets} MAVLink packets",
        f"  with link + tlog:    {w.median_s:.3f} s  = {w.real_time_factor:7.0f}x real time "
        f"(target >= {FULL_RUN_TLOG_TARGET_X:.0f}x: {verdict(w.real_time_factor >= FULL_RUN_TLOG_TARGET_X)}) "
        f"runs: {_fmt_list(w.wall_s)}",
        f"  with link, no tlog:  {n.median_s:.3f} s  = {n.real_time_factor:7.0f}x real time "
        f"(target >= {FULL_RUN_NO_TLOG_TARGET_X:.0f}x: {verdict(n.real_time_factor >= FULL_RUN_NO_TLOG_TARGET_X)}) "
        f"runs: {_fmt_list(n.wall_s)}",
    ]
    if report.sweep is not None:
        s = report.sweep
        projected = SWEEP_TARGET_RUNS / s.runs_per_s
        idle = SWEEP_TARGET_RUNS * s.cpu_per_run_s / s.workers
        lines.append(
            f"sweep: {s.runs} metrics-only runs ({s.simulated_s:.0f} s simulated) on {s.workers} workers in "
            f"{s.wall_s:.2f} s = {s.runs_per_s:.1f} runs/s; {SWEEP_TARGET_RUNS} runs in {projected:.1f} s "
            f"(target < {SWEEP_TARGET_S:.0f} s: {verdict(projected < SWEEP_TARGET_S)})")
        lines.append(
            f"  CPU per run {s.cpu_per_run_s * 1000:.0f} ms: on {s.workers} otherwise idle cores "
            f"{SWEEP_TARGET_RUNS} runs would take {idle:.1f} s (the wall figure above includes other load)")
    if report.shares:
        lines.append("where the time goes (one full run with tlog, cProfile, own time by category):")
        if "compiled kernel" in report.shares:
            lines.append("  (in a compiled run the plain modules' shares are its start-up check: the first two "
                         "link ticks run on the plain loop too and must give the same packets)")
        lines += [f"  {name:<24} {share * 100:5.1f} %" for name, share in report.shares.items() if share >= 0.0005]
    if report.kernel_split:
        lines.append("inside the compiled kernel (its parts timed alone, per full run):")
        lines += [f"  {name:<24} {sec * 1000:7.1f} ms" for name, sec in report.kernel_split.items()]
    if report.top:
        lines.append("profile top entries (tottime s, calls; profiler-inflated):")
        lines += [f"  {tt:7.3f}  {calls:8d}  {name}" for name, tt, calls in report.top]
    return lines


def _fmt_list(values: Sequence[float]) -> str:
    return " ".join(f"{v:.3f}" for v in values)

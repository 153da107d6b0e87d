"""Experiment sweeps: many runs of one experiment with some keys overridden, collected in one table.

A sweep directory holds

    sweep.json   the plan: the base experiment's text and, per run, its overrides, controller, tags
    sweep.csv    one row per finished run: run, controller, tags, the overridden parameters, then
                 every metric of `RunMetrics.rows()` (the names of a run's metrics.csv)
    INCOMPLETE   while some runs have no row yet (interrupted sweeps keep it; resume finishes them)
    runs/        only with keep_tlogs: each run's own directory (run.tlog, metrics.csv, ...)

Rows are appended (and flushed) as runs finish, in whatever order they finish; when the last one is
in, sweep.csv is rewritten sorted by run number, so a finished sweep's table is the same byte for
byte whether it ran serially, on a process pool or on a Dask cluster. Every run's experiment is
built the way a file is read: the raw TOML data with the overrides applied, then the same
validation (`experiment.apply_overrides` + `parse_experiment_data`).
"""

from __future__ import annotations

import itertools
import json
import math
import multiprocessing
import os
import re
import signal
import threading
import tomllib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rvzcli.config.experiment import (
    Experiment,
    apply_overrides,
    load_raw,
    overridden_source,
    override_text,
    parse_experiment_data,
    read_experiment_text,
    require_one_pair,
)
from rvzcli.control.choice import ControllerChoice
from rvzcli.core.csvfiles import append_csv_row, read_csv, read_csv_text, write_csv
from rvzcli.core.errors import RvzError
from rvzcli.engine.metrics import RunMetrics, Termination
from rvzcli.engine.results import LIMIT_METRIC_NAMES, has_limits
from rvzcli.studies.runs import INCOMPLETE, _fmt, claim_directory, execute_run, is_marked, make_inner_directory

if TYPE_CHECKING:
    import pandas as pd

PLAN_FILE = "sweep.json"
TABLE_FILE = "sweep.csv"
RUNS_DIR = "runs"
PLAN_VERSION = 1
MAX_RUNS = 1_000_000  # a larger plan is refused before anything is built (ask for --sample)


class SweepError(RvzError):
    """A sweep that cannot be set up, resumed or run; the message is one line."""


# ------------------------------------------------------------------------------------ --set values


@dataclass(frozen=True, slots=True)
class SetSpec:
    """One `--set KEY=VALUES`: a range `lo:hi[:n]` or an explicit list `a,b,c`."""

    key: str
    text: str
    choices: tuple[Any, ...] | None = None   # an explicit list, or a range with a count
    low: float | None = None                 # a range without a count (sampling only)
    high: float | None = None

    def grid_values(self) -> tuple[Any, ...]:
        if self.choices is None:
            raise SweepError(f"--set {self.key}={self.text}: a grid needs a count, lo:hi:n "
                             "(lo:hi alone is a uniform range for --sample)")
        return self.choices

    def draw(self, rng: np.random.Generator) -> Any:
        if self.choices is not None:
            return self.choices[int(rng.integers(len(self.choices)))]
        assert self.low is not None and self.high is not None
        return float(rng.uniform(self.low, self.high))


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RANGE = re.compile(rf"^\s*({_NUMBER})\s*:\s*({_NUMBER})\s*(?::\s*(\d+)\s*)?$")
_INTEGER = re.compile(r"^\s*[-+]?\d+\s*$")


def parse_set(option: str) -> SetSpec:
    """`consensus.k4=0.1:0.4:7` (7 values from 0.1 to 0.4), `descent.trigger_distance_m=0.2,0.5`,
    `avoidance.clearance=paper,radius`, `uav.position_m=[5,4,5],[5,4,3]`."""
    key, sep, text = option.partition("=")
    key = key.strip()
    if not sep or not key or not text.strip():
        raise SweepError(f"--set {option}: write KEY=VALUES, e.g. consensus.k4=0.1:0.4:7 or "
                         "descent.trigger_distance_m=0.2,0.5")
    match = _RANGE.match(text)
    if match:
        low_text, high_text, count_text = match.groups()
        low, high = float(low_text), float(high_text)
        if count_text is None:
            return SetSpec(key, text, low=low, high=high)
        count = int(count_text)
        if count < 1:
            raise SweepError(f"--set {option}: the count n of lo:hi:n must be at least 1")
        if count > MAX_RUNS:
            raise SweepError(f"--set {option}: {count} values is more than a sweep may run ({MAX_RUNS:,}); "
                             "use fewer, or lo:hi with --sample N")
        values: list[Any] = [float(v) for v in np.linspace(low, high, count)]
        if _INTEGER.match(low_text) and _INTEGER.match(high_text) and all(v.is_integer() for v in values):
            values = [int(v) for v in values]  # integer keys (ids, epochs) stay integers
        return SetSpec(key, text, tuple(values))
    items = _split_top_level(text)
    if any(not item.strip() for item in items):
        raise SweepError(f"--set {option}: an empty value in the list")
    return SetSpec(key, text, tuple(_parse_value(item.strip()) for item in items))


def _split_top_level(text: str) -> list[str]:
    """Split at commas outside brackets and quotes (so `[1,2,3],[4,5,6]` is two values)."""
    items, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return items


def _parse_value(item: str) -> Any:
    """A TOML value (number, boolean, string, array); a bare word is a string (`paper`)."""
    try:
        return tomllib.loads(f"v = {item}")["v"]
    except tomllib.TOMLDecodeError:
        return item


def grid_points(specs: Sequence[SetSpec]) -> list[dict[str, Any]]:
    """Every combination, the first --set varying slowest; more than MAX_RUNS is refused before any
    is built."""
    _check_unique(specs)
    size = math.prod(len(s.grid_values()) for s in specs)
    if size > MAX_RUNS:
        raise SweepError(f"the grid has {size:,} points, more than a sweep may run ({MAX_RUNS:,}); "
                         "draw a random sample of it with --sample N")
    return [dict(zip((s.key for s in specs), combo, strict=True))
            for combo in itertools.product(*(s.grid_values() for s in specs))]


def sample_points(specs: Sequence[SetSpec], count: int, seed: int) -> list[dict[str, Any]]:
    """`count` points drawn independently: uniform on lo:hi, uniform among the values otherwise."""
    _check_unique(specs)
    if not 1 <= count <= MAX_RUNS:
        raise SweepError(f"--sample must be from 1 to {MAX_RUNS:,}, got {count}")
    rng = np.random.default_rng(seed)
    return [{s.key: s.draw(rng) for s in specs} for _ in range(count)]


def _check_unique(specs: Sequence[SetSpec]) -> None:
    keys = [s.key for s in specs]
    for key in keys:
        if keys.count(key) > 1:
            raise SweepError(f"--set {key}: given more than once")


# ------------------------------------------------------------------------------------------- plan


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run of a sweep: the base experiment with `overrides`, under `controller`.

    `tags` are extra descriptive columns (e.g. the poles a trade-off run was designed for)."""

    run: int
    controller: ControllerChoice
    overrides: Mapping[str, Any]
    tags: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class SweepPlan:
    base_text: str
    base_source: str
    runs: tuple[RunSpec, ...]
    keep_tlogs: bool = False
    description: str = ""

    def experiment(self, spec: RunSpec) -> Experiment:
        """The run's experiment, validated exactly as a file would be."""
        source = overridden_source(self.base_source, spec.overrides)
        raw = load_raw(self.base_text, self.base_source)
        return parse_experiment_data(apply_overrides(raw, spec.overrides, source), source)

    @property
    def tag_keys(self) -> list[str]:
        return _union(spec.tags for spec in self.runs)

    @property
    def parameter_keys(self) -> list[str]:
        return _union(spec.overrides for spec in self.runs)

    def header(self, n_obstacles: int, limits: bool = False) -> list[str]:
        return ["run", "controller", *self.tag_keys, *self.parameter_keys, *metric_names(n_obstacles, limits)]

    def row_prefix(self, spec: RunSpec) -> list[str]:
        return [str(spec.run), spec.controller.value,
                *(spec.tags.get(k, "") for k in self.tag_keys),
                *(override_text(spec.overrides[k]) if k in spec.overrides else "" for k in self.parameter_keys)]

    def to_json(self) -> str:
        return json.dumps({
            "version": PLAN_VERSION, "description": self.description, "keep_tlogs": self.keep_tlogs,
            "base_source": self.base_source, "base_text": self.base_text,
            "runs": [{"run": s.run, "controller": s.controller.value, "overrides": dict(s.overrides),
                      "tags": dict(s.tags)} for s in self.runs],
        }, indent=1)

    @staticmethod
    def from_json(text: str, source: str) -> SweepPlan:
        try:
            data = json.loads(text)
            if data.get("version") != PLAN_VERSION:
                raise SweepError(f"{source}: written by another version of rvz (plan version "
                                 f"{data.get('version')!r}, this rvz reads {PLAN_VERSION})")
            runs = tuple(RunSpec(int(r["run"]), ControllerChoice(r["controller"]), r["overrides"], r["tags"])
                         for r in data["runs"])
            return SweepPlan(data["base_text"], data["base_source"], runs, bool(data["keep_tlogs"]),
                             data.get("description", ""))
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise SweepError(f"{source}: not a valid sweep plan ({exc})") from None


def _union(mappings: Iterable[Mapping[str, Any]]) -> list[str]:
    keys: dict[str, None] = {}
    for m in mappings:
        keys.update(dict.fromkeys(m))
    return list(keys)


def metric_names(n_obstacles: int, limits: bool = False) -> list[str]:
    """The names `RunMetrics.rows()` gives a run with this many obstacles (and actuator limits)."""
    clearances = (math.nan,) * n_obstacles
    probe = RunMetrics(Termination.TIME_LIMIT, 0.0, None, None, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                       0.0, clearances, clearances,
                       limits=tuple((name, 0.0, "") for name in LIMIT_METRIC_NAMES) if limits else ())
    return [m.name for m in probe.rows()]


def build_plan(experiment_path: Path, points: Sequence[Mapping[str, Any]],
               controllers: Sequence[ControllerChoice], keep_tlogs: bool = False,
               description: str = "") -> SweepPlan:
    """Every point under every controller; point-major order (run 0..N-1)."""
    return plan_runs(read_experiment_text(experiment_path), str(experiment_path), points, controllers,
                     keep_tlogs, description)


def plan_runs(base_text: str, base_source: str, points: Sequence[Mapping[str, Any]],
              controllers: Sequence[ControllerChoice], keep_tlogs: bool = False,
              description: str = "") -> SweepPlan:
    """`build_plan` for an experiment given as its TOML text, named `base_source` in messages."""
    unique = list(dict.fromkeys(controllers))
    if len(points) * len(unique) > MAX_RUNS:
        raise SweepError(f"{len(points):,} points under {len(unique)} controllers is more than a sweep may run "
                         f"({MAX_RUNS:,}); draw fewer points with --sample N")
    runs = tuple(RunSpec(i, c, dict(p)) for i, (p, c) in enumerate(itertools.product(points, unique)))
    return SweepPlan(base_text, base_source, runs, keep_tlogs, description)


def validate_plan(plan: SweepPlan) -> dict[int, Experiment]:
    """Every run's experiment, or the first invalid one's one-line error; all runs must keep the
    base experiment's obstacle count (the metric columns depend on it)."""
    if not plan.runs:
        raise SweepError("the sweep has no runs")
    experiments = {spec.run: require_one_pair(plan.experiment(spec)) for spec in plan.runs}
    counts = {len(e.obstacles) for e in experiments.values()}
    if len(counts) > 1:
        raise SweepError("the runs of a sweep must all have the same number of obstacles")
    if len({has_limits(e) for e in experiments.values()}) > 1:
        raise SweepError("the runs of a sweep must all have actuator limits or none (their metrics differ)")
    return experiments


# ------------------------------------------------------------------------------------------ table


class SweepTable:
    """sweep.csv: appended row by row as runs finish, sorted once complete. Its cells are text as
    `override_text` and `_fmt` make it (floats as repr); it is written and read with pandas."""

    def __init__(self, path: Path, header: Sequence[str]) -> None:
        self.path, self.header = path, list(header)

    def create(self) -> None:
        import pandas as pd

        write_csv(pd.DataFrame(columns=self.header), self.path)

    def finished_runs(self) -> set[int]:
        """Run numbers that already have a row; a last row cut short by a kill is dropped."""
        if not self.path.is_file():
            raise SweepError(f"{self.path}: missing; the sweep directory is damaged")
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            data = data[: data.rfind(b"\n") + 1]
            with self.path.open("r+b") as f:
                f.truncate(len(data))
        try:
            rows = read_csv_text(self.path)
        except ValueError:  # pandas: no header line, or a row with more cells than the header
            raise SweepError(f"{self.path}: not a table; the sweep directory is damaged") from None
        if list(rows.columns) != self.header:
            raise SweepError(f"{self.path}: its columns are not this sweep's; the sweep directory is damaged")
        done = set()
        for row in rows.itertuples(index=False):  # the last column is a metric, never empty in a whole row
            if not row[0].isdigit() or row[-1] == "":
                raise SweepError(f"{self.path}: a malformed row {list(row[:2])}; the sweep directory is damaged")
            done.add(int(row[0]))
        return done

    def append(self, row: Sequence[object]) -> None:
        append_csv_row(self.path, row)

    def sort(self) -> None:
        rows = read_csv_text(self.path)
        run = rows["run"].astype(int)
        body = rows.assign(_run=run).drop_duplicates("_run", keep="first").sort_values("_run", kind="stable")
        write_csv(body.drop(columns="_run"), self.path)


def read_table(path: Path) -> list[dict[str, str]]:
    """sweep.csv's rows as {column: text as written}."""
    return read_csv_text(path).to_dict("records")


def read_sweep_frame(path: Path) -> pd.DataFrame:
    """sweep.csv with pandas' types: `run` int, metrics float (NaN for nan), words as text; a
    parameter column holds numbers, words, or JSON text for vectors (`[5, 4, 5]`)."""
    return read_csv(path)


# ------------------------------------------------------------------------------------ executing


@dataclass(frozen=True, slots=True)
class RunTask:
    """What a worker needs for one run (picklable)."""

    run: int
    experiment: Experiment
    controller: ControllerChoice
    run_dir: str | None = None  # keep the tlog and CSVs there


@dataclass(frozen=True, slots=True)
class RunOutcome:
    run: int
    metrics: tuple[tuple[str, float | str], ...] = ()
    error: str | None = None


def execute_task(task: RunTask) -> RunOutcome:
    """Run one task; a crash comes back as an error message rather than an exception, so the sweep
    can report it in one line after keeping every finished row."""
    try:
        if task.run_dir is not None:
            result = execute_run(task.experiment, task.controller, make_inner_directory(Path(task.run_dir)))
        else:
            from rvzcli.engine.loop import simulate  # numba: loaded by the process that runs

            result = simulate(task.experiment, task.controller, timeseries=False)
    except Exception as exc:
        return RunOutcome(task.run, error=f"{type(exc).__name__}: {exc}")
    return RunOutcome(task.run, tuple((m.name, m.value) for m in result.metrics.rows()))


Backend = Callable[[Sequence[RunTask]], Iterator[RunOutcome]]


def serial_backend(tasks: Sequence[RunTask]) -> Iterator[RunOutcome]:
    for task in tasks:
        yield execute_task(task)


def _ignore_sigint() -> None:
    # Ctrl-C is the parent's to handle: it stops handing out runs and keeps the finished rows.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def process_backend(jobs: int, notify: Callable[[str], None] | None = None) -> Backend:
    """A pool of `jobs` worker processes, spawned (never a fork of a process that runs threads, such
    as a progress bar's); a script that calls it needs the usual `if __name__ == "__main__":` guard.

    On Ctrl-C no new run starts, the runs in progress finish and their rows are kept (`notify` is
    told how many); a second Ctrl-C abandons them."""

    def run(tasks: Sequence[RunTask]) -> Iterator[RunOutcome]:
        if jobs <= 1 or len(tasks) <= 1:
            yield from serial_backend(tasks)
            return
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(jobs, len(tasks)), mp_context=context, initializer=_ignore_sigint) as pool:
            futures = _submit_ignoring_sigint(pool, tasks)
            remaining = set(futures)
            try:
                for future in as_completed(futures):
                    remaining.discard(future)
                    yield future.result()
            except KeyboardInterrupt:
                for future in remaining:
                    future.cancel()
                running = [f for f in remaining if not f.cancelled()]
                if notify is not None and running:
                    notify(f"interrupted: finishing the {len(running)} runs in progress (Ctrl-C again to "
                           "abandon them)")
                for future in as_completed(running):
                    yield future.result()
                raise
            except BrokenProcessPool as exc:
                raise SweepError(f"a sweep worker process died ({exc}); the finished rows are kept") from None
            finally:  # stopped early: start nothing new (the pool waits for runs already in progress)
                for future in remaining:
                    future.cancel()

    return run


def _submit_ignoring_sigint(pool: ProcessPoolExecutor, tasks: Sequence[RunTask]) -> list[Future[RunOutcome]]:
    """Submit every task; the workers start while SIGINT is ignored, so they are born ignoring it
    (a Ctrl-C during their start-up would otherwise kill them before `_ignore_sigint` runs)."""
    if threading.current_thread() is not threading.main_thread():
        return [pool.submit(execute_task, t) for t in tasks]
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return [pool.submit(execute_task, t) for t in tasks]
    finally:
        signal.signal(signal.SIGINT, previous)


def dask_backend(address: str) -> Backend:
    """The runs as tasks on a Dask distributed scheduler (`tcp://HOST:8786`); every worker needs
    the same rvz installed. The client connects at once and closes after one sweep."""
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_as_completed
    except ImportError:
        raise SweepError("--cluster needs dask.distributed: pip install 'rvz[cluster]'") from None

    try:  # connect now, so an unreachable scheduler is reported before a sweep directory is made
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"--cluster {address}: cannot connect to the Dask scheduler: {exc}") from None

    def run(tasks: Sequence[RunTask]) -> Iterator[RunOutcome]:
        with client:
            futures = client.map(execute_task, list(tasks), pure=False)
            try:
                for future in dask_as_completed(futures):
                    yield future.result()
            finally:
                client.cancel(futures)

    return run


def default_jobs() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def choose_backend(jobs: int | None, cluster: str | None, notify: Callable[[str], None] | None = None) -> Backend:
    """`jobs` worker processes (None: one per core), or the Dask scheduler at `cluster`."""
    if cluster is not None:
        if jobs is not None:
            raise SweepError("--jobs and --cluster exclude each other (the cluster has its own workers)")
        return dask_backend(cluster)
    if jobs is not None and jobs < 1:
        raise SweepError(f"--jobs must be at least 1, got {jobs}")
    return process_backend(jobs if jobs is not None else default_jobs(), notify)


# ---------------------------------------------------------------------------------------- sweeps


@dataclass(frozen=True, slots=True)
class SweepStatus:
    directory: Path
    total: int
    finished: int

    @property
    def complete(self) -> bool:
        return self.finished == self.total

    @property
    def table(self) -> Path:
        return self.directory / TABLE_FILE


class Sweep:
    """A sweep directory: its plan, its table, and the runs still to do."""

    def __init__(self, directory: Path, plan: SweepPlan, experiments: Mapping[int, Experiment]) -> None:
        self.directory, self.plan, self.experiments = directory, plan, experiments
        first = next(iter(experiments.values()))
        n_obstacles, limits = len(first.obstacles), has_limits(first)
        self.table = SweepTable(directory / TABLE_FILE, plan.header(n_obstacles, limits))
        self.n_metrics = len(metric_names(n_obstacles, limits))

    @staticmethod
    def start(plan: SweepPlan, directory: Path, force: bool = False, claimed: bool = False) -> Sweep:
        """A new sweep in `directory`: claimed here (a new or empty directory), or already claimed
        by the caller (`runs.output_directory`, which replaces an old one at the end)."""
        experiments = validate_plan(plan)  # before anything is written
        if not claimed:
            claim_directory(directory, force, "sweep")
        sweep = Sweep(directory, plan, experiments)
        (directory / INCOMPLETE).write_text("incomplete: the sweep started and has not finished\n",
                                            encoding="utf-8")
        (directory / PLAN_FILE).write_text(plan.to_json(), encoding="utf-8")
        sweep.table.create()
        return sweep

    @staticmethod
    def open(directory: Path) -> Sweep:
        plan_path = directory / PLAN_FILE
        if not plan_path.is_file():
            raise SweepError(f"{directory}: not a sweep directory (no {PLAN_FILE})")
        if not is_marked(directory):
            raise SweepError(f"{directory}: not a directory rvz created (no .rvz-run marker); rvz writes "
                             "only into its own directories")
        plan = SweepPlan.from_json(plan_path.read_text(encoding="utf-8"), str(plan_path))
        return Sweep(directory, plan, validate_plan(plan))

    def status(self) -> SweepStatus:
        return SweepStatus(self.directory, len(self.plan.runs), len(self.table.finished_runs()))

    def pending(self) -> list[RunTask]:
        done = self.table.finished_runs()
        runs_dir = self.directory / RUNS_DIR
        return [RunTask(spec.run, self.experiments[spec.run], spec.controller,
                        str(runs_dir / f"{spec.run:04d}-{spec.controller.value}") if self.plan.keep_tlogs else None)
                for spec in self.plan.runs if spec.run not in done]

    def run(self, backend: Backend, on_row: Callable[[int], None] | None = None) -> SweepStatus:
        """Run what is missing; each finished run's row is appended at once. `on_row(run)` is called
        after each row (for progress bars)."""
        specs = {spec.run: spec for spec in self.plan.runs}
        for outcome in backend(self.pending()):
            spec = specs[outcome.run]
            if outcome.error is not None:
                raise SweepError(f"run {spec.run} ({spec.controller.value}, "
                                 f"{self.plan.experiment(spec).source}) failed: {outcome.error}")
            if len(outcome.metrics) != self.n_metrics:
                raise SweepError(f"run {spec.run}: its metrics do not match the table's columns")
            self.table.append([*self.plan.row_prefix(spec), *(_fmt(v) for _, v in outcome.metrics)])
            if on_row is not None:
                on_row(spec.run)
        status = self.status()
        if status.complete:
            self.table.sort()
            (self.directory / INCOMPLETE).unlink(missing_ok=True)
        return status

"""`rvz environments`: success, deadlock and collision rates over generated obstacle fields.

Every field (a preset, a density, a seed: rvzcli.config.fields) is flown by both controllers with
each avoidance method ([avoidance] method: the virtual force, the CBF safety filter, both), on the
base experiment (scenario 1 without its two obstacles) with `[sim] stuck_after_s` set so that a
deadlock ends the run. The runs go through the sweep machinery's process pool
(rvzcli.studies.sweep.process_backend: one worker per core, spawned), metrics only; each finished
run's row is appended to runs.csv at once. Then rates.csv (per controller and method: the share of
runs that landed, got stuck, collided, timed out; the least clearance's quantiles; the median landing
time) and the figures (rvzcli.reporting.environments_figures).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rvzcli.config.experiment import Experiment, load_raw, parse_experiment_data, read_experiment_text
from rvzcli.control.choice import ControllerChoice
from rvzcli.core.csvfiles import append_csv_row, write_rows
from rvzcli.core.world import AvoidanceMethod, FieldPreset
from rvzcli.studies.sweep import Backend, RunTask, process_backend

METHODS = tuple(m.value for m in AvoidanceMethod)
CONTROLLERS = (ControllerChoice.CONSENSUS, ControllerChoice.JOINT)
DEFAULT_FIELDS = (("forest", 0.1), ("forest", 0.2), ("forest", 0.3), ("wall-with-gap", 0.1), ("corridor", 0.3))
RUNS_FILE, RATES_FILE = "runs.csv", "rates.csv"
RUN_COLUMNS = ("run", "field", "preset", "density_per_m2", "seed", "obstacles", "controller", "method",
               "termination", "end_time_s", "landing_time_s", "final_ugv_to_rendezvous_m", "min_clearance_ugv_m",
               "min_clearance_uav_m",
               "min_clearance_m", "ugv_filtered_ticks", "ugv_filter_infeasible_ticks", "uav_filtered_ticks",
               "uav_filter_infeasible_ticks")
TERMINATIONS = ("landed", "stuck", "collision", "time_limit", "diverged")


@dataclass(frozen=True, slots=True)
class FieldCase:
    """One generated field of the study."""

    index: int
    preset: str
    density_per_m2: float
    seed: int


@dataclass(frozen=True, slots=True)
class StudySettings:
    base: Path  # the base experiment file; its [[obstacles]] are dropped
    duration_s: float = 300.0
    stuck_after_s: float = 10.0


def field_cases(seeds: int, first_seed: int = 0,
                layouts: Sequence[tuple[str, float]] = DEFAULT_FIELDS) -> list[FieldCase]:
    """`seeds` fields of every (preset, density) layout, seeds first_seed .. first_seed + seeds - 1."""
    cases = [(p, d, s) for p, d in layouts for s in range(first_seed, first_seed + seeds)]
    return [FieldCase(i, p, d, s) for i, (p, d, s) in enumerate(cases)]


def experiment_for(settings: StudySettings, base_text: str, case: FieldCase, method: str) -> Experiment:
    """The base experiment without its obstacles, with the case's [field] and the avoidance method,
    read as a file is (so a generated field is checked as one written by hand)."""
    raw = load_raw(base_text, str(settings.base))
    raw.pop("obstacles", None)
    raw["field"] = {"preset": FieldPreset(case.preset).value, "seed": case.seed,
                    "density_per_m2": case.density_per_m2}
    raw["avoidance"] = {**raw["avoidance"], "method": method}
    raw["sim"] = {**raw["sim"], "duration_s": settings.duration_s, "stuck_after_s": settings.stuck_after_s}
    source = f"{settings.base} with field {case.preset} density {case.density_per_m2:g} seed {case.seed}, {method}"
    return parse_experiment_data(raw, source)


def plan(settings: StudySettings, cases: Sequence[FieldCase]) -> tuple[list[RunTask], dict[int, dict[str, Any]]]:
    """Every case x controller x method as a sweep task, and each run's descriptive columns."""
    base_text = read_experiment_text(settings.base)
    tasks, tags = [], {}
    for case in cases:
        for method in METHODS:
            exp = experiment_for(settings, base_text, case, method)
            for controller in CONTROLLERS:
                run = len(tasks)
                tasks.append(RunTask(run, exp, controller))
                tags[run] = {"field": case.index, "preset": case.preset, "density_per_m2": case.density_per_m2,
                             "seed": case.seed, "obstacles": len(exp.obstacles), "controller": controller.value,
                             "method": method}
    return tasks, tags


def summarise(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """A run's metrics.csv rows reduced to the study's columns (least clearance over every obstacle)."""
    def least(prefix: str) -> float:
        values = [float(v) for k, v in metrics.items() if k.startswith(prefix)]
        return min(values) if values else math.inf

    ugv, uav = least("min_clearance_ugv_obstacle"), least("min_clearance_uav_obstacle")
    return {"termination": metrics["termination"], "end_time_s": metrics["end_time_s"],
            "landing_time_s": metrics["landing_time_s"],
            "final_ugv_to_rendezvous_m": metrics["final_ugv_to_rendezvous_m"], "min_clearance_ugv_m": ugv,
            "min_clearance_uav_m": uav,
            "min_clearance_m": min(ugv, uav),
            **{k: metrics.get(k, 0) for k in RUN_COLUMNS[-4:]}}


def run_study(out: Path, settings: StudySettings, cases: Sequence[FieldCase], backend: Backend | None = None,
              on_row: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run every task (appending each row to out/runs.csv as it finishes), then write it sorted,
    and rates.csv. Returns the rows."""
    tasks, tags = plan(settings, cases)
    path = out / RUNS_FILE
    write_rows(RUN_COLUMNS, [], path)
    rows = []
    for outcome in (backend or process_backend(1))(tasks):
        if outcome.error is not None:
            raise RuntimeError(f"run {outcome.run} ({tags[outcome.run]}) failed: {outcome.error}")
        row = {"run": outcome.run, **tags[outcome.run], **summarise(dict(outcome.metrics))}
        rows.append(row)
        append_csv_row(path, [row[c] for c in RUN_COLUMNS])
        if on_row is not None:
            on_row(len(rows), len(tasks))
    rows.sort(key=lambda r: r["run"])
    write_rows(RUN_COLUMNS, ([r[c] for c in RUN_COLUMNS] for r in rows), path)
    write_rates(rows, out / RATES_FILE)
    return rows


def groups(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> Iterator[tuple[tuple[Any, ...], list]]:
    """Rows grouped by `keys`, in first-seen order."""
    out: dict[tuple[Any, ...], list] = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    yield from out.items()


def rate_rows(rows: Sequence[Mapping[str, Any]], keys: Sequence[str] = ("controller", "method")) -> list[list[Any]]:
    """Per group: runs, the share [%] of each termination, least-clearance quantiles [m] (over the
    runs: 0 %, 5 %, 50 %), the median landing time of the runs that landed [s]."""
    import numpy as np

    table = []
    for key, members in groups(rows, keys):
        n = len(members)
        shares = [100.0 * sum(r["termination"] == t for r in members) / n for t in TERMINATIONS]
        clear = np.array([float(r["min_clearance_m"]) for r in members])
        landed = [float(r["landing_time_s"]) for r in members if r["termination"] == "landed"]
        infeasible = sum(int(r["ugv_filter_infeasible_ticks"]) + int(r["uav_filter_infeasible_ticks"]) > 0
                         for r in members)
        table.append([*key, n, *(round(s, 2) for s in shares), *np.round(np.quantile(clear, [0.0, 0.05, 0.5]), 4),
                      round(float(np.median(landed)), 2) if landed else math.nan, infeasible])
    return table


def rate_header(keys: Sequence[str] = ("controller", "method")) -> list[str]:
    return [*keys, "runs", *(f"{t}_pct" for t in TERMINATIONS), "min_clearance_min_m", "min_clearance_p5_m",
            "min_clearance_median_m", "landing_time_median_s", "runs_with_infeasible_filter"]


def write_rates(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    write_rows(rate_header(), rate_rows(rows), path)


def read_rows(path: Path) -> list[dict[str, Any]]:
    """runs.csv as rows of typed values (numbers as floats, the rest as text)."""
    import csv

    with path.open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    text = {"preset", "controller", "method", "termination"}
    return [{k: (v if k in text else float(v)) for k, v in r.items()} for r in rows]

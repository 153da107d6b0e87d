"""`rvz robustness`: Monte Carlo over an imperfect world, both controllers, on the sweep machinery.

Any experiment key can be drawn, by its dotted name as `rvz sweep --set` takes it
(`link.uplink_delay_s`, `sensors.position_noise_m`, `wind.velocity_m_s.x`, `ugv.max_speed_m_s`), from
one of these distributions (`--sample KEY=DIST`, or a TOML file of `KEY = "DIST"` lines under
`[sample]`):

    uniform(lo, hi)     lo:hi is the same            normal(mean, sd)
    lognormal(mu, s)    exp of a normal(mu, s)       loguniform(lo, hi)  (0 < lo)
    choice(a, b, ...)   one of the values            a plain value: every run

A scalar drawn for a 3-vector key is broadcast to its three entries (`sensors.position_noise_m =
uniform(0, 0.05)`: the same sigma on x, y, z); draw one entry with `.x`/`.y`/`.z`. A draw for a key
that must be >= 0 (or > 0) is clipped there (a normal noise sigma cannot be negative): `clip_note`
says which. Every run gets its own `[sim] seed` (the study's seed, then the run's point), so the noise
and the gusts differ between points and are the same for the two controllers of a point (paired runs).

The study is a sweep (rvzcli.studies.sweep): its directory holds sweep.json, sweep.csv (one row per
run, resumable with --resume, parallel or on Dask), then robustness.csv (per controller: success rate,
percentiles of landing time, landing error and least clearance) and robustness.png.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rvzcli.config.experiment import read_experiment_text
from rvzcli.config.schema import NON_NEGATIVE, POSITIVE, Vector
from rvzcli.config.schema import section as schema_section
from rvzcli.control.choice import ControllerChoice
from rvzcli.core.csvfiles import write_csv
from rvzcli.studies.sweep import SweepError, SweepPlan, parse_set, plan_runs

CONTROLLERS = (ControllerChoice.JOINT, ControllerChoice.CONSENSUS)
PERCENTILES = (5, 50, 95)
SUMMARY_FILE, FIGURE_FILE = "robustness.csv", "robustness.png"
MAX_SEED = 2**62
_CALL = re.compile(r"^\s*(uniform|normal|lognormal|loguniform|choice)\s*\((.*)\)\s*$")


@dataclass(frozen=True, slots=True)
class Distribution:
    """One `--sample KEY=DIST`."""

    key: str
    kind: str  # uniform, normal, lognormal, loguniform, choice, constant
    args: tuple[Any, ...]
    text: str

    def draw(self, rng: np.random.Generator) -> Any:
        a = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.kind == "lognormal":
            return float(rng.lognormal(a[0], a[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if self.kind == "choice":
            return a[int(rng.integers(len(a)))]
        return a[0]


def parse_distribution(option: str) -> Distribution:
    """`KEY=uniform(0, 0.2)` and the other forms of the module's docstring."""
    key, sep, text = option.partition("=")
    key, text = key.strip(), text.strip()
    if not sep or not key or not text:
        raise SweepError(f"--sample {option}: write KEY=DIST, e.g. sensors.position_noise_m=uniform(0,0.05)")
    match = _CALL.match(text)
    if match is None:
        spec = parse_set(f"{key}={text}")  # lo:hi (uniform) or a value / list of values (choice)
        if spec.choices is None:
            return Distribution(key, "uniform", (spec.low, spec.high), text)
        return Distribution(key, "choice" if len(spec.choices) > 1 else "constant", spec.choices, text)
    kind, inner = match.groups()
    values = parse_set(f"{key}={inner}").choices if inner.strip() else ()
    numbers = [v for v in values or () if isinstance(v, int | float) and not isinstance(v, bool)]
    if kind == "choice":
        if not values:
            raise SweepError(f"--sample {option}: choice() needs at least one value")
        return Distribution(key, kind, tuple(values), text)
    if len(numbers) != 2 or len(values or ()) != 2:
        raise SweepError(f"--sample {option}: {kind}() takes two numbers")
    lo, hi = (float(v) for v in numbers)
    if kind in ("uniform", "loguniform") and not lo <= hi:
        raise SweepError(f"--sample {option}: {kind}(lo, hi) needs lo <= hi")
    if kind == "loguniform" and lo <= 0:
        raise SweepError(f"--sample {option}: loguniform(lo, hi) needs 0 < lo")
    if kind in ("normal", "lognormal") and hi < 0:
        raise SweepError(f"--sample {option}: the spread of {kind}() must be >= 0")
    return Distribution(key, kind, (lo, hi), text)


def read_distributions(path: Path) -> list[Distribution]:
    """The `[sample]` table of a TOML file: `"KEY" = "DIST"` per line."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SweepError(f"{path}: cannot read the distributions: {exc}") from None
    table = data.get("sample")
    if not isinstance(table, Mapping) or not table:
        raise SweepError(f'{path}: needs a [sample] table of "KEY" = "DIST" lines')
    return [parse_distribution(f"{k}={v}") for k, v in table.items()]


def _declared(key: str) -> tuple[Any, bool] | None:
    """(the schema's key, whether `key` names the whole vector) for a dotted key, if it names one."""
    parts = key.split(".")
    try:
        declared = schema_section(parts[0])
    except KeyError:
        return None
    names = [p for p in parts[1:] if not p.isdigit()]
    found = declared.key(names[0]) if names else None
    return (found, len(names) == 1) if found is not None else None


def shaped(key: str, value: Any) -> tuple[Any, bool]:
    """A drawn value as the key takes it: broadcast to a vector, clipped at 0 for a key that must be
    >= 0 (or to the smallest positive double for > 0). Returns (value, clipped)."""
    found = _declared(key)
    if found is None or not isinstance(value, int | float) or isinstance(value, bool):
        return value, False
    declared, whole = found
    clipped = False
    if declared.check in (NON_NEGATIVE, POSITIVE) and value <= 0 and not (declared.check is NON_NEGATIVE
                                                                          and value == 0):
        value, clipped = (0.0 if declared.check is NON_NEGATIVE else 5e-324), True
    if whole and isinstance(declared.kind, Vector):
        return [float(value)] * declared.kind.length, clipped
    return value, clipped


def sample_points(distributions: Sequence[Distribution], runs: int, seed: int) -> tuple[list[dict[str, Any]], int]:
    """`runs` points (each with its own [sim] seed) and how many draws were clipped."""
    keys = [d.key for d in distributions]
    for key in keys:
        if keys.count(key) > 1:
            raise SweepError(f"--sample {key}: given more than once")
    if "sim.seed" in keys:
        raise SweepError("--sample sim.seed: every run draws its own seed from --seed")
    if not 1 <= runs <= 100_000:
        raise SweepError(f"--runs must be from 1 to 100,000, got {runs}")
    if not 0 <= seed < MAX_SEED:
        raise SweepError(f"--seed must be from 0 to 2^62 - 1, got {seed}")
    rng = np.random.default_rng(seed)
    points, clipped = [], 0
    for _ in range(runs):
        point: dict[str, Any] = {}
        for d in distributions:
            point[d.key], cut = shaped(d.key, d.draw(rng))
            clipped += cut
        point["sim.seed"] = int(rng.integers(MAX_SEED))
        points.append(point)
    return points, clipped


def robustness_plan(experiment_path: Path, distributions: Sequence[Distribution], runs: int, seed: int,
                    description: str) -> tuple[SweepPlan, int]:
    if not distributions:
        raise SweepError("give at least one --sample KEY=DIST (or --distributions FILE)")
    points, clipped = sample_points(distributions, runs, seed)
    text = read_experiment_text(experiment_path)
    return plan_runs(text, str(experiment_path), points, CONTROLLERS, description=description), clipped


# ------------------------------------------------------------------------------------- analysis


@dataclass(frozen=True, slots=True)
class ControllerRobustness:
    controller: str
    runs: int
    landed: int
    landing_time_s: tuple[float, ...]  # at PERCENTILES, over the landed runs (NaN: none landed)
    landing_error_m: tuple[float, ...]  # |p_a - p_r| horizontally at the end, landed runs
    least_clearance_m: tuple[float, ...]  # over all runs: each run's least clearance of either vehicle
    terminations: dict[str, int]

    @property
    def success_rate(self) -> float:
        return self.landed / self.runs if self.runs else math.nan


def _percentiles(values: Sequence[float]) -> tuple[float, ...]:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return (math.nan,) * len(PERCENTILES)
    return tuple(float(v) for v in np.percentile(finite, PERCENTILES))


def least_clearance(row: Mapping[str, Any]) -> float:
    """The least of a row's min_clearance_* columns (both vehicles, every obstacle)."""
    values = [float(v) for k, v in row.items() if k.startswith("min_clearance_") and v not in ("", None)]
    return min(values) if values else math.nan


def analyse(rows: Sequence[Mapping[str, Any]]) -> list[ControllerRobustness]:
    """Per controller (in CONTROLLERS order), from sweep.csv's rows."""
    out = []
    for controller in CONTROLLERS:
        mine = [r for r in rows if r["controller"] == controller.value]
        landed = [r for r in mine if r["termination"] == "landed"]
        terminations: dict[str, int] = {}
        for r in mine:
            terminations[str(r["termination"])] = terminations.get(str(r["termination"]), 0) + 1
        out.append(ControllerRobustness(
            controller.value, len(mine), len(landed),
            _percentiles([float(r["landing_time_s"]) for r in landed]),
            _percentiles([float(r["final_uav_to_rendezvous_m"]) for r in landed]),
            _percentiles([least_clearance(r) for r in mine]), terminations))
    return out


def write_summary(analysis: Sequence[ControllerRobustness], path: Path) -> None:
    """robustness.csv: one row per controller."""
    import pandas as pd

    columns: dict[str, list[Any]] = {"controller": [], "runs": [], "landed": [], "success_rate": []}
    for name in ("landing_time_s", "landing_error_m", "least_clearance_m"):
        for p in PERCENTILES:
            columns[f"{name}_p{p}"] = []
    columns["terminations"] = []
    for a in analysis:
        columns["controller"].append(a.controller)
        columns["runs"].append(a.runs)
        columns["landed"].append(a.landed)
        columns["success_rate"].append(a.success_rate)
        for name in ("landing_time_s", "landing_error_m", "least_clearance_m"):
            for p, v in zip(PERCENTILES, getattr(a, name), strict=True):
                columns[f"{name}_p{p}"].append(v)
        columns["terminations"].append("; ".join(f"{k}: {v}" for k, v in sorted(a.terminations.items())))
    write_csv(pd.DataFrame(columns), path)


def _number(value: Any) -> float:
    """A parameter cell as a number: a vector's first entry (a broadcast vector is one number)."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    text = str(value).strip()
    if text.startswith("["):
        text = text.strip("[]").split(",")[0]
    try:
        return float(text)
    except ValueError:
        return math.nan


def _parameter_panel(ax: Any, key: str, by_controller: Mapping[str, list[Mapping[str, Any]]],
                     times: Sequence[float]) -> None:
    """Landing time against one drawn key (crosses along the top: did not land); when none landed,
    the final separation instead (how far from landing each run stayed)."""
    from rvzcli.studies.tradeoff import COLOURS

    top = max(times) * 1.05 if times else 1.0
    for name, mine in by_controller.items():
        ok = [r for r in mine if r["termination"] == "landed"]
        bad = [r for r in mine if r["termination"] != "landed"]
        colour, label = COLOURS.get(name, "grey"), f"{name}: landed {len(ok)}/{len(mine)}"
        if not times:
            ax.scatter([_number(r[key]) for r in bad], [float(r["final_separation_m"]) for r in bad], marker="x",
                       s=18, color=colour, alpha=0.7, label=label)
            continue
        ax.scatter([_number(r[key]) for r in ok], [float(r["landing_time_s"]) for r in ok], s=10, alpha=0.6,
                   color=colour, linewidths=0, label=label)
        ax.scatter([_number(r[key]) for r in bad], [top] * len(bad), marker="x", s=18, color=colour, alpha=0.7)
    ax.set_xlabel(key)
    if times:
        ax.set_ylabel("landing time [s]; x: did not land")
    else:
        ax.set_yscale("log")
        ax.set_ylabel("final UAV-UGV separation [m] (none landed)")
    ax.legend(fontsize=7, loc="best")


def _distributions(axes: Sequence[Any], by_controller: Mapping[str, list[Mapping[str, Any]]]) -> None:
    """Each controller's fraction of runs landed by time t, and the final separations of all runs."""
    from rvzcli.studies.tradeoff import COLOURS

    landed_any = False
    for name, mine in by_controller.items():
        landed = sorted(float(r["landing_time_s"]) for r in mine if r["termination"] == "landed")
        if landed:
            landed_any = True
            axes[0].step(landed, np.arange(1, len(landed) + 1) / len(mine), where="post", color=COLOURS.get(name),
                         label=f"{name} ({len(landed)}/{len(mine)} landed)")
        gaps = sorted(max(float(r["final_separation_m"]), 1e-6) for r in mine
                      if math.isfinite(float(r["final_separation_m"])))
        if gaps:
            axes[1].step(gaps, np.arange(1, len(gaps) + 1) / len(mine), where="post", color=COLOURS.get(name),
                         label=name)
    axes[0].set(xlabel="landing time [s]", ylabel="fraction of runs landed by then", ylim=(0, 1.02))
    if landed_any:
        axes[0].legend(fontsize=8)
    axes[1].axvline(0.01, color="grey", linestyle=":", linewidth=1)
    axes[1].set_xscale("log")
    axes[1].set(xlabel="final horizontal UAV-UGV separation [m] (dotted: 1 cm)", ylabel="fraction of runs",
                ylim=(0, 1.02))
    axes[1].legend(fontsize=8)


def plot(rows: Sequence[Mapping[str, Any]], parameters: Sequence[str], path: Path, title: str) -> None:
    """One panel per drawn parameter (those with more than one value), both controllers; then each
    controller's landing-time distribution and the distribution of the final UAV-UGV separation over
    all runs (how far from landing the failures stayed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [p for p in parameters if p != "sim.seed" and len({str(r[p]) for r in rows}) > 1]
    n = len(shown) + 2
    cols = min(3, n)
    fig, axes = plt.subplots(math.ceil(n / cols), cols, figsize=(4.6 * cols, 3.6 * math.ceil(n / cols)), dpi=110,
                             squeeze=False)
    times = [float(r["landing_time_s"]) for r in rows if r["termination"] == "landed"]
    by_controller = {c.value: [r for r in rows if r["controller"] == c.value] for c in CONTROLLERS}
    for ax, key in zip(axes.flat, shown, strict=False):
        _parameter_panel(ax, key, by_controller, times)
    _distributions(list(axes.flat)[len(shown):len(shown) + 2], by_controller)
    for extra in list(axes.flat)[n:]:
        extra.set_visible(False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    part = path.with_name(path.name + ".part.png")
    fig.savefig(part)
    plt.close(fig)
    part.replace(path)

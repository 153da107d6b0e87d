"""Rich tables and CSV for runs and for the comparison with the paper's Tables I and II."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rich import box
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from rvzcli.analysis.linear import consensus_loop, initial_axes, joint_loop, linear_efforts
from rvzcli.config.experiment import Experiment
from rvzcli.control.gains import lqr_gain
from rvzcli.core.csvfiles import write_csv
from rvzcli.engine.metrics import Termination
from rvzcli.engine.results import RunResult
from rvzcli.studies.paper import CALIBRATED, PAPER_RESULTS, TABLE_NAMES

if TYPE_CHECKING:
    import pandas as pd


def _num(value: float | None, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}"


def run_summary(result: RunResult, run_dir: Path | None) -> Table:
    m = result.metrics
    title = escape(f"{result.experiment.name} - {result.controller} controller")
    table = Table(title=title, show_header=True, header_style="bold")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    style = "green" if m.termination is Termination.LANDED else "red"
    table.add_row("outcome", Text(m.termination.value, style=style), "")
    if m.detail:
        table.add_row("why", escape(m.detail), "")
    if m.collision:
        table.add_row("collision", m.collision, "")
    if m.pairs:  # several pairs: the run's landing time (the last UAV's), then a line per pair
        table.add_row("landing time (last UAV)", _num(m.landing_time_s, 2), "s")
        for i, pair in enumerate(m.pairs):
            table.add_row(f"pair {i + 1}: landing / effort UGV, UAV / least clearance UAV, UGV",
                          f"{_num(pair.landing_time_s, 2)} / {_num(pair.effort_ugv_total, 4)}, "
                          f"{_num(pair.effort_uav_total, 4)} / {pair.min_clearance_uav_m[0]:.3f}, "
                          f"{pair.min_clearance_ugv_m[0]:.3f}", "")
        for ugv in m.ugvs:  # a UGV that no UAV lands on
            table.add_row(f"UGV {ugv.system_id} (no UAV): effort / distance / to its place",
                          f"{_num(ugv.effort_total, 4)} / {_num(ugv.distance_m, 3)} / {_num(ugv.final_to_place_m, 3)}",
                          "")
        table.add_row("MAVLink packets (setpoints obeyed / refused)",
                      f"{result.packets} ({result.setpoints_accepted} / {result.setpoints_rejected})", "")
        table.caption = escape(f"written to {run_dir}") if run_dir is not None else None
        return table
    rows: list[tuple[str, float | None, str, int]] = [
        ("landing time", m.landing_time_s, "s", 2),
        ("descent started", m.descent_start_s, "s", 2),
        ("effort UGV, applied u + u_oa (eq. 24)", m.effort_ugv_total, "m^2/s", 4),
        ("effort UGV, controller term u", m.effort_ugv_controller, "m^2/s", 4),
        ("effort UAV, applied u + u_oa (eq. 24)", m.effort_uav_total, "m^2/s^3", 4),
        ("effort UAV, controller term u", m.effort_uav_controller, "m^2/s^3", 4),
        ("distance travelled UGV", m.distance_ugv_m, "m", 3),
        ("distance travelled UAV (3-D)", m.distance_uav_m, "m", 3),
        ("UAV to p_r at the end (horizontal)", m.final_uav_to_rendezvous_m, "m", 4),
        ("UAV-UGV at the end (horizontal)", m.final_separation_m, "m", 4),
    ]
    for name, value, unit, digits in rows:
        table.add_row(name, _num(value, digits), unit)
    for i, (ca, cg) in enumerate(zip(m.min_clearance_uav_m, m.min_clearance_ugv_m, strict=True)):
        table.add_row(f"least clearance to obstacle {i + 1} (UAV / UGV)",
                      f"{ca:.3f} / {cg:.3f}", "m")
    table.add_row("MAVLink packets (setpoints obeyed / refused)",
                  f"{result.packets} ({result.setpoints_accepted} / {result.setpoints_rejected})", "")
    if result.link is not None:
        li = result.link
        for d, name in enumerate(("downlink", "uplink")):
            table.add_row(f"{name}: sent / delivered / lost / reordered",
                          f"{li.sent[d]} / {li.delivered[d]} / {li.lost[d]} / {li.reordered[d]}", "")
        table.add_row("setpoint age UGV, UAV: mean / max",
                      f"{li.setpoint_age_mean_s[-1]:.3f} / {li.setpoint_age_max_s[-1]:.3f}, "
                      f"{li.setpoint_age_mean_s[0]:.3f} / {li.setpoint_age_max_s[0]:.3f}", "s")
        table.add_row("lost-link holds UGV, UAV", f"{result.vehicles[-1].holds}, {result.vehicles[0].holds}", "")
    if run_dir is not None:
        table.caption = escape(f"written to {run_dir}")
    return table


# --------------------------------------------------------------------------------------- compare


@dataclass(frozen=True, slots=True)
class ComparisonRow:
    scenario: int
    metric: str
    controller: str
    rvz: float
    paper: float | None

    @property
    def rel_diff(self) -> float | None:
        if self.paper is None or math.isnan(self.rvz):
            return None
        return (self.rvz - self.paper) / self.paper


# metric key -> (label in the table, which paper column it is compared with)
COMPARED_METRICS: tuple[tuple[str, str, str | None], ...] = (
    ("landing_time_s", "Landing time [s]", "landing_time_s"),
    ("effort_ugv_total", "UGV effort u+oa", "effort_ugv"),
    ("effort_ugv_controller", "  UGV, u only", "effort_ugv"),
    ("effort_uav_total", "UAV effort u+oa", "effort_uav"),
    ("effort_uav_controller", "  UAV, u only", "effort_uav"),
    ("distance_ugv_m", "UGV distance [m]", None),
    ("distance_uav_m", "UAV distance [m]", None),
    ("final_uav_to_rendezvous_m", "UAV to p_r [m]", None),
)


def comparison_rows(results: Mapping[tuple[int, str], RunResult]) -> list[ComparisonRow]:
    rows = []
    for (scenario, controller), result in sorted(results.items()):
        m = result.metrics
        paper = PAPER_RESULTS.get((scenario, controller))
        for key, _label, paper_key in COMPARED_METRICS:
            value = getattr(m, key)
            rvz = math.nan if value is None else float(value)
            reference = getattr(paper, paper_key) if paper is not None and paper_key else None
            rows.append(ComparisonRow(scenario, key, controller, rvz, reference))
    return rows


COMPARISON_COLUMNS = ("scenario", "metric", "controller", "rvz", "paper", "rel_diff")


def comparison_frame(rows: Sequence[ComparisonRow]) -> pd.DataFrame:
    """The comparison as compare.csv holds it: one row per (scenario, metric, controller); `rvz` and
    `paper` in the metric's unit, `rel_diff` = (rvz - paper) / paper; NaN where the paper gives no
    value (and `rvz` NaN where the run did not produce one, e.g. no landing)."""
    import pandas as pd

    nan = math.nan
    return pd.DataFrame({
        "scenario": pd.Series([r.scenario for r in rows], dtype="int64"),
        "metric": pd.Series([r.metric for r in rows], dtype=str),
        "controller": pd.Series([r.controller for r in rows], dtype=str),
        "rvz": pd.Series([r.rvz for r in rows], dtype="float64"),
        "paper": pd.Series([nan if r.paper is None else r.paper for r in rows], dtype="float64"),
        "rel_diff": pd.Series([nan if r.rel_diff is None else r.rel_diff for r in rows], dtype="float64"),
    }, columns=list(COMPARISON_COLUMNS))


def write_comparison_csv(rows: Sequence[ComparisonRow], path: Path) -> None:
    """compare.csv: `comparison_frame`, with an empty cell where the paper gives no value."""
    write_csv(comparison_frame(rows), path, blank_missing=("paper", "rel_diff"))


def comparison_table(rows: Sequence[ComparisonRow], scenario: int) -> Table:
    table = Table(title=TABLE_NAMES.get(scenario, f"Scenario {scenario}"), header_style="bold",
                  box=box.SIMPLE_HEAD)
    table.add_column("Metric", no_wrap=True)
    controllers = ("joint", "consensus")
    for c in controllers:
        label = "Joint" if c == "joint" else "Consensus"
        table.add_column(f"{label}\npaper", justify="right", no_wrap=True)
        table.add_column("\nrvz", justify="right", no_wrap=True)
        table.add_column("\ndiff", justify="right", no_wrap=True)
    by_key = {(r.metric, r.controller): r for r in rows if r.scenario == scenario}
    for key, label, _ in COMPARED_METRICS:
        cells: list[str | Text] = [label]
        for c in controllers:
            r = by_key.get((key, c))
            if r is None:
                cells += ["", "", ""]
                continue
            digits = 2 if key == "landing_time_s" else (3 if key.endswith("_m") else 4)
            cells.append(_num(r.paper, digits) if r.paper is not None else "")
            fitted = (scenario, c, key) in CALIBRATED
            cells.append(Text(_num(r.rvz, digits) + ("*" if fitted else ""),
                              style="cyan" if fitted else ""))
            cells.append(_diff(r.rel_diff))
        table.add_row(*cells)
    return table


def _diff(rel: float | None) -> Text:
    if rel is None:
        return Text("")
    style = "green" if abs(rel) <= 0.05 else ("yellow" if abs(rel) <= 0.15 else "red")
    return Text(f"{rel:+.1%}", style=style)


def comparison_notes(experiments: Mapping[int, Experiment],
                     results: Mapping[tuple[int, str], RunResult]) -> list[str]:
    """What the reader needs to interpret the tables, with numbers computed now, not pasted."""
    notes = [
        "*: an open parameter was calibrated on this paper number (scripts/calibrate.py); "
        "every other rvz number is a prediction.",
        "Effort (eq. 24) is integrated until landing; 'u+oa' is the applied command u + u_oa that eq. "
        "(15)/(18) call the total control input, 'u only' leaves the virtual force out.",
    ]
    first = min(experiments)
    exp = experiments[first]
    axes = initial_axes(exp.uav.position_m[:2], exp.ugv.position_m,  # type: ignore[arg-type]
                        exp.rendezvous.point_m[:2])  # type: ignore[arg-type]
    c = exp.consensus
    ugv_lin, uav_lin = linear_efforts(consensus_loop(c.k1, c.k2, c.k3, c.k4), axes)
    _joint_ugv_lin, joint_uav_lin = linear_efforts(
        joint_loop(lqr_gain(exp.joint.lqr_q, exp.joint.lqr_r), exp.joint.k_r), axes)
    paper_c = PAPER_RESULTS[(1, "consensus")]
    paper_j = PAPER_RESULTS[(1, "joint")]
    notes.append(
        f"UAV effort: with the paper's gains and initial conditions, eq. (24) on u_a of eq. (17) is "
        f"{uav_lin:.4f} in the obstacle-free closed-loop linear model (eq. 22, exact integral), and "
        f"the UGV's is {ugv_lin:.4f}. The paper's consensus UGV effort ({paper_c.effort_ugv}) agrees "
        f"with that model; its UAV effort ({paper_c.effort_uav}) is {paper_c.effort_uav / uav_lin:.1f}x "
        f"it. For the joint controller (rvz's K_jc) the linear model gives UAV {joint_uav_lin:.4f}, "
        f"{paper_j.effort_uav / joint_uav_lin:.1f}x below the paper's {paper_j.effort_uav}. Obstacle "
        "avoidance and the altitude channel change the UAV effort by about 1 %, so they do not "
        "explain the gap; rvz does not scale its numbers to close it (README, 'Where rvz differs').")
    for (scenario, controller), result in sorted(results.items()):
        m = result.metrics
        if m.termination is not Termination.LANDED:
            notes.append(f"Scenario {scenario} {controller}: {m.termination.value}.")
    return notes

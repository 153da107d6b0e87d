"""The trade-off between convergence time and control effort (the paper's future work, Sec. V).

Two design families, each run as one sweep (rvzcli/sweep.py) on the same experiment:
- consensus: pole placements on eq. (23) with K4 fixed at the file's value. The design poles are a
  pair (natural frequency w, damping zeta) and a real pole, drawn at random (seeded) around the
  file's own poles: w = a w0 and the real pole b p0 with a, b log-uniform, zeta uniform; a draw the
  structure cannot realise (a gain <= 0, `place_consensus_poles`) is redrawn.
- joint: LQR weights on a grid, R = diag(rho r1, rho w r2) around the file's R, Q as in the file.
  Only Q/R ratios shape an LQR gain, so this spans the overall aggressiveness (rho) and how the
  work is split between the vehicles (w).
The file's own gains are run too ("base" points: for the paper's scenario files these are the
paper's consensus gains and rvz's calibrated K_jc). Landing time is `landing_time_s`; effort is
eq. (24) summed over both vehicles (`effort_ugv_total + effort_uav_total`, the applied commands
u + u_oa; or the controller terms alone). The UGV's effort is in m^2/s and the UAV's in m^2/s^3: the
sum is the paper's two table numbers added, a scalar to rank designs by, not a physical energy.
Runs that do not land (time limit, collision, divergence) are kept in the table and left off the
front.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rvzcli.analysis.linear import joint_loop
from rvzcli.analysis.poles import (
    PolePlacementError,
    consensus_poles,
    place_consensus_poles,
    poles_text,
    sorted_poles,
)
from rvzcli.config.experiment import Experiment
from rvzcli.control.choice import ControllerChoice
from rvzcli.control.gains import ConsensusGains, lqr_gain
from rvzcli.core.csvfiles import write_csv
from rvzcli.core.errors import RvzError
from rvzcli.studies.sweep import RunSpec, SweepPlan
from rvzcli.studies.tradeoff_options import ConsensusFamily, EffortKind, JointFamily

TRADEOFF_TABLE = "tradeoff.csv"
TRADEOFF_FIGURE = "tradeoff.png"


def output_names(effort: EffortKind) -> tuple[str, str]:
    """(figure, table) file names: tradeoff.png/.csv for the total effort, tradeoff-controller.* else."""
    if effort is EffortKind.TOTAL:
        return TRADEOFF_FIGURE, TRADEOFF_TABLE
    return f"tradeoff-{effort.value}.png", f"tradeoff-{effort.value}.csv"


def _pair_and_real(poles: Sequence[complex]) -> tuple[float, float, float]:
    """(natural frequency, damping, real pole) of a cubic's poles: the pair is the complex pair, or
    the two fastest real poles."""
    ordered = sorted(poles, key=lambda p: (abs(p.imag) == 0, p.real))  # complex first, then fastest
    p1, p2, p3 = ordered
    omega = math.sqrt(abs(p1 * p2))
    return omega, float(-(p1 + p2).real / (2 * omega)), p3.real


def pair_poles(omega: float, zeta: float, real: float) -> tuple[complex, complex, complex]:
    if zeta >= 1.0:
        root = omega * math.sqrt(zeta * zeta - 1.0)
        return (complex(-zeta * omega + root), complex(-zeta * omega - root), complex(real))
    imag = omega * math.sqrt(1.0 - zeta * zeta)
    return (complex(-zeta * omega, imag), complex(-zeta * omega, -imag), complex(real))


def consensus_designs(exp: Experiment, family: ConsensusFamily) -> list[tuple[tuple[complex, ...], ConsensusGains]]:
    """`family.count` realisable pole placements with the file's K4, drawn around its poles."""
    c = exp.consensus
    omega0, _zeta0, real0 = _pair_and_real(consensus_poles(ConsensusGains(c.k1, c.k2, c.k3, c.k4)))
    rng = np.random.default_rng(family.seed)
    designs: list[tuple[tuple[complex, ...], ConsensusGains]] = []
    attempts = 0
    while len(designs) < family.count:
        attempts += 1
        if attempts > 100 * family.count:
            raise RvzError(f"fewer than {family.count} of {attempts - 1} pole draws are realisable with "
                           f"K4 = {c.k4:g}; narrow the ranges")
        a = math.exp(rng.uniform(*np.log(family.pair_speed)))
        zeta = rng.uniform(*family.pair_damping)
        b = math.exp(rng.uniform(*np.log(family.real_speed)))
        poles = pair_poles(a * omega0, zeta, b * real0)
        try:
            gains = place_consensus_poles(poles, c.k4)
        except PolePlacementError:
            continue
        designs.append((sorted_poles(poles), gains))
    return designs


def joint_designs(exp: Experiment, family: JointFamily) -> list[tuple[float, float, tuple[float, float]]]:
    """(rho, split, R diagonal) over the grid."""
    r1, r2 = exp.joint.lqr_r
    return [(float(rho), float(w), (float(rho * r1), float(rho * w * r2)))
            for rho in np.geomspace(*family.rho_range, family.rho_points)
            for w in np.geomspace(*family.split_range, family.split_points)]


def _joint_poles(exp: Experiment, r: tuple[float, float]) -> tuple[complex, ...]:
    return sorted_poles(joint_loop(lqr_gain(exp.joint.lqr_q, r), exp.joint.k_r).poles)


PAPER_CONSENSUS_GAINS = ConsensusGains(0.03, 0.034, 0.04, 0.2)  # paper, Sec. IV


def _consensus_gains_text(g: ConsensusGains) -> str:
    return f"K1={g.k1:.4g} K2={g.k2:.4g} K3={g.k3:.4g}"


def _r_text(r: Sequence[float]) -> str:
    return f"R=diag({r[0]:.4g}, {r[1]:.4g})"


def tradeoff_runs(exp: Experiment, consensus: ConsensusFamily, joint: JointFamily,
                  duration_s: float | None = None) -> list[RunSpec]:
    """Every run of the trade-off, base points first; `duration_s` overrides [sim] duration_s."""
    extra = {} if duration_s is None else {"sim.duration_s": duration_s}
    c = exp.consensus
    runs: list[RunSpec] = []

    def add(controller: ControllerChoice, overrides: Mapping[str, object], tags: Mapping[str, str]) -> None:
        runs.append(RunSpec(len(runs), controller, {**overrides, **extra}, dict(tags)))

    base_gains = ConsensusGains(c.k1, c.k2, c.k3, c.k4)
    add(ControllerChoice.CONSENSUS, {}, {
        "family": "consensus-poles", "base": "yes", "poles": poles_text(consensus_poles(base_gains)),
        "design": "paper's gains" if base_gains == PAPER_CONSENSUS_GAINS else "file's gains",
        "gains": _consensus_gains_text(base_gains)})
    add(ControllerChoice.JOINT, {}, {
        "family": "joint-lqr", "base": "yes", "poles": poles_text(_joint_poles(exp, exp.joint.lqr_r)),
        "design": "file's Q, R", "gains": _r_text(exp.joint.lqr_r)})
    for poles, gains in consensus_designs(exp, consensus):
        add(ControllerChoice.CONSENSUS,
            {"consensus.k1": gains.k1, "consensus.k2": gains.k2, "consensus.k3": gains.k3},
            {"family": "consensus-poles", "base": "", "poles": poles_text(poles), "design": "pole placement",
             "gains": _consensus_gains_text(gains)})
    for rho, w, r in joint_designs(exp, joint):
        add(ControllerChoice.JOINT, {"joint.lqr_r": list(r)},
            {"family": "joint-lqr", "base": "", "poles": poles_text(_joint_poles(exp, r)),
             "design": f"R x{rho:.3g}, UAV x{w:.3g}", "gains": _r_text(r)})
    return runs


def tradeoff_plan(exp: Experiment, experiment_text: str, source: str, consensus: ConsensusFamily,
                  joint: JointFamily, duration_s: float | None = None, description: str = "") -> SweepPlan:
    return SweepPlan(experiment_text, source, tuple(tradeoff_runs(exp, consensus, joint, duration_s)),
                     False, description)


# -------------------------------------------------------------------------------------- analysis


@dataclass(frozen=True, slots=True)
class TradeoffPoint:
    run: int
    controller: str
    base: bool
    design: str
    poles: str
    gains: str
    termination: str
    landing_time_s: float
    effort: float

    @property
    def landed(self) -> bool:
        return self.termination == "landed" and math.isfinite(self.landing_time_s)


def points_from_rows(rows: Sequence[Mapping[str, str]], effort: EffortKind) -> list[TradeoffPoint]:
    """Rows of a trade-off's sweep.csv (any sweep's: without the trade-off's tag columns the design
    columns stay empty and there is no base point)."""
    points = []
    for row in rows:
        points.append(TradeoffPoint(
            int(row["run"]), row["controller"], row.get("base") == "yes", row.get("design", ""),
            row.get("poles", ""), row.get("gains", ""), row["termination"], float(row["landing_time_s"]),
            float(row[f"effort_ugv_{effort.value}"]) + float(row[f"effort_uav_{effort.value}"])))
    return points


def pareto_front(points: Sequence[TradeoffPoint]) -> list[TradeoffPoint]:
    """The landed points no other landed point beats in both landing time and effort, by effort."""
    front: list[TradeoffPoint] = []
    best_time = math.inf
    for p in sorted((p for p in points if p.landed), key=lambda p: (p.effort, p.landing_time_s)):
        if p.landing_time_s < best_time:
            front.append(p)
            best_time = p.landing_time_s
    return front


@dataclass(frozen=True, slots=True)
class BaseAssessment:
    """Where a base point stands against the front of its own controller."""

    base: TradeoffPoint
    on_front: bool
    dominated_by: int
    faster_at_no_more_effort: TradeoffPoint | None  # the fastest landed point with effort <= base's
    cheaper_at_no_more_time: TradeoffPoint | None   # the cheapest landed point landing no later

    @property
    def time_saving_s(self) -> float:
        p = self.faster_at_no_more_effort
        return self.base.landing_time_s - p.landing_time_s if p is not None else 0.0

    @property
    def effort_saving(self) -> float:
        p = self.cheaper_at_no_more_time
        return self.base.effort - p.effort if p is not None else 0.0


def assess(base: TradeoffPoint, points: Sequence[TradeoffPoint]) -> BaseAssessment:
    others = [p for p in points if p.landed and p.run != base.run]
    dominated_by = sum(1 for p in others if p.effort <= base.effort and p.landing_time_s <= base.landing_time_s
                       and (p.effort < base.effort or p.landing_time_s < base.landing_time_s))
    faster = min((p for p in others if p.effort <= base.effort and p.landing_time_s < base.landing_time_s),
                 key=lambda p: p.landing_time_s, default=None)
    cheaper = min((p for p in others if p.landing_time_s <= base.landing_time_s and p.effort < base.effort),
                  key=lambda p: p.effort, default=None)
    return BaseAssessment(base, base.landed and dominated_by == 0, dominated_by, faster, cheaper)


@dataclass(frozen=True, slots=True)
class ControllerTradeoff:
    controller: str
    points: list[TradeoffPoint]
    front: list[TradeoffPoint]
    base: BaseAssessment | None

    @property
    def landed(self) -> int:
        return sum(p.landed for p in self.points)


def analyse(rows: Sequence[Mapping[str, str]], effort: EffortKind) -> list[ControllerTradeoff]:
    points = points_from_rows(rows, effort)
    out = []
    for controller in (ControllerChoice.CONSENSUS.value, ControllerChoice.JOINT.value):
        mine = [p for p in points if p.controller == controller]
        if not mine:
            continue
        base = next((p for p in mine if p.base), None)
        assessment = assess(base, mine) if base is not None and base.landed else None
        out.append(ControllerTradeoff(controller, mine, pareto_front(mine), assessment))
    return out


def write_tradeoff_csv(analysis: Sequence[ControllerTradeoff], effort: EffortKind, path: Path) -> None:
    """tradeoff.csv: one row per run, with its landing time [s], its effort and whether it is on the front."""
    import pandas as pd

    rows = []
    for t in analysis:
        on_front = {p.run for p in t.front}
        rows += [(p.run, p.controller, "yes" if p.base else "", p.design, p.poles, p.gains, p.termination,
                  p.landing_time_s, p.effort, "yes" if p.run in on_front else "") for p in t.points]
    columns = ["run", "controller", "base", "design", "poles", "gains", "termination", "landing_time_s",
               f"effort_{effort.value}", "on_front"]
    write_csv(pd.DataFrame(rows, columns=columns), path)


COLOURS = {"consensus": "tab:blue", "joint": "tab:orange"}


def plot_tradeoff(analysis: Sequence[ControllerTradeoff], effort: EffortKind, path: Path, title: str) -> None:
    """Landing time against effort; each controller's front as a step line, its base point a star."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(9, 6), dpi=120)
    for t in analysis:
        colour = COLOURS.get(t.controller, "grey")
        landed = [p for p in t.points if p.landed and not p.base]
        if len(t.points) > 1:
            ax.scatter([p.effort for p in landed], [p.landing_time_s for p in landed], s=14, color=colour,
                       alpha=0.35, linewidths=0, label=f"{t.controller}: {len(landed)} designs landed"
                       f" ({len(t.points) - t.landed} did not)")
        if t.front and len(t.points) > 1:
            xs = [p.effort for p in t.front]
            ys = [p.landing_time_s for p in t.front]
            ax.step(xs, ys, where="post", color=colour, linewidth=1.5)
            ax.scatter(xs, ys, s=30, color=colour, edgecolors="black", linewidths=0.6, zorder=3,
                       label=f"{t.controller}: Pareto front ({len(t.front)} designs)")
        if t.base is not None:
            b = t.base.base
            label = b.design or "base"
            ax.scatter([b.effort], [b.landing_time_s], marker="*", s=260, color=colour, edgecolors="black",
                       linewidths=1.0, zorder=4, label=f"{t.controller}: {label}")
            note = "on the front" if t.base.on_front else (
                f"dominated by {t.base.dominated_by}; {t.base.time_saving_s:.1f} s faster at <= effort")
            below = t.controller == ControllerChoice.JOINT.value  # keep the two notes apart
            ax.annotate(note, (b.effort, b.landing_time_s), textcoords="offset points",
                        xytext=(10, -14 if below else 8), fontsize=8, color=colour)
    what = "u + u_oa" if effort is EffortKind.TOTAL else "controller term u"
    ax.set_xlabel(f"effort, eq. (24), UGV + UAV ({what})")
    ax.set_ylabel("landing time [s]")
    if any(t.landed for t in analysis):  # efforts span decades
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    else:
        ax.text(0.5, 0.5, "no run landed", transform=ax.transAxes, ha="center", fontsize=14, color="grey")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

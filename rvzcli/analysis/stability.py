"""Closed-loop poles of every controller in an experiment, and whether they are stable enough to run.

Linear models (obstacles neglected, feedback linearisations ideal, Sec. III-C):
- consensus: eq. (22) per horizontal axis, the roots of eq. (23);
- joint: eq. (13)-(14) per horizontal axis with K_jc from the file's LQR weights and K_r included;
- descent: the altitude PD on the UAV's vertical double integrator, s^2 + kd s + kp.

"Barely stable" is a named threshold, `BARELY_STABLE_RATE_1_S`: a loop whose slowest pole has a real
part above -0.005 1/s (a time constant beyond 200 s) keeps more than e^-2 = 14 % of its initial
error after 400 s, the paper scenarios' run length, while landing needs 1 cm out of about 5 m.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from rvzcli.analysis.linear import joint_loop
from rvzcli.analysis.poles import PoleInfo, consensus_poles, format_pole, sorted_poles
from rvzcli.analysis.thresholds import BARELY_STABLE_RATE_1_S
from rvzcli.config.experiment import Experiment
from rvzcli.control.gains import ConsensusGains, lqr_gain


class Verdict(Enum):
    STABLE = "stable"
    BARELY_STABLE = "barely stable"
    UNSTABLE = "unstable"


@dataclass(frozen=True, slots=True)
class LoopStability:
    name: str
    model: str
    poles: tuple[complex, ...]

    @property
    def infos(self) -> tuple[PoleInfo, ...]:
        return tuple(PoleInfo(p) for p in self.poles)

    @property
    def slowest_real_part_1_s(self) -> float:
        return max(p.real for p in self.poles)

    def verdict(self, margin_1_s: float = BARELY_STABLE_RATE_1_S) -> Verdict:
        slowest = self.slowest_real_part_1_s
        if slowest >= 0:
            return Verdict.UNSTABLE
        return Verdict.BARELY_STABLE if slowest > -margin_1_s else Verdict.STABLE

    def summary(self, margin_1_s: float = BARELY_STABLE_RATE_1_S) -> str:
        slowest = max(self.poles, key=lambda p: p.real)
        tau = PoleInfo(slowest).time_constant_s
        return (f"{self.name}: {self.verdict(margin_1_s).value} (slowest pole {format_pole(slowest)} 1/s, "
                f"time constant {tau:.4g} s)")


def consensus_stability(exp: Experiment) -> LoopStability:
    c = exp.consensus
    return LoopStability("consensus", "eq. (22) per axis, roots of eq. (23)",
                         consensus_poles(ConsensusGains(c.k1, c.k2, c.k3, c.k4)))


def joint_stability(exp: Experiment) -> LoopStability:
    j = exp.joint
    loop = joint_loop(lqr_gain(j.lqr_q, j.lqr_r), j.k_r)
    return LoopStability("joint", "eq. (13)-(14) per axis, LQR K_jc with K_r", sorted_poles(loop.poles))


def descent_stability(exp: Experiment) -> LoopStability:
    d = exp.descent
    return LoopStability("descent", "altitude PD, s^2 + kd s + kp", sorted_poles(np.roots([1.0, d.kd, d.kp])))


def stability_report(exp: Experiment) -> list[LoopStability]:
    return [consensus_stability(exp), joint_stability(exp), descent_stability(exp)]


def loops_for(exp: Experiment, choice: str) -> list[LoopStability]:
    """The loops a run with this controller closes (the paper's two have linear models; another
    plug-in's horizontal loop is its own affair, its descent is the shared PD)."""
    horizontal = {"consensus": consensus_stability, "joint": joint_stability}.get(str(choice))
    return [*([horizontal(exp)] if horizontal is not None else []), descent_stability(exp)]


def run_warning(exp: Experiment, choice: str) -> str | None:
    """One line for `rvz simulate` when a loop it will close is unstable or barely stable."""
    weak = [loop for loop in loops_for(exp, choice) if loop.verdict() is not Verdict.STABLE]
    if not weak:
        return None
    return ("warning: " + "; ".join(loop.summary() for loop in weak)
            + f" (barely stable: slowest real part above -{BARELY_STABLE_RATE_1_S:g} 1/s; rvz stability)")

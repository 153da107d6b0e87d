"""Rich tables for gain designs and stability reports."""

from __future__ import annotations

from collections.abc import Sequence

from rich import box
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from rvzcli.analysis.delay import METHOD, DelayMargin, run_margin
from rvzcli.analysis.joint_design import JointDesign
from rvzcli.analysis.poles import PoleInfo, format_pole
from rvzcli.analysis.stability import BARELY_STABLE_RATE_1_S, LoopStability, Verdict
from rvzcli.control.gains import ConsensusGains

_VERDICT_STYLE = {Verdict.STABLE: "green", Verdict.BARELY_STABLE: "yellow", Verdict.UNSTABLE: "red"}


def pole_table(title: str, poles: Sequence[complex]) -> Table:
    table = Table(title=title, box=box.SIMPLE_HEAD, header_style="bold")
    for header in ("pole [1/s]", "natural frequency [rad/s]", "damping ratio", "time constant [s]"):
        table.add_column(escape(header), justify="right")
    for p in poles:
        info = PoleInfo(p)
        table.add_row(format_pole(p), f"{info.natural_frequency_rad_s:.5g}", f"{info.damping_ratio:.4f}",
                      f"{info.time_constant_s:.4g}")
    return table


def consensus_gain_table(gains: ConsensusGains) -> Table:
    table = Table(title="Consensus gains (eq. 16-17)", box=box.SIMPLE_HEAD, header_style="bold")
    table.add_column("gain")
    table.add_column("value", justify="right")
    table.add_column("unit")
    table.add_column("role")
    table.add_row("K1", f"{gains.k1:.6g}", "1/s", "UGV toward the UAV")
    table.add_row("K2", f"{gains.k2:.6g}", "1/s", "UGV toward p_r")
    table.add_row("K3", f"{gains.k3:.6g}", "1/s^2", "UAV toward the UGV")
    table.add_row("K4", f"{gains.k4:.6g}", "1/s", "UAV velocity damping (fixed)")
    return table


def joint_gain_table(design: JointDesign) -> Table:
    (k11, k12), (k21, k22) = design.gain
    table = Table(title=f"K_jc by LQR, Q = diag({design.q[0]:g}, {design.q[1]:g}), "
                        f"R = diag({design.r[0]:g}, {design.r[1]:g})",
                  box=box.SIMPLE_HEAD, header_style="bold")
    table.add_column("input")
    table.add_column("on e = x_a - x_g", justify="right")
    table.add_column("on xdot_a", justify="right")
    table.add_row(escape("v_g [m/s]"), f"{k11:.6g} 1/s", f"{k12:.6g}")
    table.add_row(escape("v_a [m/s^2]"), f"{k21:.6g} 1/s^2", f"{k22:.6g} 1/s")
    table.caption = escape("[v_g, v_a] = -K_jc [e, xdot_a] per axis (eq. 13)")
    return table


def verdict_text(loop: LoopStability, margin_1_s: float = BARELY_STABLE_RATE_1_S) -> Text:
    return Text(loop.summary(margin_1_s), style=_VERDICT_STYLE[loop.verdict(margin_1_s)])


def delay_margin_table(margins: Sequence[DelayMargin], ideal: Sequence[DelayMargin]) -> Table:
    """Each loop's round-trip delay margin: of the ideal model, with the UAV's attitude loop, and less
    half a link tick for the zero-order hold (the run's)."""
    table = Table(title=escape("delay margins: round trip = [link] downlink_delay_s + uplink_delay_s"),
                  box=box.SIMPLE_HEAD, header_style="bold")
    for header in ("loop", "crossing [rad/s]", "ideal model [s]", "with attitude loop [s]", "sampled: the run's [s]"):
        table.add_column(escape(header), justify="right")
    for m, i in zip(margins, ideal, strict=True):
        table.add_row(m.name, f"{m.crossing_rad_s:.4g}", f"{i.margin_s:.4g}", f"{m.margin_s:.4g}",
                      f"{m.sampled_margin_s:.4g}")
    table.caption = escape("ideal: the vehicles as exact integrators (eq. 22, 13-14); attitude loop: the UAV's "
                           "horizontal acceleration lags through [uav] attitude_kp/kd; sampled: less half a "
                           "link tick (the setpoint held until the next)")
    return table


def delay_margin_lines(margins: Sequence[DelayMargin], round_trip_s: float) -> list[str]:
    """The run margin of each controller, this file's round trip, and the method."""
    lines = []
    for controller in ("consensus", "joint"):
        m = run_margin(list(margins), controller)
        lines.append(f"{controller} run: delay margin {m.sampled_margin_s:.4g} s (the {m.name} loop, "
                     f"the smallest it closes)")
    smallest = min(m.sampled_margin_s for m in margins)
    verdict = "within" if round_trip_s < smallest else "beyond"
    lines.append(f"this file's round trip: {round_trip_s:.4g} s, {verdict} the smallest margin {smallest:.4g} s")
    lines.append(f"method: {METHOD}")
    return lines

"""`rvz tune consensus`, `rvz tune joint` and `rvz stability`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from rvzcli.analysis.thresholds import BARELY_STABLE_RATE_1_S
from rvzcli.cli.common import console, user_errors
from rvzcli.core.errors import RvzError

# numpy, scipy and the experiment files are imported when a command runs (see run_commands).

tune_app = typer.Typer(help="Design controller gains: pole placement for the consensus controllers, "
                            "LQR for the joint controller.", no_args_is_help=True)

PAPER_K4 = 0.2  # paper, Sec. IV
PAPER_K_R = 0.045  # paper, K_rx = K_ry


def tune_consensus_command(
    poles: Annotated[str, typer.Option(
        "--poles", help="The three closed-loop poles of eq. (22) in 1/s, comma-separated; complex poles "
        "as conjugate pairs, e.g. --poles=-0.1+0.2j,-0.1-0.2j,-0.03.", show_default=False)],
    k4: Annotated[float, typer.Option(
        "--k4", help="The fixed UAV damping gain K4 in 1/s (the paper fixes it at 0.2).")] = PAPER_K4,
    write: Annotated[Path | None, typer.Option(
        "--write", help="Also write K1..K4 into this experiment file, keeping its layout and comments.",
        show_default=False)] = None,
) -> None:
    """Pole placement on eq. (23): K1, K2, K3 that give the consensus loop the chosen poles."""
    with user_errors():
        from rvzcli.analysis.files import write_keys
        from rvzcli.analysis.poles import consensus_poles, format_pole, parse_poles, place_consensus_poles
        from rvzcli.analysis.report import consensus_gain_table, pole_table

        requested = parse_poles(poles)
        gains = place_consensus_poles(requested, k4)
        if write is not None:
            comment = f"# rvz tune consensus --poles={poles} --k4={k4:g}"
            write_keys(write, {"consensus.k1": gains.k1, "consensus.k2": gains.k2, "consensus.k3": gains.k3,
                               "consensus.k4": gains.k4}, comment)
    console.print(consensus_gain_table(gains))
    console.print(pole_table("Closed-loop poles with these gains (roots of eq. 23)", consensus_poles(gains)))
    console.print(f"requested: {', '.join(format_pole(p) for p in requested)}", soft_wrap=True)
    if write is not None:
        console.print(f"wrote consensus k1, k2, k3, k4 into {escape(str(write))}", soft_wrap=True)


def tune_joint_command(
    q: Annotated[str, typer.Option(
        "--q", help="Diagonal of the LQR state weight Q on e, xdot_a: two numbers > 0, e.g. 1,1.",
        show_default=False)],
    r: Annotated[str, typer.Option(
        "--r", help="Diagonal of the LQR input weight R on v_g, v_a: two numbers > 0, e.g. 63.48,137.43.",
        show_default=False)],
    k_r: Annotated[float, typer.Option(
        "--k-r", help="The extension's gain K_r toward p_r in 1/s (eq. 14; the paper's 0.045).")] = PAPER_K_R,
    write: Annotated[Path | None, typer.Option(
        "--write", help="Also write lqr_q, lqr_r and k_r into this experiment file's joint table, "
        "keeping its layout and comments.", show_default=False)] = None,
) -> None:
    """LQR design of K_jc on the joint per-axis plant; its closed-loop poles with and without K_r."""
    with user_errors():
        from rvzcli.analysis.files import write_keys
        from rvzcli.analysis.joint_design import design_joint, parse_weights
        from rvzcli.analysis.report import joint_gain_table, pole_table

        q_diag, r_diag = parse_weights(q, "q"), parse_weights(r, "r")
        design = design_joint(q_diag, r_diag, k_r)
        if write is not None:
            write_keys(write, {"joint.lqr_q": list(q_diag), "joint.lqr_r": list(r_diag), "joint.k_r": k_r},
                       f"# rvz tune joint --q={q} --r={r} --k-r={k_r:g}")
    console.print(joint_gain_table(design))
    console.print(pole_table("Closed-loop poles without K_r (A - B K_jc)", design.poles_without_k_r))
    console.print(pole_table(f"Closed-loop poles with K_r = {k_r:g} (eq. 13-14, as rvz runs it)",
                             design.poles_with_k_r))
    if write is not None:
        console.print(f"wrote joint lqr_q, lqr_r, k_r into {escape(str(write))}", soft_wrap=True)


def stability_command(
    experiment: Annotated[Path, typer.Argument(help="Experiment TOML file.", show_default=False)],
    margin: Annotated[float, typer.Option(
        "--margin", help="Barely stable: the slowest pole's real part lies above minus this, in 1/s.")]
        = BARELY_STABLE_RATE_1_S,
) -> None:
    """Closed-loop poles of every controller's linear model: damping, time constants, stability; and the
    delay margin of every loop (the round-trip link delay it tolerates)."""
    with user_errors():
        from rvzcli.analysis.delay import loop_margins
        from rvzcli.analysis.report import delay_margin_lines, delay_margin_table, pole_table, verdict_text
        from rvzcli.analysis.stability import stability_report
        from rvzcli.config.experiment import load_experiment

        if not 0.0 <= margin < math.inf:  # also refuses NaN
            raise RvzError(f"--margin must be a finite rate >= 0 in 1/s, got {margin:g}")
        exp = load_experiment(experiment)
        loops = stability_report(exp)
        margins, ideal = loop_margins(exp), loop_margins(exp, attitude=False)
    for loop in loops:
        console.print(pole_table(f"{loop.name}: {loop.model}", loop.poles))
    for loop in loops:
        console.print(verdict_text(loop, margin), soft_wrap=True)
    console.print()
    console.print(delay_margin_table(margins, ideal))
    for line in delay_margin_lines(margins, exp.link.round_trip_delay_s):
        console.print(escape(line), soft_wrap=True)
    if exp.is_fleet or len(exp.uavs) > 1:
        _fleet_stability(exp)


def _fleet_stability(exp: object) -> None:
    """The networked closed loop of a fleet (rvzcli.analysis.fleet_linear), both controllers."""
    from rvzcli.analysis.fleet_linear import fleet_loop, fleet_summary
    from rvzcli.analysis.report import pole_table

    for controller in ("consensus", "joint"):
        loop = fleet_loop(exp, controller)  # type: ignore[arg-type]
        console.print(pole_table(f"{controller} fleet: networked closed loop per axis ({len(loop.labels)} states; "
                                 "obstacles and avoidance off)", tuple(sorted(loop.poles, key=lambda p: -p.real))))
    for controller in ("consensus", "joint"):
        console.print(escape(fleet_summary(exp, controller)), soft_wrap=True)  # type: ignore[arg-type]


def register(app: typer.Typer) -> None:
    tune_app.command("consensus")(tune_consensus_command)
    tune_app.command("joint")(tune_joint_command)
    app.add_typer(tune_app, name="tune")
    app.command("stability")(stability_command)

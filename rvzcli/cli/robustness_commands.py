"""`rvz robustness`: Monte Carlo over delay, loss, noise, wind and limits, both controllers."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape
from rich.table import Table

from rvzcli.cli.common import ForceOption, QuietOption, console, user_errors, warn_line
from rvzcli.cli.sweep_commands import _refuse_with_resume, cli_backend, run_with_progress

if TYPE_CHECKING:
    from rvzcli.studies.robustness import ControllerRobustness
    from rvzcli.studies.sweep import Backend, Sweep


def _finish(sweep: Sweep, backend: Backend, quiet: bool) -> tuple[list[ControllerRobustness], int]:
    """Run what is missing, then robustness.csv and robustness.png in the sweep directory."""
    from rvzcli.studies.robustness import FIGURE_FILE, SUMMARY_FILE, analyse, plot, write_summary
    from rvzcli.studies.sweep import read_table

    status = run_with_progress(sweep, backend, quiet, "robustness")
    rows = read_table(status.table)
    analysis = analyse(rows)
    write_summary(analysis, sweep.directory / SUMMARY_FILE)
    title = f"{Path(sweep.plan.base_source).name}: {status.finished} runs, {status.finished // 2} draws"
    plot(rows, sweep.plan.parameter_keys, sweep.directory / FIGURE_FILE, title)
    return analysis, status.finished


def _table(analysis: list[ControllerRobustness]) -> Table:
    table = Table(title="robustness (percentiles 5 / 50 / 95)")
    for column in ("controller", "landed", "landing time [s]", "landing error [m]", "least clearance [m]"):
        table.add_column(column, justify="right")

    def three(values: tuple[float, ...], fmt: str) -> str:
        return " / ".join(format(v, fmt) for v in values)

    for a in analysis:
        table.add_row(a.controller, f"{a.landed}/{a.runs} ({100 * a.success_rate:.0f} %)",
                      three(a.landing_time_s, ".1f"), three(a.landing_error_m, ".4f"),
                      three(a.least_clearance_m, ".3f"))
    return table


def robustness_command(
    experiment: Annotated[Path | None, typer.Argument(
        help="Experiment TOML file (not needed with --resume).", show_default=False)] = None,
    runs: Annotated[int, typer.Option("--runs", "-n", help="Draws; each is run with both controllers.")] = 100,
    sample: Annotated[list[str] | None, typer.Option(
        "--sample", help="KEY=DIST, repeatable. KEY is any experiment key as rvz sweep --set takes it "
        "(link.uplink_delay_s, sensors.position_noise_m, wind.velocity_m_s.x, ugv.max_speed_m_s). DIST: "
        "uniform(lo,hi) or lo:hi, normal(mean,sd), lognormal(mu,s), loguniform(lo,hi), choice(a,b,...), or a "
        "value. A scalar for a 3-vector key is broadcast to x, y, z.", show_default=False)] = None,
    distributions: Annotated[Path | None, typer.Option(
        "--distributions", help='A TOML file with a \\[sample] table of "KEY" = "DIST" lines (added to --sample).',
        show_default=False)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the draws and of every run's \\[sim] seed.")] = 0,
    jobs: Annotated[int | None, typer.Option(
        "--jobs", "-j", help="Worker processes. Default: one per core of this machine.", show_default=False)] = None,
    cluster: Annotated[str | None, typer.Option(
        "--cluster", help="Run on a Dask distributed scheduler, e.g. tcp://HOST:8786.", show_default=False)] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Directory. Default: a new telemetry_logs/robustness-<experiment>[-N].",
        show_default=False)] = None,
    force: ForceOption = False,
    resume: Annotated[Path | None, typer.Option(
        "--resume", help="Finish an interrupted study (or re-analyse a finished one) in this directory.",
        show_default=False)] = None,
    quiet: QuietOption = False,
) -> None:
    """Monte Carlo robustness: draw keys from distributions, run joint and consensus on every draw;
    success rate and percentiles of landing time, landing error and least clearance (robustness.csv,
    robustness.png, sweep.csv)."""
    with user_errors():
        from rvzcli.studies.robustness import parse_distribution, read_distributions, robustness_plan
        from rvzcli.studies.runs import default_directory, output_directory
        from rvzcli.studies.sweep import Sweep, SweepError

        backend = cli_backend(jobs, cluster)
        if resume is not None:
            _refuse_with_resume(EXPERIMENT=experiment, **{"--sample": sample, "--distributions": distributions,
                                "--out": out})
            directory = resume
            analysis, count = _finish(Sweep.open(resume), backend, quiet)
        else:
            if experiment is None:
                raise SweepError("give the experiment file (or --resume DIR)")
            drawn = [parse_distribution(s) for s in sample or []]
            drawn += read_distributions(distributions) if distributions is not None else []
            plan, clipped = robustness_plan(experiment, drawn, runs, seed, shlex.join(["rvz", *sys.argv[1:]]))
            if clipped:
                warn_line(f"{clipped} draws fell below a key's lower bound and were clipped to it")
            directory = out if out is not None else default_directory("robustness-", experiment.stem)
            with output_directory(directory, force, "robustness", warn_line) as work:
                analysis, count = _finish(Sweep.start(plan, work, claimed=True), backend, quiet)
    console.print(_table(analysis))
    console.print(f"{count} runs; robustness.csv, robustness.png and sweep.csv written to {escape(str(directory))}",
                  soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("robustness")(robustness_command)

"""`rvz simulate` and `rvz compare`."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape

from rvzcli.cli.common import (
    ForceOption,
    QuietOption,
    console,
    err_console,
    progress_bar,
    user_errors,
    warn_line,
)
from rvzcli.control import registry
from rvzcli.control.choice import ControllerChoice
from rvzcli.core.errors import RvzError

if TYPE_CHECKING:
    from rvzcli.config.experiment import Experiment

# The commands import what they run (experiment files, the engine, tables, figures) when they run,
# so `rvz --help` and the other commands do not load numpy, numba, pandas or matplotlib.


class ObstacleSet(StrEnum):
    NONE = "0"
    SCENARIO1 = "2"
    SCENARIO2 = "3"


class ScenarioChoice(StrEnum):
    ONE = "1"
    TWO = "2"
    ALL = "all"


def resolve_experiment(experiment: Path | None, obstacles: ObstacleSet | None,
                       several_pairs: bool = False) -> Experiment:
    """An explicit file wins; otherwise the paper's scenario picked by the obstacle count. Only an
    `rvz simulate` (in-process, or streamed to ground stations over --link) flies several pairs (serve and
    fly take one)."""
    from rvzcli.config.experiment import load_experiment, require_one_pair
    from rvzcli.config.scenarios import scenario_path

    if experiment is not None:
        if obstacles is not None:
            err_console.print(escape(f"note: --obstacles {obstacles.value} ignored; {experiment} defines the "
                                     "obstacles"),
                              soft_wrap=True)
        exp = load_experiment(experiment)
        return exp if several_pairs else require_one_pair(exp)
    chosen = obstacles or ObstacleSet.SCENARIO1
    if chosen is ObstacleSet.SCENARIO2:
        return load_experiment(scenario_path(2))
    exp = load_experiment(scenario_path(1))
    return exp.without_obstacles() if chosen is ObstacleSet.NONE else exp


def simulate_command(
    experiment: Annotated[Path | None, typer.Argument(
        help="Experiment TOML file. Without it, the paper's scenario chosen by --obstacles.",
        show_default=False)] = None,
    controller: Annotated[str, typer.Option(
        "--controller", "-c", help="Rendezvous controller plug-in: " + ", ".join(registry.names())
        + " (joint: eq. 13-15; consensus: eq. 16-18), or the path of a plug-in file (NAME.py, see the "
        "README's 'Writing a controller').")] = ControllerChoice.CONSENSUS.value,
    obstacles: Annotated[ObstacleSet | None, typer.Option(
        "--obstacles", "-n", help="Paper scenario when no file is given: 2 = scenario 1, "
        "3 = scenario 2, 0 = scenario 1 without obstacles (default 2).", show_default=False)] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Run directory. Default: a new telemetry_logs/<experiment>-<controller>[-N].",
        show_default=False)] = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
    link: Annotated[str | None, typer.Option(
        "--link", "-l", help="Also stream the run live over UDP, paced in real time: udpout:HOST:PORT sends to "
        "a ground station listening there (mavproxy.py --master=udpin:127.0.0.1:14550), udpin:HOST:PORT "
        "listens for one (a bare PORT means 127.0.0.1).", show_default=False)] = None,
    speed: Annotated[float | None, typer.Option(
        "--speed", help="With --link: simulated seconds per wall-clock second (default 1, real time; inf: "
        "unpaced).", show_default=False)] = None,
    connect_timeout: Annotated[float | None, typer.Option(
        "--connect-timeout", help="With --link udpin: seconds to wait for a first packet from a peer "
        "(default 60).", show_default=False)] = None,
) -> None:
    """Run one experiment: writes run.tlog, metrics.csv, timeseries.csv and experiment.toml."""
    with user_errors():
        from rvzcli.analysis.stability import run_warning
        from rvzcli.reporting.tables import run_summary
        from rvzcli.studies.runs import default_directory, execute_run, output_directory

        exp = resolve_experiment(experiment, obstacles, several_pairs=True)
        registry.get(controller)  # an unknown name or a broken plug-in file: one line, before anything is written
        warning = run_warning(exp, controller)
        if warning is not None:
            err_console.print(escape(warning), soft_wrap=True)
        if link is not None:
            from rvzcli.cli.live_commands import simulate_over_link

            return simulate_over_link(exp, controller, link, 1.0 if speed is None else speed,
                                      60.0 if connect_timeout is None else connect_timeout, out, force, quiet)
        if speed is not None or connect_timeout is not None:
            raise RvzError("--speed and --connect-timeout need --link")
        target = out if out is not None else default_directory("", exp.name, f"-{Path(controller).stem}")
        with output_directory(target, force, "run", warn_line) as run_dir, progress_bar(quiet) as bar:
            task = bar.add_task(escape(f"{exp.name} / {Path(controller).stem}"), total=exp.sim.duration_s, sim_time="")
            result = execute_run(exp, controller, run_dir, lambda t, _total: bar.update(
                task, completed=t, sim_time=f"t = {t:6.1f} s"))
    console.print(run_summary(result, target))


def compare_command(
    scenario: Annotated[ScenarioChoice, typer.Option(
        "--scenario", "-s", help="Which of the paper's scenarios: 1 (Table I), 2 (Table II) or all.")]
        = ScenarioChoice.ALL,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Directory for compare.csv and the runs. Default: a new "
        "telemetry_logs/compare[-N].", show_default=False)] = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
    plots: Annotated[bool, typer.Option(
        "--plots", help="Also draw the figures (PNG): each run's in its plots/, and both controllers of "
        "a scenario in the same figures in plots/ of the output directory.")] = False,
) -> None:
    """Run both controllers on the paper's scenarios; print Tables I and II beside rvz's numbers."""
    scenarios = (1, 2) if scenario is ScenarioChoice.ALL else (int(scenario.value),)
    with user_errors():
        from rvzcli.reporting.tables import comparison_table
        from rvzcli.studies.compare import run_comparison
        from rvzcli.studies.runs import DEFAULT_ROOT, fresh_directory, output_directory

        out_dir = out if out is not None else fresh_directory(DEFAULT_ROOT, "compare")
        with output_directory(out_dir, force, "comparison", warn_line) as work_dir, progress_bar(quiet) as bar:
            comparison = run_comparison(scenarios, work_dir, bar)
            if plots:
                from rvzcli.studies.compare import write_comparison_plots

                figures = write_comparison_plots(comparison, work_dir)
    for s in scenarios:
        console.print(comparison_table(comparison.rows, s))
    for note in comparison.notes:
        console.print(f"- {note}", soft_wrap=False)
    if plots:
        console.print(f"{len(figures)} figures written to {escape(str(out_dir))}/plots and each run's plots/",
                      soft_wrap=True)
    console.print(f"compare.csv and the runs written to {escape(str(out_dir))}", soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_command)
    app.command("compare")(compare_command)

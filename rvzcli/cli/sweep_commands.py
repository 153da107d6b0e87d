"""`rvz sweep` and `rvz tradeoff`: many runs, one table."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from rvzcli.cli.common import (
    EXIT_INTERRUPTED,
    ForceOption,
    QuietOption,
    console,
    err_console,
    fail,
    user_errors,
    warn_line,
)
from rvzcli.control.choice import ControllerChoice
from rvzcli.studies.tradeoff_options import DEFAULT_CONSENSUS, DEFAULT_JOINT, EffortKind

if TYPE_CHECKING:
    from rvzcli.studies.sweep import Backend, Sweep, SweepStatus
    from rvzcli.studies.tradeoff import ControllerTradeoff

# The sweep machinery (numpy, pandas, the engine) is imported when a command runs (see run_commands).


class RateColumn(ProgressColumn):
    """Runs per second, or seconds per run when slower than one a second."""

    def render(self, task: Task) -> Text:
        speed = task.speed
        if not speed:
            return Text("-- s/run", style="progress.data.speed")
        text = f"{speed:.2f} runs/s" if speed >= 1 else f"{1 / speed:.1f} s/run"
        return Text(text, style="progress.data.speed")


def sweep_progress(quiet: bool) -> Progress:
    return Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("runs"),
        RateColumn(), TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
        console=err_console, disable=quiet, speed_estimate_period=300.0,
    )


def cli_backend(jobs: int | None, cluster: str | None) -> Backend:
    from rvzcli.studies.sweep import choose_backend

    return choose_backend(jobs, cluster, lambda message: err_console.print(escape(message), soft_wrap=True))


def run_with_progress(sweep: Sweep, backend: Backend, quiet: bool, label: str) -> SweepStatus:
    """Run a sweep's missing runs under a progress bar; Ctrl-C keeps the finished rows and says
    how to resume."""
    status = sweep.status()
    try:
        with sweep_progress(quiet) as bar:
            task = bar.add_task(label, total=status.total, completed=status.finished)
            return sweep.run(backend, lambda _run: bar.advance(task))
    except KeyboardInterrupt:
        done = sweep.status()
        raise fail(f"interrupted: {done.finished} of {done.total} rows kept in {done.table}; finish with "
                   f"rvz {'tradeoff' if label == 'tradeoff' else 'sweep'} --resume {sweep.directory}",
                   EXIT_INTERRUPTED) from None


def _refuse_with_resume(**given: object) -> None:
    from rvzcli.studies.sweep import SweepError

    for option, value in given.items():
        if value:
            raise SweepError(f"--resume continues the sweep as it was planned; drop {option}")


def start_sweep(experiment: Path | None, set_options: list[str], sample: int | None, seed: int,
                controller: list[ControllerChoice] | None, keep_tlogs: bool, out: Path | None, force: bool,
                backend: Backend, quiet: bool) -> tuple[Sweep, SweepStatus, Path]:
    """A new sweep (`rvz sweep` without --resume): plan it, claim its directory, run it."""
    from rvzcli.studies.runs import default_directory, output_directory
    from rvzcli.studies.sweep import Sweep, SweepError, build_plan, grid_points, parse_set, sample_points

    if experiment is None:
        raise SweepError("give the base experiment file (or --resume DIR)")
    if not set_options:
        raise SweepError("give at least one --set KEY=VALUES")
    specs = [parse_set(option) for option in set_options]
    points = grid_points(specs) if sample is None else sample_points(specs, sample, seed)
    plan = build_plan(experiment, points, controller or [ControllerChoice.CONSENSUS], keep_tlogs,
                      shlex.join(["rvz", *sys.argv[1:]]))
    directory = out if out is not None else default_directory("sweep-", experiment.stem)
    with output_directory(directory, force, "sweep", warn_line) as work:
        sweep = Sweep.start(plan, work, claimed=True)
        status = run_with_progress(sweep, backend, quiet, "sweep")
    return sweep, status, directory


def sweep_command(
    experiment: Annotated[Path | None, typer.Argument(
        help="Base experiment TOML file (not needed with --resume).", show_default=False)] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="KEY=VALUES, repeatable. KEY is section.key (consensus.k4), obstacles.N.key "
        "(obstacles.1.position_m) or a vector entry with .x/.y/.z (uav.position_m.z). VALUES is lo:hi:n "
        "(n values from lo to hi) or a comma list (0.2,0.5; paper,radius; [5,4,5],[5,4,3]). With --sample, "
        "lo:hi is a uniform range.", show_default=False)] = None,
    sample: Annotated[int | None, typer.Option(
        "--sample", help="Draw this many random points instead of the full grid.", show_default=False)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Random seed for --sample.")] = 0,
    controller: Annotated[list[ControllerChoice] | None, typer.Option(
        "--controller", "-c", help="Controller(s) to run every point with; repeat for both. Default: consensus.",
        show_default=False)] = None,
    jobs: Annotated[int | None, typer.Option(
        "--jobs", "-j", help="Worker processes. Default: one per core of this machine.",
        show_default=False)] = None,
    cluster: Annotated[str | None, typer.Option(
        "--cluster", help="Run on a Dask distributed scheduler instead, e.g. tcp://HOST:8786 (needs "
        "dask.distributed here and rvz on the workers: the extra named cluster).", show_default=False)] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Sweep directory. Default: a new telemetry_logs/sweep-<experiment>[-N].",
        show_default=False)] = None,
    force: ForceOption = False,
    keep_tlogs: Annotated[bool, typer.Option(
        "--keep-tlogs", help="Keep every run's directory (run.tlog, metrics.csv, ...) under runs/.")] = False,
    resume: Annotated[Path | None, typer.Option(
        "--resume", help="Finish an interrupted sweep in this directory (its plan is kept in sweep.json).",
        show_default=False)] = None,
    quiet: QuietOption = False,
) -> None:
    """Run an experiment over a grid or random sample of key values; one row per run in sweep.csv."""
    with user_errors():
        from rvzcli.studies.sweep import Sweep, SweepError, read_table
        from rvzcli.studies.sweep_report import sweep_summary

        if keep_tlogs and cluster is not None:
            raise SweepError("--keep-tlogs is local only: a cluster's workers would write the tlogs on "
                             "their own disks")
        backend = cli_backend(jobs, cluster)
        if resume is not None:
            _refuse_with_resume(EXPERIMENT=experiment, **{"--set": set_, "--sample": sample,
                                "--controller": controller, "--out": out, "--keep-tlogs": keep_tlogs})
            sweep = Sweep.open(resume)
            if sweep.plan.keep_tlogs and cluster is not None:
                raise SweepError("this sweep keeps tlogs, which is local only; resume it without --cluster")
            status = run_with_progress(sweep, backend, quiet, "sweep")
            directory = resume
        else:
            sweep, status, directory = start_sweep(experiment, set_ or [], sample, seed, controller, keep_tlogs,
                                                   out, force, backend, quiet)
        rows = read_table(directory / status.table.name)
    console.print(sweep_summary(rows, sweep.plan.parameter_keys))
    console.print(f"{status.finished} runs; sweep.csv written to {escape(str(directory))}", soft_wrap=True)


def _range_text(bounds: tuple[float, float]) -> str:
    return f"{bounds[0]:g},{bounds[1]:g}"


def _range(text: str, option: str, upper: float | None = None) -> tuple[float, float]:
    from rvzcli.studies.sweep import SweepError

    try:
        low, high = (float(t) for t in text.split(","))
    except ValueError:
        raise SweepError(f"{option}: write LO,HI, e.g. 0.5,2; got {text!r}") from None
    if not (0 < low <= high) or (upper is not None and high > upper):
        limit = f" and HI <= {upper:g}" if upper is not None else ""
        raise SweepError(f"{option}: need 0 < LO <= HI{limit}, got {text}")
    return low, high


def _run_tradeoff(sweep: Sweep, backend: Backend, quiet: bool,
                  effort: EffortKind) -> tuple[list[ControllerTradeoff], str, str, int]:
    """Run a trade-off's missing runs, then write its table and figure into the sweep directory."""
    from rvzcli.studies.sweep import read_table
    from rvzcli.studies.tradeoff import analyse, output_names, plot_tradeoff, write_tradeoff_csv

    status = run_with_progress(sweep, backend, quiet, "tradeoff")
    analysis = analyse(read_table(status.table), effort)
    figure, table_name = output_names(effort)
    write_tradeoff_csv(analysis, effort, sweep.directory / table_name)
    name = Path(sweep.plan.base_source).name
    plot_tradeoff(analysis, effort, sweep.directory / figure,
                  f"{name}: landing time against effort ({status.finished} runs)")
    return analysis, figure, table_name, status.finished


def tradeoff_command(
    experiment: Annotated[Path | None, typer.Argument(
        help="Experiment TOML file. Default: the paper's scenario 1.", show_default=False)] = None,
    consensus_count: Annotated[int, typer.Option(
        "--consensus-count", help="Consensus pole placements to run (drawn around the file's poles, "
        "K4 fixed).")] = DEFAULT_CONSENSUS.count,
    seed: Annotated[int, typer.Option("--seed", help="Random seed of the pole draws.")] = DEFAULT_CONSENSUS.seed,
    pair_speed: Annotated[str, typer.Option(
        "--pair-speed", help="LO,HI: range of the factor on the file's complex pair's natural frequency "
        "(log-uniform).")] = _range_text(DEFAULT_CONSENSUS.pair_speed),
    pair_damping: Annotated[str, typer.Option(
        "--pair-damping", help="LO,HI: range of the pair's damping ratio (uniform, within 0 to 1).")]
        = _range_text(DEFAULT_CONSENSUS.pair_damping),
    real_speed: Annotated[str, typer.Option(
        "--real-speed", help="LO,HI: range of the factor on the file's real pole (log-uniform).")]
        = _range_text(DEFAULT_CONSENSUS.real_speed),
    joint_rho_points: Annotated[int, typer.Option(
        "--joint-rho-points", help="Joint LQR designs: values of the overall factor on R "
        f"({DEFAULT_JOINT.rho_range[0]:g}x to {DEFAULT_JOINT.rho_range[1]:g}x).")] = DEFAULT_JOINT.rho_points,
    joint_split_points: Annotated[int, typer.Option(
        "--joint-split-points", help="Joint LQR designs: values of the extra factor on R's UAV entry "
        f"({DEFAULT_JOINT.split_range[0]:g}x to {DEFAULT_JOINT.split_range[1]:g}x).")] = DEFAULT_JOINT.split_points,
    duration: Annotated[float | None, typer.Option(
        "--duration", help="Override the file's sim duration_s, in s (e.g. for a quick look).",
        show_default=False)] = None,
    effort: Annotated[EffortKind, typer.Option(
        "--effort", help="Effort axis: eq. (24) of the applied commands u + u_oa (total) or of the "
        "controller terms alone, summed over UGV and UAV.")] = EffortKind.TOTAL,
    jobs: Annotated[int | None, typer.Option(
        "--jobs", "-j", help="Worker processes. Default: one per core of this machine.",
        show_default=False)] = None,
    cluster: Annotated[str | None, typer.Option(
        "--cluster", help="Run on a Dask distributed scheduler, e.g. tcp://HOST:8786.", show_default=False)]
        = None,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Directory. Default: a new telemetry_logs/tradeoff-<experiment>[-N].",
        show_default=False)] = None,
    force: ForceOption = False,
    resume: Annotated[Path | None, typer.Option(
        "--resume", help="Finish an interrupted trade-off (or re-analyse a finished one, or any sweep) "
        "in this directory.", show_default=False)] = None,
    quiet: QuietOption = False,
) -> None:
    """Landing time against effort across consensus pole placements and joint LQR weights: the
    Pareto front, with the file's gains placed on it (tradeoff.png, tradeoff.csv)."""
    with user_errors():
        from rvzcli.config.experiment import load_experiment, read_experiment_text
        from rvzcli.config.scenarios import scenario_path
        from rvzcli.studies.runs import default_directory, output_directory
        from rvzcli.studies.sweep import Sweep, SweepError
        from rvzcli.studies.sweep_report import tradeoff_findings, tradeoff_tables
        from rvzcli.studies.tradeoff import ConsensusFamily, JointFamily, tradeoff_plan

        backend = cli_backend(jobs, cluster)
        if resume is not None:
            _refuse_with_resume(EXPERIMENT=experiment, **{"--out": out, "--duration": duration})
            directory = resume
            analysis, figure, table_name, count = _run_tradeoff(Sweep.open(resume), backend, quiet, effort)
        else:
            if consensus_count < 0 or joint_rho_points < 0 or joint_split_points < 0:
                raise SweepError("the design counts must be >= 0")
            path = experiment if experiment is not None else scenario_path(1)
            exp = load_experiment(path)
            plan = tradeoff_plan(
                exp, read_experiment_text(path), str(path),
                ConsensusFamily(consensus_count, seed, _range(pair_speed, "--pair-speed"),
                                _range(pair_damping, "--pair-damping", upper=1.0), _range(real_speed, "--real-speed")),
                JointFamily(rho_points=joint_rho_points, split_points=joint_split_points),
                duration, shlex.join(["rvz", *sys.argv[1:]]))
            directory = out if out is not None else default_directory("tradeoff-", exp.name)
            with output_directory(directory, force, "tradeoff", warn_line) as work:
                analysis, figure, table_name, count = _run_tradeoff(
                    Sweep.start(plan, work, claimed=True), backend, quiet, effort)
    for table in tradeoff_tables(analysis, effort):
        console.print(table)
    for line in tradeoff_findings(analysis):
        console.print(f"- {escape(line)}", soft_wrap=False)
    console.print(f"{count} runs; {figure}, {table_name} and sweep.csv written to {escape(str(directory))}",
                  soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("sweep")(sweep_command)
    app.command("tradeoff")(tradeoff_command)

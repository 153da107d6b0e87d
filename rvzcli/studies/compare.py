"""Running the paper's comparison: both controllers on scenario 1 and/or 2, then compare.csv."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rich.progress import Progress

from rvzcli.config.experiment import Experiment, load_experiment
from rvzcli.config.scenarios import scenario_path
from rvzcli.control.choice import ControllerChoice
from rvzcli.engine.results import RunResult
from rvzcli.reporting.choices import PlotFormat
from rvzcli.reporting.tables import ComparisonRow, comparison_notes, comparison_rows, write_comparison_csv
from rvzcli.studies.runs import execute_run, make_inner_directory

CONTROLLERS = (ControllerChoice.JOINT, ControllerChoice.CONSENSUS)


@dataclass(frozen=True, slots=True)
class Comparison:
    experiments: dict[int, Experiment]
    results: dict[tuple[int, str], RunResult]
    rows: list[ComparisonRow]
    notes: list[str]


def run_directory(out_dir: Path, scenario: int, controller: str) -> Path:
    return out_dir / f"scenario{scenario}-{controller}"


def run_comparison(scenarios: Sequence[int], out_dir: Path, bar: Progress | None = None) -> Comparison:
    experiments = {s: load_experiment(scenario_path(s)) for s in scenarios}
    results: dict[tuple[int, str], RunResult] = {}
    for s, exp in experiments.items():
        for controller in CONTROLLERS:
            run_dir = run_directory(out_dir, s, controller.value)
            make_inner_directory(run_dir)
            task = None
            if bar is not None:
                task = bar.add_task(f"scenario {s} / {controller.value}", total=exp.sim.duration_s,
                                    sim_time="")

            def progress(t: float, _total: float, task: object = task) -> None:
                if bar is not None and task is not None:
                    bar.update(task, completed=t, sim_time=f"t = {t:6.1f} s")  # type: ignore[arg-type]

            results[(s, controller.value)] = execute_run(exp, controller, run_dir, progress)
            if bar is not None and task is not None:
                bar.remove_task(task)
    rows = comparison_rows(results)
    write_comparison_csv(rows, out_dir / "compare.csv")
    return Comparison(experiments, results, rows, comparison_notes(experiments, results))


def write_comparison_plots(comparison: Comparison, out_dir: Path, fmt: PlotFormat = PlotFormat.PNG) -> list[Path]:
    from rvzcli.reporting.plot import load_run, plot_comparison, write_figures  # matplotlib: only here

    """After `rvz compare`: each run's figures in its own plots/, and per scenario both controllers in
    the same figures in `out_dir/plots/scenarioN-*.png` (each tlog read once)."""
    written: list[Path] = []
    for scenario in sorted(comparison.experiments):
        runs = []
        for controller in CONTROLLERS:
            run = load_run(run_directory(out_dir, scenario, controller.value))
            written += write_figures([run], run.tlog.parent / "plots", fmt)
            runs.append(run)
        written += plot_comparison(runs, out_dir / "plots", f"scenario{scenario}-", fmt)
    return written


"""`rvz environments`: generated obstacle fields, both controllers x each avoidance method."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rvzcli.cli.common import ForceOption, QuietOption, console, user_errors, warn_line

# The study (numpy, the engine, matplotlib) is imported when the command runs (see run_commands).


def environments_command(
    out: Annotated[Path, typer.Option("--out", "-o", help="Study directory (runs.csv, rates.csv, figures).")],
    seeds: Annotated[int, typer.Option("--seeds", help="Fields per layout (preset and density).")] = 20,
    first_seed: Annotated[int, typer.Option("--first-seed", help="The first field seed; seeds run from it.")] = 0,
    base: Annotated[Path, typer.Option("--base", help="Base experiment; its [[obstacles]] are dropped.")] = Path(
        "experiments/scenario1.toml"),
    jobs: Annotated[int | None, typer.Option("--jobs", "-j", help="Worker processes. Default: one per core.",
                                             show_default=False)] = None,
    replot: Annotated[bool, typer.Option("--replot", help="Only redraw the figures from OUT/runs.csv.")] = False,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """Success, deadlock and collision rates over generated obstacle fields (forest at 0.1, 0.2 and
    0.3 trees/m^2, wall-with-gap, corridor), consensus and joint x virtual_force, cbf and
    virtual_force+cbf: runs.csv, rates.csv and figures."""
    with user_errors():
        from rvzcli.reporting.environments_figures import write_figures
        from rvzcli.studies import environments as study
        from rvzcli.studies.runs import output_directory
        from rvzcli.studies.sweep import choose_backend, default_jobs

        settings = study.StudySettings(base)
        if replot:
            for path in write_figures(out, settings, study.read_rows(out / study.RUNS_FILE)):
                console.print(str(path))
            return
        cases = study.field_cases(seeds, first_seed)
        backend = choose_backend(jobs if jobs is not None else default_jobs(), None)
        with output_directory(out, force, "environments", warn_line) as work:
            def progress(done: int, total: int) -> None:
                if not quiet and (done % 100 == 0 or done == total):
                    console.print(f"{done} of {total} runs")

            rows = study.run_study(work, settings, cases, backend, progress)
            figures = write_figures(work, settings, rows)
        console.print(f"{len(rows)} runs over {len(cases)} fields: {out / study.RATES_FILE}")
        for path in figures:
            console.print(str(out / path.name))


def register(app: typer.Typer) -> None:
    app.command("environments")(environments_command)

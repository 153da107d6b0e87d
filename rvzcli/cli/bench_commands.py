"""`rvz bench`: how fast rvz runs on this machine, against the targets of issue 6."""

from __future__ import annotations

from typing import Annotated

import typer

from rvzcli.cli.common import console, err_console, user_errors
from rvzcli.studies.bench_options import Engine


def bench_command(
    engine: Annotated[Engine, typer.Option(
        "--engine", "-e", help="Loop to time: auto (compiled if available), compiled, or plain "
        "(the reference Python loop).")] = Engine.AUTO,
    repeats: Annotated[int, typer.Option(
        "--repeats", "-r", min=1, help="Timed repetitions of each full run; the median is reported.")] = 5,
    sweep_runs: Annotated[int, typer.Option(
        "--sweep-runs", min=0, help="Metrics-only runs in the sweep on all cores (0: no sweep).")] = 200,
    profile: Annotated[bool, typer.Option(
        "--profile/--no-profile", help="Profile one full run and show where the time goes.")] = True,
) -> None:
    """Time full scenario-1 runs (with and without the tlog), a sweep on every core, and a profile."""
    with user_errors():
        from rvzcli.studies import bench  # numba and the engine: only when timing

        report = bench.run_benchmark(bench.Engine(engine.value), repeats, sweep_runs, profile,
                                     say=lambda m: err_console.print(f"bench: {m}..."))
    for line in bench.format_report(report):
        console.print(line, soft_wrap=True, markup=False)


def register(app: typer.Typer) -> None:
    app.command("bench")(bench_command)

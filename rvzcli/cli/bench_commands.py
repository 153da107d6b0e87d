"""`rvz bench`: how fast rvz runs on this machine, each figure against its target."""

from __future__ import annotations

from typing import Annotated

import typer

from rvzcli.cli.common import console, err_console, user_errors
from rvzcli.core.errors import RvzError
from rvzcli.studies.bench_options import Engine


def bench_command(
    engine: Annotated[Engine, typer.Option(
        "--engine", "-e", help="The engine to time: there is one (auto and compiled both name it; to time it "
        "uncompiled, run rvz with NUMBA_DISABLE_JIT=1).")] = Engine.AUTO,
    repeats: Annotated[int, typer.Option(
        "--repeats", "-r", min=1, help="Timed repetitions of each full run; the median is reported.")] = 5,
    sweep_runs: Annotated[int, typer.Option(
        "--sweep-runs", min=0, help="Metrics-only runs in the sweep on all cores (0: no sweep).")] = 200,
    profile: Annotated[bool, typer.Option(
        "--profile/--no-profile", help="Time the compiled tick's phases alone and show where the time goes.")]
        = True,
    fleets: Annotated[str, typer.Option(
        "--fleets", help="Numbers of independent pairs to time, comma separated (wall time per simulated second "
        "against the fleet's size).")] = "1,2,5,10,20,50,100",
    processes: Annotated[bool, typer.Option(
        "--processes/--no-processes", help="Time `rvz --help` and `rvz simulate` as whole processes.")] = True,
) -> None:
    """Time full scenario-1 runs (with and without the tlog), a sweep on every core, and a profile."""
    with user_errors():
        pairs = _pairs(fleets)
        from rvzcli.studies import bench  # numba and the engine: only when timing

        report = bench.run_benchmark(engine, repeats, sweep_runs, profile,
                                     say=lambda m: err_console.print(f"bench: {m}..."), fleet_pairs=pairs,
                                     processes=processes)
    for line in bench.format_report(report):
        console.print(line, soft_wrap=True, markup=False)


def register(app: typer.Typer) -> None:
    app.command("bench")(bench_command)


def _pairs(text: str) -> tuple[int, ...]:
    try:
        pairs = tuple(int(p) for p in text.split(",") if p.strip())
    except ValueError:
        raise RvzError(f"--fleets {text!r}: expected whole numbers separated by commas, e.g. 1,10,100") from None
    if not pairs or any(not 1 <= p <= 127 for p in pairs):
        raise RvzError(f"--fleets {text!r}: each number of pairs must be between 1 and 127")
    return pairs

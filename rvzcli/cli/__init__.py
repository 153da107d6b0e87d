"""The `rvz` command line: thin typer commands over plain functions."""

from __future__ import annotations

import gc

import typer

from rvzcli.cli import (
    bench_commands,
    design_commands,
    environments_commands,
    fly_commands,
    keys_commands,
    live_commands,
    robustness_commands,
    run_commands,
    sweep_commands,
    telemetry_commands,
)

app = typer.Typer(
    name="rvz",
    help="Cooperative UAV-UGV rendezvous experiments over a MAVLink link "
         "(reproduces 'Cooperative Aerial-Ground Vehicle Rendezvous with Integrated Obstacle Avoidance').",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
run_commands.register(app)
live_commands.register(app)
fly_commands.register(app)
telemetry_commands.register(app)
design_commands.register(app)
sweep_commands.register(app)
robustness_commands.register(app)
bench_commands.register(app)
environments_commands.register(app)
keys_commands.register(app)



def main() -> None:
    """The `rvz` program (and `python -m rvzcli`): the app, then a quick exit. Before the interpreter
    shuts down, every object still alive is frozen out of the cyclic garbage collector
    (`gc.freeze`), so the shutdown does not walk numba's hundreds of thousands of objects once more
    (0.15-0.3 s of a short `rvz simulate`); every file rvz writes is closed by then."""
    try:
        app()
    finally:
        gc.freeze()


__all__ = ["app", "main"]

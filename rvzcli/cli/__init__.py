"""The `rvz` command line: thin typer commands over plain functions."""

from __future__ import annotations

import typer

from rvzcli.cli import (
    bench_commands,
    design_commands,
    keys_commands,
    live_commands,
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
telemetry_commands.register(app)
design_commands.register(app)
sweep_commands.register(app)
bench_commands.register(app)
keys_commands.register(app)

__all__ = ["app"]

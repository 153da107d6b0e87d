"""The `rvz` command line: thin typer commands over plain functions."""

from __future__ import annotations

import typer

from rvzcli.cli import bench_commands, run_commands

app = typer.Typer(
    name="rvz",
    help="Cooperative UAV-UGV rendezvous experiments over a MAVLink link "
         "(reproduces 'Cooperative Aerial-Ground Vehicle Rendezvous with Integrated Obstacle Avoidance').",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
run_commands.register(app)
bench_commands.register(app)

__all__ = ["app"]

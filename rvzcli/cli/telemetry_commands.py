"""`rvz inspect`, `rvz plot` and `rvz replay`: tools over a run's tlog."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from rvzcli.cli.common import EXIT_INTERRUPTED, console, err_console, user_errors
from rvzcli.reporting.choices import DEFAULT_REPLAY_TARGET, PlotFormat

# pymavlink's reader and matplotlib are imported when a command runs (see run_commands).


def _warn(lines: list[str]) -> None:
    for line in lines:
        err_console.print(f"[yellow]warning:[/] {escape(line)}", soft_wrap=True)


def inspect_command(
    log: Annotated[Path, typer.Argument(help="A MAVLink tlog (rvz's run.tlog or any other).",
                                        show_default=False)],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as one JSON document "
                                          "instead of tables.")] = False,
) -> None:
    """Systems, message types with counts and mean rates, time span and (for an rvz run) the outcome."""
    with user_errors():
        from rvzcli.reporting.inspect import summarize_tlog, summary_renderable, summary_to_json

        summary = summarize_tlog(log)
    if as_json:
        typer.echo(json.dumps(summary_to_json(summary), indent=2))
    else:
        console.print(summary_renderable(summary))
    _warn(summary.account.problems())


def plot_command(
    source: Annotated[Path, typer.Argument(help="A run directory (its run.tlog is read) or a tlog.",
                                           show_default=False)],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Directory for the figures. Default: "
                                             "plots/ beside the tlog.", show_default=False)] = None,
    fmt: Annotated[PlotFormat, typer.Option("--format", "-f", help="Image format of the figures.")]
        = PlotFormat.PNG,
) -> None:
    """The paper's figures for one run, drawn from its tlog.

    Trajectories with obstacles and detection zones, distance travelled, relative errors, altitude
    with the descent start, control effort."""
    with user_errors():
        from rvzcli.reporting.plot import plot_run

        run, written = plot_run(source, out, fmt)
    if run.note:
        _warn([run.note])
    _warn(list(run.series.tlog_problems))
    for path in written:
        console.print(escape(str(path)), soft_wrap=True)


def replay_command(
    log: Annotated[Path, typer.Argument(help="The tlog to send.", show_default=False)],
    to: Annotated[str, typer.Option("--to", help="Where to send: udpout:HOST:PORT (one datagram per "
                                    "packet; ground stations listen on UDP 14550) or tcp:HOST:PORT.")]
        = DEFAULT_REPLAY_TARGET,
    speed: Annotated[float, typer.Option("--speed", help="Playback speed: 1 = real time, 10 = ten times "
                                         "faster, 0 = as fast as possible.")] = 1.0,
) -> None:
    """Send a tlog's packets, paced by their timestamps, to a ground station; Ctrl-C stops."""
    with user_errors():
        from rvzcli.reporting.logread import check_readable
        from rvzcli.reporting.replay import check_speed, parse_target, replay

        target, speed = parse_target(to), check_speed(speed)
        check_readable(log)  # before the note below, so a refusal stays one line
        err_console.print(f"replaying {escape(str(log))} to {target} at speed {speed:g}; Ctrl-C stops",
                          soft_wrap=True)
        try:
            with err_console.status("replaying") as status:
                result = replay(log, target, speed, lambda t, n: status.update(
                    f"replaying: {t:.1f} s of log, {n} packets sent"))
        except KeyboardInterrupt:  # before the first packet went out
            err_console.print("interrupted: replay stopped")
            raise typer.Exit(EXIT_INTERRUPTED) from None
    console.print(f"sent {result.packets_sent} packets ({result.log_span_s:.2f} s of log) to {result.target} "
                  f"in {result.wall_s:.2f} s", soft_wrap=True)
    _warn(result.account.problems() if result.account.finished else [])
    if result.interrupted:
        err_console.print("interrupted: replay stopped")
        raise typer.Exit(EXIT_INTERRUPTED)


def register(app: typer.Typer) -> None:
    app.command("inspect")(inspect_command)
    app.command("plot")(plot_command)
    app.command("replay")(replay_command)

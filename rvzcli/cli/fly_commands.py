"""`rvz fly`: rvz's controllers flying vehicles beyond the process (rvz serve, PX4, ArduPilot)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from rvzcli.cli.common import ForceOption, err_console, user_errors, warn_line
from rvzcli.cli.run_commands import resolve_experiment

URL_HELP = ("the {0}'s link, mavutil style: udpout:HOST:PORT sends to a vehicle listening there (rvz serve --link "
            "{0}=udpin:HOST:PORT), udpin:HOST:PORT listens for one that sends (PX4 SITL: udpin:127.0.0.1:14540)")


def fly_command(
    experiment: Annotated[Path | None, typer.Argument(
        help="Experiment TOML file (default: the paper's scenario 1): gains, p_r, obstacles, system ids.",
        show_default=False)] = None,
    controller: Annotated[str, typer.Option(
        "--controller", "-c", help="The controller plug-in (consensus, joint, leader_follower, or a path to a "
        "plug-in file): the same code as in-process runs.")] = "consensus",
    uav: Annotated[str, typer.Option("--uav", help=URL_HELP.format("UAV"))] = "udpout:127.0.0.1:14555",
    ugv: Annotated[str, typer.Option("--ugv", help=URL_HELP.format("UGV") + "; the same address as --uav: "
                                     "one link for both")] = "udpout:127.0.0.1:14555",
    connect_timeout: Annotated[float, typer.Option(
        "--connect-timeout", help="Seconds to wait for both vehicles' HEARTBEAT and position.")] = 30.0,
    lost_after: Annotated[float, typer.Option(
        "--lost-after", help="Wall-clock seconds without a packet from a vehicle before both are told to hold.")] = 3.0,
    geofence: Annotated[float | None, typer.Option(
        "--geofence-m", help="Hold both and stop when a vehicle's |x|, |y| or |z| exceeds this. "
        "Default: the experiment's [sim] divergence_distance_m.", show_default=False)] = None,
    speed_limit: Annotated[float, typer.Option(
        "--speed-limit", help="Hold both and stop when a vehicle reports a faster speed [m/s].")] = 20.0,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Run directory. Default: a new telemetry_logs/<experiment>-fly-<controller>[-N].",
        show_default=False)] = None,
    force: ForceOption = False,
) -> None:
    """Fly the rendezvous with an rvz controller over the vehicles' links: connect, check readiness, arm,
    stream setpoints, switch to OFFBOARD / GUIDED, land and disarm; writes run.tlog and metrics.csv."""
    with user_errors():
        from rvzcli.config.experiment import require_one_pair, to_toml
        from rvzcli.link.tlog import TlogWriter
        from rvzcli.live.fly import Flight, FlightAborted, FlyOptions
        from rvzcli.live.udp import UdpPort, parse_link_address
        from rvzcli.studies.runs import default_directory, output_directory

        for name, value in (("--connect-timeout", connect_timeout), ("--lost-after", lost_after),
                            ("--speed-limit", speed_limit), ("--geofence-m", geofence or 1.0)):
            if not value > 0:
                raise typer.BadParameter(f"{name} must be > 0") from None
        exp = require_one_pair(resolve_experiment(experiment, None))
        addresses = {exp.uav.system_id: parse_link_address(uav), exp.ugv.system_id: parse_link_address(ugv)}
        options = FlyOptions(connect_timeout, 1.0, lost_after, geofence, speed_limit)
        target = out if out is not None else default_directory("", exp.name, f"-fly-{Path(controller).stem}")
        aborted: FlightAborted | None = None
        with output_directory(target, force, "run", warn_line) as run_dir:
            ports: dict[str, UdpPort] = {}
            try:
                by_system = {sid: ports.setdefault(str(a), UdpPort(a)) for sid, a in addresses.items()}
                (run_dir / "experiment.toml").write_text(to_toml(exp), encoding="utf-8")
                with TlogWriter(run_dir / "run.tlog") as tlog:
                    flight = Flight(exp, controller, by_system, options, tlog,
                                    lambda line: err_console.print(escape(line), soft_wrap=True))
                    try:
                        flight.fly()
                    except FlightAborted as exc:
                        aborted = exc
                flight.write_metrics(run_dir)
            finally:
                for port in ports.values():
                    port.close()
        if aborted is not None:
            raise aborted
        err_console.print(escape(f"landed at t = {flight.landing_s:.2f} s (vehicle time); run directory {target}"),
                          soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("fly")(fly_command)

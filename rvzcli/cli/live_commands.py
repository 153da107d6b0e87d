"""`rvz serve`, and the live side of `rvz simulate --link`: runs whose link reaches beyond the process."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape

from rvzcli.cli.common import (
    ForceOption,
    QuietOption,
    console,
    err_console,
    progress_bar,
    user_errors,
    warn_line,
)
from rvzcli.cli.run_commands import resolve_experiment
from rvzcli.control.choice import EXTERNAL
from rvzcli.core.errors import RvzError
from rvzcli.live.pacing import Pacing

if TYPE_CHECKING:
    from rich.table import Table

    from rvzcli.config.experiment import Experiment
    from rvzcli.engine.results import RunResult
    from rvzcli.live.transport import LiveOptions, LiveTransport

# The UDP link, the engine and the tables are imported when a command runs (see run_commands).

DEFAULT_SERVE_LINK = "udpin:127.0.0.1:14555"

LINK_HELP = ("UDP link, mavutil style: udpout:HOST:PORT sends to a ground station listening there "
             "(e.g. mavproxy.py --master=udpin:127.0.0.1:14550); udpin:HOST:PORT listens and answers whoever "
             "sends to it. A bare PORT means host 127.0.0.1.")
SPEED_HELP = ("Simulated seconds per wall-clock second when paced in real time (1 = real time); "
              "inf runs as fast as the machine goes.")
CONNECT_HELP = ("With udpin: seconds to wait for a first packet from a peer before giving up "
                "(in lock-step, also for the controller's first answer).")


class ServeController(StrEnum):
    EXTERNAL = EXTERNAL


class PacingChoice(StrEnum):
    LOCKSTEP = Pacing.LOCKSTEP.value
    REALTIME = Pacing.REALTIME.value


def _positive(name: str, value: float) -> float:
    if not value > 0:  # also refuses NaN
        raise RvzError(f"{name} must be > 0, got {value:g}")
    return value


class AutopilotChoice(StrEnum):
    FILE = "file"
    GENERIC = "generic"
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


def with_autopilot(exp: Experiment, autopilot: AutopilotChoice) -> Experiment:
    """Every vehicle of `exp` with `autopilot` (FILE: as the file says)."""
    if autopilot is AutopilotChoice.FILE:
        return exp
    keys: dict[str, object] = {}
    for kind, specs in (("uav", exp.uavs), ("ugv", exp.ugvs)):
        for i in range(len(specs)):
            keys[f"{kind}.autopilot" if len(specs) == 1 else f"{kind}.{i + 1}.autopilot"] = autopilot.value
    return exp.replace(keys)


def _vehicles(exp: Experiment) -> list[tuple[str, int, int]]:
    return [(kind, p, spec.system_id) for p, pair in enumerate(exp.pairs) for kind, spec in zip(("uav", "ugv"), pair,
                                                                                               strict=True)]


def run_over_link(
    exp: Experiment, choice: str, link: str | list[str], options: LiveOptions,
    out: Path | None, force: bool, quiet: bool,
) -> tuple[RunResult, LiveTransport, Path]:
    """Open the UDP link (or one endpoint per vehicle), wait for a peer if listening, then run. An
    existing run at `out` (with `force`) is replaced only once this run has finished: a link that
    cannot open or a peer that never comes leaves it as it was."""
    from rvzcli.core.interrupts import ending_signals
    from rvzcli.live.endpoints import open_link, split_links
    from rvzcli.live.transport import LiveTransport
    from rvzcli.live.udp import Direction
    from rvzcli.studies.runs import default_directory, execute_run, output_directory

    links = [link] if isinstance(link, str) else list(link)
    split_links(links)  # a bad spelling is refused before anything opens
    target = out if out is not None else default_directory("", exp.name, f"-{choice}")
    with ending_signals(), output_directory(target, force, "run", warn_line) as run_dir, \
            open_link(links, _vehicles(exp)) as port:
        address = port.address
        external = str(choice) == EXTERNAL
        transport = LiveTransport(exp, port, options, external)  # type: ignore[arg-type]
        transport.on_warning = warn_line
        who = "the external controller" if external else "a ground station"
        transport.wait_for_peer(lambda: err_console.print(escape(
            f"waiting up to {options.connect_timeout_s:g} s for {who} to send to {address} ..."), soft_wrap=True))
        if address.direction is Direction.OUT:
            err_console.print(escape(f"sending to {address} ({options.describe()})"), soft_wrap=True)
        with progress_bar(quiet) as bar:
            task = bar.add_task(escape(f"{exp.name} / {choice} over {address}"), total=exp.sim.duration_s,
                                sim_time="")
            result = execute_run(exp, choice, run_dir, lambda t, _total: bar.update(
                task, completed=t, sim_time=f"t = {t:6.1f} s"), transport)
    return result, transport, target


def live_summary(result: RunResult, transport: LiveTransport, run_dir: Path) -> Table:
    from rvzcli.reporting.tables import run_summary

    table = run_summary(result, run_dir)
    for label, value, unit in transport.summary_rows():
        table.add_row(label, value, unit)
    return table


def simulate_over_link(
    exp: Experiment, controller: str, link: str, speed: float, connect_timeout: float,
    out: Path | None, force: bool, quiet: bool,
) -> None:
    """`rvz simulate --link`: the usual run, streamed live to the UDP peers."""
    from rvzcli.live.transport import LiveOptions

    options = LiveOptions(Pacing.REALTIME, _positive("--speed", speed),
                          connect_timeout_s=_positive("--connect-timeout", connect_timeout))
    result, transport, run_dir = run_over_link(exp, controller, link, options, out, force, quiet)
    console.print(live_summary(result, transport, run_dir))


def serve_command(
    experiment: Annotated[Path | None, typer.Argument(
        help="Experiment TOML file (default: the paper's scenario 1). The external controller reads the "
             "same file.", show_default=False)] = None,
    controller: Annotated[ServeController, typer.Option(
        "--controller", "-c", help="Who commands the vehicles: external = a separate process over the link "
        "(e.g. experiments/external_consensus.py).")] = ServeController.EXTERNAL,
    link: Annotated[list[str] | None, typer.Option("--link", "-l", help=LINK_HELP + " Or one endpoint per vehicle, "
                    "as a SITL fleet has: --link uav=udpin:127.0.0.1:14541 --link ugv=udpin:127.0.0.1:14542 (uavN= / "
                    "ugvN= for pair N); each vehicle's packets then go only to its own endpoint's peers. "
                    f"Default: {DEFAULT_SERVE_LINK}.", show_default=False)] = None,
    autopilot: Annotated[AutopilotChoice, typer.Option(
        "--autopilot", help="Whose arming and flight modes every vehicle has (as [uav] / [ugv] autopilot): px4 "
        "follows setpoints only armed in OFFBOARD, ardupilot only armed in GUIDED; file: as the experiment "
        "says.")] = AutopilotChoice.FILE,
    mode: Annotated[PacingChoice, typer.Option(
        "--mode", "-m", help="lockstep: simulated time advances only once every vehicle's controller has "
        "answered the tick (deterministic); realtime: each tick lasts 1/rate_hz wall-clock seconds divided by "
        "--speed, and late answers are applied at the next tick.")] = PacingChoice.LOCKSTEP,
    speed: Annotated[float, typer.Option("--speed", help=SPEED_HELP + " In lock-step: the pace of the ticks run "
                                         "while a controller is lost.")] = 1.0,
    signing_key_file: Annotated[Path | None, typer.Option(
        "--signing-key-file", help="Obey only MAVLink 2 setpoints signed with this key: a file holding 64 hex "
        "digits, or a passphrase (its SHA-256 is the key, as MAVProxy's 'signing setup').",
        show_default=False)] = None,
    answer_timeout: Annotated[float, typer.Option(
        "--answer-timeout", help="Lock-step: wall-clock seconds without a tick's answer after which its controller "
        "counts as lost: the run goes on without it, paced to real time (x --speed), and the vehicle holds after "
        "\\[link] lost_link_timeout_s.")] = 2.0,
    retry_interval: Annotated[float, typer.Option(
        "--retry-interval", help="Lock-step: wall-clock seconds after which a tick's telemetry is sent again "
        "while its answers are missing (a lost packet costs about this much).")] = 0.01,
    lost_limit: Annotated[float, typer.Option(
        "--lost-limit", help="Lock-step: simulated seconds a lost controller may stay silent before the run "
        "ends (termination: controller lost).")] = 10.0,
    connect_timeout: Annotated[float, typer.Option("--connect-timeout", help=CONNECT_HELP)] = 60.0,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="Run directory. Default: a new telemetry_logs/<experiment>-external[-N].",
        show_default=False)] = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """Run the plants and obey setpoints from an external controller over UDP; writes the usual run directory."""
    with user_errors():
        from rvzcli.link.signing import load_signing_key
        from rvzcli.live.transport import LiveOptions

        if mode is PacingChoice.LOCKSTEP and speed == float("inf"):
            raise RvzError("--speed inf: a lost controller's ticks would run unpaced (lock-step paces them to "
                           "real time x --speed)")
        key = load_signing_key(signing_key_file) if signing_key_file is not None else None
        options = LiveOptions(Pacing(mode.value), _positive("--speed", speed),
                              _positive("--answer-timeout", answer_timeout),
                              _positive("--connect-timeout", connect_timeout), key,
                              _positive("--retry-interval", retry_interval), _positive("--lost-limit", lost_limit))
        exp = with_autopilot(resolve_experiment(experiment, None), autopilot)
        result, transport, run_dir = run_over_link(exp, EXTERNAL, link or [DEFAULT_SERVE_LINK], options,
                                                   out, force, quiet)
    console.print(live_summary(result, transport, run_dir))


def register(app: typer.Typer) -> None:
    app.command("serve")(serve_command)


__all__ = ["register", "simulate_over_link"]

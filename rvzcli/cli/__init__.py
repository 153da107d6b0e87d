"""The `rvz` command line: thin typer commands over plain functions.

Each command's module is imported when that command is used: `rvz simulate` imports
run_commands only, and `rvz --help` lists every command from `COMMANDS` (name, module, and the
one-line help, which a test checks is the first paragraph of the command's own help) without
importing any of them or building their options.
"""

from __future__ import annotations

import gc
import importlib
import sys
import types
from collections.abc import Iterator, Mapping
from typing import Any

import typer
from typer import _click as click  # typer's own copy of click: its commands, contexts and errors
from typer.core import TyperCommand, TyperGroup

COMMANDS: dict[str, tuple[str, str]] = {  # name -> (module in rvzcli.cli, one-line help), in --help's order
    # The help is the first paragraph of the command's docstring, line breaks included (typer keeps
    # them in the table): tests/test_startup.py checks each against the command's own.
    "simulate": ("run_commands", "Run one experiment: writes run.tlog, metrics.csv, timeseries.csv and "
                 "experiment.toml."),
    "compare": ("run_commands", "Run both controllers on the paper's scenarios; print Tables I and II beside rvz's "
                "numbers."),
    "serve": ("live_commands", "Run the plants and obey setpoints from an external controller over UDP; writes the "
              "usual run directory."),
    "fly": ("fly_commands", "Fly the rendezvous with an rvz controller over the vehicles' links: connect, check "
            "readiness, arm,\nstream setpoints, switch to OFFBOARD / GUIDED, land and disarm; writes run.tlog and "
            "metrics.csv."),
    "inspect": ("telemetry_commands", "Systems, message types with counts and mean rates, time span and (for an rvz "
                "run) the outcome."),
    "plot": ("telemetry_commands", "The paper's figures for one run, drawn from its tlog."),
    "replay": ("telemetry_commands", "Send a tlog's packets, paced by their timestamps, to a ground station; Ctrl-C "
               "stops."),
    "stability": ("design_commands", "Closed-loop poles of every controller's linear model: damping, time constants, "
                  "stability; and the\ndelay margin of every loop (the round-trip link delay it tolerates)."),
    "sweep": ("sweep_commands", "Run an experiment over a grid or random sample of key values; one row per run in "
              "sweep.csv."),
    "tradeoff": ("sweep_commands", "Landing time against effort across consensus pole placements and joint LQR "
                 "weights: the\nPareto front, with the file's gains placed on it (tradeoff.png, tradeoff.csv)."),
    "robustness": ("robustness_commands", "Monte Carlo robustness: draw keys from distributions, run joint and "
                   "consensus on every draw;\nsuccess rate and percentiles of landing time, landing error and least "
                   "clearance (robustness.csv,\nrobustness.png, sweep.csv)."),
    "bench": ("bench_commands", "Time full scenario-1 runs (with and without the tlog), a sweep on every core, and a "
              "profile."),
    "environments": ("environments_commands", "Success, deadlock and collision rates over generated obstacle fields "
                     "(forest at 0.1, 0.2 and\n0.3 trees/m^2, wall-with-gap, corridor), consensus and joint x "
                     "virtual_force, cbf and\nvirtual_force+cbf: runs.csv, rates.csv and figures."),
    "scale": ("scale_commands", "Fleets of N pairs in a generated formation, both controllers: landing time of the "
              "last UAV,\neffort per vehicle, least separation, the busiest MAVLink node's packets per tick, the "
              "link's\nbytes per second and wall time per simulated second; writes scale.csv and scale.png."),
    "keys": ("keys_commands", "Every experiment key: section, key, type, unit, default or required, meaning, paper "
             "equation."),
    "tune": ("design_commands", "Design controller gains: pole placement for the consensus controllers, LQR for the "
             "joint controller."),
}
"""Every command (a group, for `tune`), registered by its module's `register(app)`."""


def build_command(name: str) -> click.Command:
    """The click command `name`, built by typer from its module's registration (that module imported
    now), its values coerced without pydantic where typer's result needs none (rvzcli.cli.coercion)."""
    from rvzcli.cli import coercion

    command = _typer_command(name)
    coercion.install(command)
    return command


def _typer_command(name: str) -> click.Command:
    module = importlib.import_module(f"rvzcli.cli.{COMMANDS[name][0]}")
    registered = typer.Typer()
    module.register(registered)
    for info in registered.registered_commands:
        if info.name == name:
            return typer.main.get_command_from_info(info, pretty_exceptions_short=app.pretty_exceptions_short,
                                                    rich_markup_mode=app.rich_markup_mode)
    for group in registered.registered_groups:
        if group.name == name:
            return typer.main.get_group_from_info(group, pretty_exceptions_short=app.pretty_exceptions_short,
                                                  rich_markup_mode=app.rich_markup_mode,
                                                  suggest_commands=app.suggest_commands)
    raise LookupError(f"rvzcli.cli.{COMMANDS[name][0]} registers no command {name!r}")  # a broken COMMANDS


class _Commands(Mapping[str, click.Command]):
    """COMMANDS' names, each command built on first look-up (typer's group reads its `commands`)."""

    def __init__(self) -> None:
        self._built: dict[str, click.Command] = {}

    def __getitem__(self, name: str) -> click.Command:
        if name not in COMMANDS:
            raise KeyError(name)
        if name not in self._built:
            self._built[name] = build_command(name)
        return self._built[name]

    def __iter__(self) -> Iterator[str]:
        return iter(COMMANDS)

    def __len__(self) -> int:
        return len(COMMANDS)


class LazyGroup(TyperGroup):
    """rvz's top-level group: commands from `COMMANDS`, each imported when used; its help lists
    them from their one-line help alone. Usage errors are shown as one line (rvzcli.cli.common's
    display, installed into typer when the first one happens, so a run does not import typer's
    help formatting)."""

    def __init__(self, **attrs: Any) -> None:
        from rvzcli.cli import coercion

        super().__init__(**attrs)
        self.commands = _Commands()  # type: ignore[assignment]
        self._listing = False
        coercion.install(self, subcommands=False)  # (its own --help; each command when it is built)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        if self._listing:  # the help's table of commands: a name and a line each
            return TyperCommand(name=cmd_name, help=COMMANDS[cmd_name][1])
        return self.commands[cmd_name]

    def format_help(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        import_typer_help_formatting()
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False

    def make_context(self, *args: Any, **kwargs: Any) -> click.Context:
        try:
            return super().make_context(*args, **kwargs)
        except click.ClickException:
            _install_one_line_usage_errors()
            raise

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except click.ClickException:
            _install_one_line_usage_errors()
            raise


def _install_one_line_usage_errors() -> None:
    """Make typer show a usage error as one line (it calls `rich_utils.rich_format_error` for each)."""
    import_typer_help_formatting()
    from typer import rich_utils

    from rvzcli.cli.common import one_line_usage_error

    rich_utils.rich_format_error = one_line_usage_error


class _Markdown:
    """What typer.rich_utils calls `Markdown` when rvz imported it: rich's Markdown, imported when one
    is made (never, in rich markup mode)."""

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        from rich.markdown import Markdown

        return Markdown(*args, **kwargs)


def import_typer_help_formatting() -> None:
    """Import typer's help formatting (typer.rich_utils) without rich.markdown and markdown_it
    (40-55 ms), which it imports at its top for the "markdown" markup mode only; rvz's app uses
    "rich". While it imports, `rich.markdown` is a stand-in module whose `Markdown` imports the real
    one when called; the stand-in is removed at once, so any later `import rich.markdown` is rich's
    own. When typer.rich_utils or rich.markdown is already imported, nothing changes."""
    if "typer.rich_utils" in sys.modules or "rich.markdown" in sys.modules or app.rich_markup_mode == "markdown":
        return
    stand_in = types.ModuleType("rich.markdown", "rvz's stand-in while typer.rich_utils is imported")
    stand_in.Markdown = _Markdown  # type: ignore[attr-defined]
    sys.modules["rich.markdown"] = stand_in
    try:
        import typer.rich_utils  # noqa: F401
    finally:
        if sys.modules.get("rich.markdown") is stand_in:
            del sys.modules["rich.markdown"]


app = typer.Typer(
    name="rvz",
    cls=LazyGroup,
    help="Cooperative UAV-UGV rendezvous experiments over a MAVLink link "
         "(reproduces 'Cooperative Aerial-Ground Vehicle Rendezvous with Integrated Obstacle Avoidance').",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


@app.callback()
def _group() -> None:
    """(No options of its own: typer makes a group of an app with a callback; the commands come from COMMANDS.)"""


START_UP_GC_THRESHOLD = (50_000, 20, 10)
"""The cyclic garbage collector's thresholds in the `rvz` process (Python's are 700, 10, 10). Start-up
creates about a million long-lived objects (numba, numpy, typer); with the defaults the collector
walks them again and again while they are being made, 0.15-0.25 s of a short `rvz simulate`. Young
objects are still collected, every 50,000 allocations."""


def main() -> None:
    """The `rvz` program (and `python -m rvzcli`): the app, then a quick exit.

    The interpreter's own shutdown would take apart numba's and LLVM's hundreds of thousands of
    objects one by one (0.05-0.3 s of a short `rvz simulate`) only to exit. Once the command has
    finished (every file rvz writes is closed by then), the exit handlers run (`atexit`: logging,
    executors, temporary folders), stdout and stderr are flushed and the process exits with the
    command's code. While another non-daemon thread is still running, or when the command raised
    anything but SystemExit, the interpreter exits as usual."""
    gc.set_threshold(*START_UP_GC_THRESHOLD)
    try:
        app()
    except SystemExit as done:
        gc.freeze()  # (the exit handlers below need not walk the objects either)
        _exit_now(done)
        raise


def _exit_now(done: SystemExit) -> None:
    import atexit
    import os
    import sys
    import threading

    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        return
    code = done.code
    if code is not None and not isinstance(code, int):  # what sys.exit("message") does
        print(code, file=sys.stderr)
        code = 1
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: what the interpreter would ignore too
            pass
    os._exit(code or 0)


def command_names() -> tuple[str, ...]:
    """Every command's name (`rvz NAME`), in --help's order."""
    return tuple(COMMANDS)


__all__ = ["COMMANDS", "app", "command_names", "main"]

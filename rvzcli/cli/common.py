"""What every command shares: consoles, one-line errors, progress bars."""

from __future__ import annotations

import signal
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.markup import escape

from rvzcli.core.errors import RvzError

if TYPE_CHECKING:
    from rich.progress import Progress
    from typer._click import ClickException

console = Console(highlight=False, emoji=False)  # ":smile:" in a path is printed as written
err_console = Console(stderr=True, highlight=False, emoji=False)

# Options several commands share, spelt and explained once.
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")]
ForceOption = Annotated[bool, typer.Option(
    "--force", help="Allow --out to replace a directory that already holds a run or results.")]

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130


def fail(message: str, code: int = EXIT_USER_ERROR) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True)
    return typer.Exit(code)


def _one_line_warning(message: Warning | str, category: type[Warning], *_args: object, **_kwargs: object) -> None:
    """Warnings reach the user as one line on stderr, without Python's file:line prefix."""
    err_console.print(f"[yellow]warning:[/] {escape(str(message))}", soft_wrap=True)


def one_line_usage_error(error: ClickException) -> None:
    """A usage error found by typer/click (a value that is not a number, a missing argument, an
    unknown option) as one line, like rvz's own errors, instead of a framed panel (typer calls it:
    rvzcli.cli installs it as `typer.rich_utils.rich_format_error` when the first error happens)."""
    ctx = getattr(error, "ctx", None)
    hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
    message = " ".join(error.format_message().split())
    if not message:  # `rvz` (or a group) without arguments: click printed the help, there is no error to name
        return
    err_console.print(f"[bold red]error:[/] {escape(message)}{escape(hint)}", soft_wrap=True)


@contextmanager
def user_errors() -> Iterator[None]:
    """Turn rvz's own errors and Ctrl-C into one line on stderr and an exit code; Python warnings
    raised meanwhile are shown as one line each (the display is restored afterwards, so importing
    the CLI changes nothing for other code)."""
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning  # type: ignore[assignment]
            yield
    except RvzError as exc:
        raise fail(str(exc)) from None
    except KeyboardInterrupt as exc:  # Ctrl-C; in a live run also SIGTERM / SIGHUP (rvzcli.core.interrupts)
        name = getattr(exc, "signal_name", None)
        code = 128 + signal.Signals[name].value if name else EXIT_INTERRUPTED
        raise fail(f"interrupted{f' by {name}' if name else ''}; what was written is marked INCOMPLETE",
                   code) from None


def warn_line(message: str) -> None:
    """One warning line on stderr (markup in `message` is shown as written)."""
    err_console.print(f"[yellow]warning:[/] {escape(message)}", soft_wrap=True)


def progress_bar(quiet: bool) -> Progress:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[sim_time]}"),
        TimeElapsedColumn(), console=err_console, transient=True, disable=quiet,
    )

"""`rvz keys`: the reference of every experiment key, from the schema."""

from __future__ import annotations

from typing import Annotated

import typer

from rvzcli.cli.common import user_errors
from rvzcli.config.reference_format import ReferenceFormat


def keys_command(
    fmt: Annotated[ReferenceFormat, typer.Option(
        "--format", help="text for the terminal, markdown for docs/experiment-keys.md.")] = ReferenceFormat.TEXT,
    sections: Annotated[list[str] | None, typer.Option(
        "--section", help="Only this section (e.g. uav); repeat for several.", show_default=False)] = None,
) -> None:
    """Every experiment key: section, key, type, unit, default or required, meaning, paper equation."""
    with user_errors():
        from rvzcli.config.reference import render_reference

        text = render_reference(fmt, sections or ())
    typer.echo(text, nl=False)


def register(app: typer.Typer) -> None:
    app.command("keys")(keys_command)

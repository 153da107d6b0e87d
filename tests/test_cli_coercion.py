"""rvzcli.cli.coercion gives what typer's own coercion gives, value by value, errors included."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import pytest
import typer
from typer import _click as click

from rvzcli.cli import coercion


class Colour(StrEnum):
    RED = "red"
    GREEN = "2"


def _options(
    text: Annotated[str | None, typer.Option("--text")] = None,
    count: Annotated[int, typer.Option("--count", min=1)] = 3,
    ratio: Annotated[float | None, typer.Option("--ratio")] = None,
    colour: Annotated[Colour | None, typer.Option("--colour", case_sensitive=False)] = None,
    where: Annotated[Path | None, typer.Option("--where")] = None,
    existing: Annotated[Path | None, typer.Option("--existing", exists=True)] = None,
    folder: Annotated[Path | None, typer.Option("--folder", file_okay=False)] = None,
    file: Annotated[Path | None, typer.Option("--file", dir_okay=False, resolve_path=True)] = None,
    names: Annotated[list[str] | None, typer.Option("--name")] = None,
    flag: Annotated[bool, typer.Option("--flag")] = False,
) -> None:
    """Every kind of parameter rvz's commands have."""


def _params() -> tuple[Any, list[Any]]:
    app = typer.Typer()
    app.command()(_options)
    command = typer.main.get_command(app)
    ctx = click.Context(command)
    return ctx, command.get_params(ctx)


def _outcome(runtime: Any, value: Any, param: Any, ctx: Any) -> tuple[str, Any]:
    try:
        result = runtime.coerce(value, param=param, ctx=ctx)
    except Exception as exc:  # the error typer would show
        return "error", (type(exc).__name__, str(exc))
    return "value", (type(result), result)


@pytest.mark.skipif(coercion.build_runtime_param is None, reason="a typer without pydantic coercion")
def test_quick_coercion_is_typers_own_for_every_value(tmp_path: Path) -> None:
    a_file, a_folder = tmp_path / "f.txt", tmp_path / "d"
    a_file.write_text("x")
    a_folder.mkdir()
    values = [None, "", "abc", "red", "RED", "2", "Green", "7", "1.5", "-3", "0", "inf", "1_000", " 4 ", "-",
              str(a_file), str(a_folder), str(tmp_path / "missing"), str(tmp_path) + "//d/", "./x/../y", "~/z",
              ("a", "b"), 3, 2.5, True, Path("p")]
    values += [Colour.RED, Colour.GREEN]
    ctx, params = _params()
    answered = 0
    for param in params:
        for value in values:
            param._runtime_param = None
            quick = _outcome(coercion.QuickCoercion(param.type_descriptor), value, param, ctx)
            answered += param._runtime_param is None  # the quick path's own answer (no pydantic adapter built)
            param._runtime_param = None
            own = _outcome(coercion.build_runtime_param(param.type_descriptor), value, param, ctx)
            assert quick == own, (param.name, value)
    assert answered > 60  # missing values, strings, paths, choices


@pytest.mark.skipif(coercion.build_runtime_param is None, reason="a typer without pydantic coercion")
def test_a_command_line_of_paths_strings_and_choices_imports_no_pydantic(tmp_path: Path) -> None:
    import subprocess
    import sys

    code = ("import sys\nfrom typer.testing import CliRunner\nfrom rvzcli.cli import app\n"
            "for args in (['keys', '--format', 'markdown'], ['keys']):\n"
            "    r = CliRunner().invoke(app, args)\n"
            "    assert r.exit_code == 0, r.output\n"
            "print('pydantic' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                          cwd=tmp_path)
    assert done.stdout.splitlines()[-1] == "False"

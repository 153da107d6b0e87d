"""typer's coercion of option values without importing pydantic for the values that need none of it.

typer (0.29 and later) coerces every option and argument value, defaults and missing values
included, through a pydantic `TypeAdapter` it builds on first use: the first command line of a
process imports pydantic and builds one adapter per parameter, about 0.1 s of `rvz simulate`. For
the values most command lines hold, typer's own result needs no adapter:

- a missing value (None): typer returns None (or () for a parameter taking several values) before
  it looks at the adapter;
- a str for a `str` parameter: the adapter returns `str(value)`, the value itself;
- a str for a `Path` parameter: the adapter calls typer's `coerce_cli_path` with it, which converts
  it with pydantic's `Path` validator (`Path(value)`) and checks it (exists, file or directory,
  ...); here `coerce_cli_path` is given `Path(value)`;
- a str or a member (a default) for an Enum parameter: the adapter returns typer's
  `coerce_cli_choice(value, ...)`.

`QuickCoercion` answers those itself and hands every other value (numbers, lists, files, a
parser, a value typer's checks refuse: its error message is pydantic's) to typer's own coercion,
built then. It is installed on a command's parameters only where typer has the pieces named above
(`install`); with another typer, nothing changes. tests/test_cli_coercion.py compares it with typer's
own coercion value by value, errors included.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Any

try:
    from typer._coercion import build_runtime_param
    from typer._param_types import coerce_cli_choice, coerce_cli_path
except ImportError:  # another typer: its own coercion, untouched
    build_runtime_param = None  # type: ignore[assignment]


class _Refused(Exception):
    """A value the quick path does not answer: typer's own coercion does."""


class QuickCoercion:
    """A parameter's coercion (typer's `RuntimeParam.coerce`): the quick cases here, typer's own otherwise."""

    def __init__(self, descriptor: Any) -> None:
        self.descriptor = descriptor

    def coerce(self, value: Any, param: Any, ctx: Any) -> Any:
        multiple = param.multiple or param.nargs == -1
        if value is None:
            return () if multiple else None
        if not multiple and (type(value) is str or isinstance(value, Enum)):
            try:
                return self._quick(value, param, ctx)
            except _Refused:
                pass
            except Exception:  # typer's checks refused it: typer's own coercion says how
                pass
        own = build_runtime_param(self.descriptor)
        param._runtime_param = own  # later values go straight to it
        return own.coerce(value, param=param, ctx=ctx)

    def _quick(self, value: str | Enum, param: Any, ctx: Any) -> Any:
        d = self.descriptor
        info, annotation = d.parameter_info, d.annotation
        if d.file_annotation is not None or info.parser is not None:
            raise _Refused
        if isinstance(annotation, type) and issubclass(annotation, Enum):  # a str, or a member (a default)
            return coerce_cli_choice(value, choices=list(annotation), case_sensitive=info.case_sensitive, ctx=ctx)
        if type(value) is not str:
            raise _Refused
        if annotation is str:
            return value
        if isinstance(annotation, type) and issubclass(annotation, Path) and d.is_path:
            path_type = info.path_type or annotation
            if not (isinstance(path_type, type) and issubclass(path_type, Path)):
                raise _Refused
            return coerce_cli_path(path_type(value), info, path_type=path_type, param=param, ctx=ctx)
        raise _Refused


def install(command: Any, *, subcommands: bool = True) -> None:
    """QuickCoercion on every parameter of `command` (a click command built by typer; with
    `subcommands`, a group's commands too) that typer has not coerced yet, its --help included."""
    if build_runtime_param is None:
        return
    context = type(command).context_class(command, **command.context_settings)  # as make_context makes it
    for param in command.get_params(context):  # (with its --help, made and kept by the first call)
        if getattr(param, "_runtime_param", False) is None and hasattr(param, "type_descriptor"):
            param._runtime_param = QuickCoercion(param.type_descriptor)
    for sub in getattr(command, "commands", {}).values() if subcommands else ():
        install(sub)

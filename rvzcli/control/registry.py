"""Controllers by name: every file in rvzcli/control/plugins/ is one plug-in, registered under its
file name, and a path to a .py file names a researcher's own plug-in outside the package.

`names()` lists the built-in plug-ins without importing them, and without importing numba: the
plug-in interface (`rvzcli.control.base`, which compiles with numba) is imported by `get()` only, so
the CLI's --help stays fast.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import pkgutil
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rvzcli.control import plugins
from rvzcli.core.errors import RvzError

if TYPE_CHECKING:
    from rvzcli.control.base import ControllerPlugin


class ControllerError(RvzError):
    """An unknown controller name, or a plug-in file that does not define one properly."""


@functools.cache
def names() -> tuple[str, ...]:
    """The built-in plug-ins' names, sorted (their files in rvzcli/control/plugins/, read once)."""
    return tuple(sorted(m.name for m in pkgutil.iter_modules(plugins.__path__) if not m.name.startswith("_")))


def get(name: str) -> ControllerPlugin:
    """The plug-in `name` (a built-in's name, or a path to a .py file defining CONTROLLER)."""
    if name.endswith(".py"):
        return _from_file(Path(name))
    if name not in names():
        raise ControllerError(f"unknown controller {name!r}: expected one of {', '.join(names())} "
                              "or a path to a plug-in file (NAME.py)")
    module = importlib.import_module(f"{plugins.__name__}.{name}")
    return _checked(getattr(module, "CONTROLLER", None), f"rvzcli/control/plugins/{name}.py", name)


def _from_file(path: Path) -> ControllerPlugin:
    if not path.is_file():
        raise ControllerError(f"{path}: no such controller plug-in file")
    spec = importlib.util.spec_from_file_location(f"rvz_plugin_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise ControllerError(f"{path}: cannot be loaded as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # as an import would (dataclasses and pickling look it up there)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # the researcher's file: report it in one line
        del sys.modules[spec.name]
        raise ControllerError(f"{path}: {type(exc).__name__}: {exc}") from None
    return _checked(getattr(module, "CONTROLLER", None), str(path), None)


def _checked(plugin: object, where: str, expected_name: str | None) -> ControllerPlugin:
    from rvzcli.control.base import ControllerPlugin  # numba: only once a plug-in is wanted

    if not isinstance(plugin, ControllerPlugin):
        raise ControllerError(f"{where}: defines no CONTROLLER = ControllerPlugin(...)")
    if expected_name is not None and plugin.name != expected_name:
        raise ControllerError(f"{where}: CONTROLLER.name is {plugin.name!r}; a plug-in is named after its file")
    from rvzcli.control.base import GROUPS, PER

    for role in plugin.roles:
        if role.speaks_as not in ("joint", "uav", "ugv") or not role.commands \
                or not set(role.hears + role.commands) <= set(GROUPS) or role.per not in ("", *PER):
            raise ControllerError(f"{where}: role {role.name!r}: speaks_as is one of joint, uav, ugv; hears and "
                                  f"commands name groups of {', '.join(GROUPS)}; per is one of {', '.join(PER)}")
    return plugin

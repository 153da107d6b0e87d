"""rvz: cooperative UAV-UGV rendezvous experiments over a MAVLink link.

The public Python API (documented in `rvzcli.api` and the README, "Using rvz from Python"):
`load_experiment`, `Experiment` (and `.replace`), `simulate` -> `Run` (`Run.load`), `compare`,
`sweep`, `read_tlog`, `ned_to_paper`, `scenario_file`, `CONTROLLERS`, and the errors `RvzError`,
`ExperimentError`, `ApiError`. They are imported on first use, so `import rvzcli` stays light (no
numpy, pandas, numba, scipy or matplotlib until a name is used).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

COMPILED_LAYERS = ("core", "models", "onboard", "control", "link", "engine")  # what compiled code is made of


def _source_fingerprint(package: Path) -> str:
    """A digest of the path, size and modification time of every module of the compiled layers."""
    digest = hashlib.blake2b(digest_size=8)
    for layer in COMPILED_LAYERS:
        for folder, subfolders, files in os.walk(package / layer):
            subfolders[:] = sorted(d for d in subfolders if d != "__pycache__")
            for name in sorted(f for f in files if f.endswith(".py")):
                stat = os.stat(os.path.join(folder, name))
                digest.update(f"{folder}/{name}:{stat.st_size}:{stat.st_mtime_ns};".encode())
    return digest.hexdigest()


def _numba_cache_dir() -> str:
    """Where numba keeps rvz's compiled code: one folder per state of the sources.

    numba checks a cached function against its own file only; a compiled tick that inlined a rule
    from another file (an autopilot, a layout's column numbers) would be loaded stale after that file
    changed, and give other numbers without a word. Keyed by every module, the cache cannot be stale.
    """
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return str(base / "rvz" / "numba" / _source_fingerprint(Path(__file__).parent))


if "NUMBA_CACHE_DIR" not in os.environ:  # read by numba when it is first imported; a user's own choice stands
    try:
        os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
    except (OSError, RuntimeError):  # no home folder or an unreadable source: numba's own default
        pass

__version__ = "0.1.0"

if TYPE_CHECKING:
    from rvzcli.api import (
        CONTROLLERS,
        ApiError,
        Experiment,
        ExperimentError,
        Run,
        RvzError,
        compare,
        load_experiment,
        ned_to_paper,
        read_tlog,
        scenario_file,
        simulate,
        sweep,
    )

__all__ = ["CONTROLLERS", "ApiError", "Experiment", "ExperimentError", "Run", "RvzError", "__version__", "compare",
           "load_experiment", "ned_to_paper", "read_tlog", "scenario_file", "simulate", "sweep"]
_API_NAMES = frozenset(__all__) - {"__version__"}  # each is rvzcli.api's, imported on first use


def __getattr__(name: str) -> Any:
    if name in _API_NAMES:
        from rvzcli import api

        value = getattr(api, name)
        globals()[name] = value  # later look-ups skip this function
        return value
    raise AttributeError(f"module 'rvzcli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_API_NAMES})

"""rvz: cooperative UAV-UGV rendezvous experiments over a MAVLink link.

The public Python API (documented in `rvzcli.api` and the README, "Using rvz from Python"):
`load_experiment`, `Experiment` (and `.replace`), `simulate` -> `Run` (`Run.load`), `compare`,
`sweep`, `read_tlog`, `ned_to_paper`, `scenario_file`, `CONTROLLERS`, and the errors `RvzError`,
`ExperimentError`, `ApiError`. They are imported on first use, so `import rvzcli` stays light (no
numpy, pandas, numba, scipy or matplotlib until a name is used).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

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

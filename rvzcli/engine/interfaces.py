"""The engine's seams to the outside, light to import: a progress callback and the live transport."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from rvzcli.engine.loop import EngineRun
    from rvzcli.engine.metrics import Termination

ProgressCallback = Callable[[float, float], None]


class Transport(Protocol):
    """Carries a run's link beyond the process (rvzcli.live); without one the run is self-contained."""

    def start(self, run: EngineRun) -> None: ...

    def exchange(self, run: EngineRun, k: int, time_s: float) -> None:
        """After the vehicles' telemetry of tick k: forward it, pace, take in and answer what arrived."""

    def finish(self, run: EngineRun, time_s: float, termination: Termination) -> None: ...

    def abort(self, run: EngineRun, error: BaseException) -> None:
        """The run stops on `error` (a signal, a crash) after `start`: tell the peers."""



"""How a live run's ticks follow the wall clock (imports nothing, so the CLI's options stay light)."""

from __future__ import annotations

from enum import StrEnum


class Pacing(StrEnum):
    REALTIME = "realtime"
    LOCKSTEP = "lockstep"

"""The telemetry tools' option values, in a module that imports nothing (the CLI reads them for
--help without loading matplotlib or pymavlink)."""

from __future__ import annotations

from enum import StrEnum


class PlotFormat(StrEnum):
    PNG = "png"
    SVG = "svg"
    PDF = "pdf"


DEFAULT_REPLAY_TARGET = "udpout:127.0.0.1:14550"
"""Where `rvz replay` sends by default: UDP port 14550 on this machine, where ground stations listen."""

"""`rvz bench --engine`'s values, in a module that imports nothing (the CLI reads them for --help
without loading numba); rvzcli.studies.bench uses the same enum."""

from __future__ import annotations

from enum import StrEnum


class Engine(StrEnum):
    """Which engine to time: there is one; `auto` and `compiled` both name it (uncompiled: run rvz with
    NUMBA_DISABLE_JIT=1)."""

    AUTO = "auto"
    COMPILED = "compiled"

"""`rvz bench --engine`'s values, in a module that imports nothing (the CLI reads them for --help
without loading numba). The same values as `rvzcli.studies.bench.Engine`, which the command converts
to; bench.py can import this enum instead of defining its own."""

from __future__ import annotations

from enum import StrEnum


class Engine(StrEnum):
    """Which engine to time: there is one; `auto` and `compiled` both name it (uncompiled: run rvz with
    NUMBA_DISABLE_JIT=1)."""

    AUTO = "auto"
    COMPILED = "compiled"

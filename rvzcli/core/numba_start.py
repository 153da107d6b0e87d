"""numba's start-up without scipy.linalg and cffi: imported (for this side effect) before anything compiles.

The first function numba compiles or loads from its cache makes it import its implementations and
typing registries. Two of those imports cost a short `rvz simulate` a tenth of its start-up and
serve nothing rvz compiles:

- `numba.np.arraymath` probes for a BLAS by importing `scipy.linalg.cython_blas` (all of
  scipy.linalg, 0.1-0.25 s). Here it is imported once with that one module marked absent, so the
  probe answers "no BLAS" without importing scipy. The answer only makes np.correlate /
  np.convolve use numba's plain inner product (the same sums); np.dot and np.linalg import scipy
  themselves when a function that uses them compiles, so a plug-in using them still works.
- `numba.core.typing.cffi_utils` imports cffi and builds a `cffi.FFI()`, whose C parser (pycparser,
  its lexer tables built from regular expressions) takes 0.03-0.1 s. Here it is imported once with
  cffi marked absent, so numba's cffi support is off in rvz's processes (rvz compiles no cffi
  function; a plug-in calling one through cffi would not compile). cffi itself stays importable.

Each mark is removed at once; when the module is already imported (or numba's piece is), nothing
changes. tests/test_startup.py checks both: a run imports neither scipy.linalg nor cffi, and np.dot
still compiles.
"""

from __future__ import annotations

import importlib
import sys

ABSENT_WHILE_IMPORTING = (
    ("numba.np.arraymath", "scipy.linalg.cython_blas"),  # numba's piece, the module its import skips
    ("numba.core.typing.cffi_utils", "cffi"),
)


def import_without(piece: str, absent: str) -> None:
    """Import numba's `piece` with `absent` made to fail fast (`import` raises ImportError at once)."""
    if piece in sys.modules or absent in sys.modules:
        return
    sys.modules[absent] = None  # type: ignore[assignment]
    try:
        importlib.import_module(piece)
    finally:
        if absent in sys.modules and sys.modules[absent] is None:
            del sys.modules[absent]


def import_numba_lightly() -> None:
    for piece, absent in ABSENT_WHILE_IMPORTING:
        import_without(piece, absent)


import_numba_lightly()

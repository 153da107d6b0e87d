"""numba's start-up without scipy.linalg: imported (for this side effect) before anything compiles.

The first function numba compiles or loads from its cache makes it import its implementations,
among them `numba.np.arraymath`, which probes for a BLAS by importing `scipy.linalg.cython_blas`;
that import costs `rvz simulate` about a quarter of its start-up (0.1-0.25 s: all of scipy.linalg),
and the engine uses no BLAS. Here `numba.np.arraymath` is imported once with that one module
marked absent, so the probe answers "no BLAS" without importing scipy; the mark is removed at once.
The probe's answer only makes np.correlate / np.convolve use numba's plain inner product (the
same sums); np.dot and np.linalg import scipy themselves when a function that uses them compiles,
so a plug-in using them still works. When scipy.linalg is already imported nothing changes.
"""

from __future__ import annotations

import sys

BLAS_PROBE = "scipy.linalg.cython_blas"


def import_numba_without_blas_probe() -> None:
    """Import numba's array implementations with the BLAS probe's scipy import made to fail fast."""
    if "numba.np.arraymath" in sys.modules or BLAS_PROBE in sys.modules:
        return
    sys.modules[BLAS_PROBE] = None  # type: ignore[assignment]  # `import` raises ImportError at once
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        if BLAS_PROBE in sys.modules and sys.modules[BLAS_PROBE] is None:
            del sys.modules[BLAS_PROBE]


import_numba_without_blas_probe()

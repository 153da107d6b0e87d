"""Floating-point primitives the engine needs bit for bit as CPython computes them.

The engine is compiled with numba, whose `math.hypot` is libm's and whose `round` and `%` follow C
rather than Python. rvz's runs (and their golden tlogs) are defined by CPython's arithmetic, so the
few operations where the two differ are written here once:

- `norm3` / `hypot2`: CPython 3.10+'s `math.hypot` (also `math.dist`): its correctly rounded vector
  norm, not libm's hypot nor a plain square root. Compiled, a port of CPython's `vector_norm`;
  uncompiled (NUMBA_DISABLE_JIT=1), CPython's own `math.hypot`.
- `remainder`: `math.remainder` (IEEE remainder), `round_half_even`: Python's `round` of a float.

Everything else the engine computes with ordinary IEEE double arithmetic (numba keeps IEEE semantics
without fastmath), which CPython and numba share.
"""

from __future__ import annotations

import math

import numpy as np
from numba import config as numba_config
from numba import njit
from numba import types as nt

import rvzcli.core.numba_start  # noqa: F401  (before anything compiles: numba without scipy)

f8, i8 = nt.float64, nt.int64
COMPILED = not numba_config.DISABLE_JIT


@njit(cache=True, _nrt=False)
def remainder(x: float, y: float) -> float:
    """math.remainder for y > 0 (CPython's m_remainder, exact); x itself when |x| < pi <= y / 2."""
    if abs(x) < math.pi:
        return x
    if not math.isfinite(x):
        return math.nan
    absx, absy = abs(x), abs(y)
    m = np.fmod(absx, absy)
    c = absy - m
    if m < c:
        r = m
    elif m > c:
        r = -c
    else:
        r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
    return math.copysign(1.0, x) * r


@njit(cache=True, _nrt=False)
def round_half_even(x: float) -> int:
    """Python's round(x) for a finite float: the nearest integer, ties to even."""
    return int(np.rint(x))


if COMPILED:
    from llvmlite import ir
    from numba.extending import intrinsic

    @intrinsic
    def _fma(typingctx, x, y, z):  # type: ignore[no-untyped-def]
        """x * y + z with one rounding (LLVM's fma)."""
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            d = ir.DoubleType()
            fma = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
            return builder.call(fma, args)
        return nt.float64(nt.float64, nt.float64, nt.float64), codegen

    @intrinsic
    def _float_bits(typingctx, x):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], ir.IntType(64))
        return nt.int64(nt.float64), codegen

    @intrinsic
    def _bits_float(typingctx, bits):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], ir.DoubleType())
        return nt.float64(nt.int64), codegen

    @njit(cache=True, _nrt=False)
    def _exact_product(x: float, y: float) -> tuple[float, float]:
        """x * y and its rounding error, exactly (CPython's dl_mul)."""
        z = x * y
        return z, _fma(x, y, -z)

    @njit(cache=True, _nrt=False)
    def _frexp_scale(big: float) -> float:
        """ldexp(1.0, -e) for e = frexp(big)[1] (big > 0 finite)."""
        biased = (_float_bits(big) >> 52) & 0x7FF
        if 1 <= biased <= 2044:
            return _bits_float((2045 - biased) << 52)
        _, max_e = math.frexp(big)
        return math.ldexp(1.0, -max_e)

    DBL_MIN = 2.2250738585072014e-308

    @njit(cache=True, _nrt=False)
    def _scaled_norm(a: float, b: float, c: float, big: float) -> float:
        """CPython's vector_norm for finite a, b, c >= 0 whose largest, big, is normal and non-zero."""
        scale = _frexp_scale(big)
        csum, frac1, frac2 = 1.0, 0.0, 0.0
        for v in (a, b, c):
            hi, lo = _exact_product(v * scale, v * scale)
            total = csum + hi
            frac2 += (csum - total) + hi
            csum = total
            frac1 += lo
        h = math.sqrt(csum - 1.0 + (frac1 + frac2))
        hi, lo = _exact_product(-h, h)
        total = csum + hi
        frac2 += (csum - total) + hi
        csum = total
        frac1 += lo
        x = csum - 1.0 + (frac1 + frac2)
        h += x / (2.0 * h)  # CPython's differential correction
        return h / scale

    @njit(cache=True, _nrt=False)
    def norm3(x: float, y: float, z: float) -> float:
        """math.hypot(x, y, z) as CPython computes it (math.dist's norm too)."""
        a, b, c = abs(x), abs(y), abs(z)
        if math.isinf(a) or math.isinf(b) or math.isinf(c):
            return math.inf
        if math.isnan(a) or math.isnan(b) or math.isnan(c):
            return math.nan
        big = max(a, max(b, c))
        if big == 0.0:
            return big
        if big < 2.0 ** -1024:
            return DBL_MIN * _scaled_norm(a / DBL_MIN, b / DBL_MIN, c / DBL_MIN, big / DBL_MIN)
        return _scaled_norm(a, b, c, big)
else:  # uncompiled: CPython's own norm is the reference the compiled port mirrors
    def norm3(x: float, y: float, z: float) -> float:
        """math.hypot(x, y, z)."""
        return math.hypot(x, y, z)


@njit(cache=True, _nrt=False)
def norm3_lower(x: float, y: float, z: float) -> float:
    """A lower bound of norm3(x, y, z) at a fraction of its cost: the plain square root is within 3 ulp
    of the exact norm, so 1e-13 less is never above it. For ruling out, before the exact distance,
    cases where that distance cannot matter."""
    return math.sqrt(x * x + y * y + z * z) * (1.0 - 1e-13)


@njit(cache=True, _nrt=False)
def hypot2(x: float, y: float) -> float:
    """math.hypot(x, y) as CPython computes it (a zero third term adds nothing)."""
    return norm3(x, y, 0.0)

"""The one random number generator of a run: counter-based, compiled, and exact without numba.

A draw is a pure function of (key, counter, slot): `uniform(key, counter, slot)` hashes the three with
Wellons' `lowbias32` integer hash (two rounds per 32-bit word, two words per double, 53 random bits),
and `normal` is Box-Muller on two such uniforms (the cosine branch). There is no hidden state: the
engine keeps each stream's key in the world's integer arrays and uses the tick (or plant step) number
as the counter, so a draw does not depend on what else was drawn before it, and the same `[sim] seed`
gives the same numbers in the compiled engine and under NUMBA_DISABLE_JIT=1 (every product below stays
under 2^63: 32-bit words times 16-bit halves of the constants, so nothing overflows a signed 64-bit
integer in numba or in numpy).
"""

from __future__ import annotations

import math

from numba import njit

M32 = 0xFFFFFFFF
TWO_53 = 9007199254740992.0
TAU = 2.0 * math.pi


@njit(cache=True, _nrt=False)
def mul32(x: int, c: int) -> int:
    """(x * c) mod 2^32 for 32-bit x and c, without a product above 2^48."""
    return (x * (c & 0xFFFF) + (((x * (c >> 16)) & 0xFFFF) << 16)) & M32


@njit(cache=True, _nrt=False)
def lowbias32(x: int) -> int:
    """Chris Wellons' lowbias32 (hash-prospector, 2018): a 32-bit integer hash with bias 0.17."""
    x &= M32
    x ^= x >> 16
    x = mul32(x, 0x7FEB352D)
    x ^= x >> 15
    x = mul32(x, 0x846CA68B)
    x ^= x >> 16
    return x


@njit(cache=True, _nrt=False)
def word(key: int, counter: int, slot: int) -> int:
    """A 32-bit random word of stream `key` (any int64 >= 0), draw `counter` (>= 0), `slot` (0..2^16)."""
    h = lowbias32((counter & M32) ^ (key & M32))
    h = lowbias32(h ^ ((key >> 32) & M32) ^ ((counter >> 32) & M32))
    return lowbias32(h ^ lowbias32(slot + 0x632BE5AB))


@njit(cache=True, _nrt=False)
def uniform(key: int, counter: int, slot: int) -> float:
    """A uniform double in (0, 1) (never 0 or 1): 27 + 26 random bits, centred on its grid cell."""
    a = word(key, counter, 2 * slot) >> 5
    b = word(key, counter, 2 * slot + 1) >> 6
    return (a * 67108864.0 + b + 0.5) / TWO_53


@njit(cache=True, _nrt=False)
def normal(key: int, counter: int, slot: int) -> float:
    """A standard normal deviate (Box-Muller: sqrt(-2 ln u1) cos(2 pi u2)); uses slots 2 slot, 2 slot + 1."""
    u1 = uniform(key, counter, 2 * slot)
    u2 = uniform(key, counter, 2 * slot + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(TAU * u2)


def stream_key(seed: int, stream: int) -> int:
    """The key of stream number `stream` (a vehicle's sensors, the wind) of a run seeded `seed` (>= 0):
    62 bits, so every key is a non-negative int64."""
    low = lowbias32(lowbias32(seed & M32) ^ lowbias32(stream * 2 + 1))
    high = lowbias32(lowbias32((seed >> 32) & M32) ^ lowbias32(stream * 2 + 2) ^ low)
    return ((high & 0x3FFFFFFF) << 32) | low

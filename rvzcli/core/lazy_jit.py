"""Entry points typed when first called from Python, not when their module is imported.

`njit(signature)` compiles, or loads from numba's cache, at decoration: importing a module with such
an entry point costs its cache load (10-40 ms each) even in a process that never calls it from
Python. An entry point decorated `njit(cache=True)` without a signature and called through
`typed(dispatcher, signature)` gets the same compiled code (numba's cache keys it by the same
signature) when it is first wanted; as with an explicit signature, no other signature is compiled
for it afterwards (an argument that converts, like a compiled function for a FunctionType, is
converted). Compiled callers are unaffected: numba types a call from compiled code by the
arguments it passes.
"""

from __future__ import annotations

from typing import Any, TypeVar

D = TypeVar("D")

_TYPED: set[int] = set()  # id() of every dispatcher typed here (dispatchers live as long as their module)


def typed(dispatcher: D, signature: Any) -> D:
    """`dispatcher` compiled (or loaded from the cache) for `signature`, then closed to other
    signatures, as `njit(signature)` leaves it; later calls return it at once."""
    if id(dispatcher) not in _TYPED and hasattr(dispatcher, "disable_compile"):  # (NUMBA_DISABLE_JIT: a function)
        dispatcher.compile(signature)  # type: ignore[attr-defined]  # returns at once when already compiled
        dispatcher.disable_compile()  # type: ignore[attr-defined]
        _TYPED.add(id(dispatcher))
    return dispatcher

"""Named array layouts, declared once: an IntEnum whose members are the offsets of the named fields.

numba treats IntEnum members as compile-time integer constants, so `p[QuadrotorParams.mass]` costs
what `p[0]` costs, and no offset is ever written by hand.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum


def layout(name: str, fields: Sequence[str], start: int = 0) -> type[IntEnum]:
    """An IntEnum `name` numbering `fields` from `start` (so one layout can follow another)."""
    return IntEnum(name, [(field, start + i) for i, field in enumerate(fields)])  # type: ignore[return-value]


def end(fields: type[IntEnum]) -> int:
    """The first offset after the layout (its size when it starts at 0)."""
    return max(member.value for member in fields) + 1

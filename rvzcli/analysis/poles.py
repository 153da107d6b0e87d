"""Pole placement for the consensus controllers on eq. (23), and how closed-loop poles are described.

Per horizontal axis the consensus closed loop (eq. 22) has the characteristic polynomial (eq. 23)

    s^3 + (K1 + K2 + K4) s^2 + (K3 + K2 K4 + K4 K1) s + K2 K3 = s^3 + c2 s^2 + c1 s + c0.

Four gains, three coefficients: with K4 fixed (as the paper does) the match has the closed form
K3 = c1 - K4 (c2 - K4), K2 = c0 / K3, K1 = c2 - K4 - K2. Positive gains make every coefficient
positive and c2 c1 - c0 = (K1 + K2 + K4)(K3 + K4 (K1 + K2)) - K2 K3 > 0, so by Routh-Hurwitz every
placement rvz accepts is stable; poles outside the open left half-plane are refused up front.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rvzcli.control.gains import ConsensusGains
from rvzcli.core.errors import RvzError

# Relative tolerance for "this imaginary part / gain is zero" (the numbers are O(0.01..1)).
_TOLERANCE = 1e-9


class PolePlacementError(RvzError):
    """Poles that the consensus structure of eq. (23) cannot realise; the message says why."""


def format_pole(pole: complex, digits: int = 5) -> str:
    if pole.imag == 0.0:
        return f"{pole.real:.{digits}g}"
    return f"{pole.real:.{digits}g}{pole.imag:+.{digits}g}j"


def poles_text(poles: Sequence[complex], digits: int = 4) -> str:
    """Compact: `-0.02966, -0.1172±0.1792j` (a conjugate pair written once)."""
    parts, skip = [], False
    ordered = sorted_poles(poles)
    for p, nxt in zip(ordered, (*ordered[1:], None), strict=True):
        if skip:
            skip = False
            continue
        if p.imag > 0 and nxt is not None and nxt == p.conjugate():
            parts.append(f"{p.real:.{digits}g}±{p.imag:.{digits}g}j")
            skip = True
        else:
            parts.append(format_pole(p, digits))
    return ", ".join(parts)


def sorted_poles(poles: Sequence[complex]) -> tuple[complex, ...]:
    """Slowest (closest to the imaginary axis) first; a conjugate pair with + before -."""
    return tuple(sorted((complex(p) for p in poles), key=lambda p: (-p.real, -p.imag)))


@dataclass(frozen=True, slots=True)
class PoleInfo:
    """One closed-loop pole [1/s] and what it means for the response."""

    pole: complex

    @property
    def natural_frequency_rad_s(self) -> float:
        return abs(self.pole)

    @property
    def damping_ratio(self) -> float:
        """-Re(p) / |p|: 1 for a stable real pole, below 1 for an oscillating pair, < 0 if unstable."""
        magnitude = abs(self.pole)
        return -self.pole.real / magnitude if magnitude > 0 else math.nan

    @property
    def time_constant_s(self) -> float:
        """-1 / Re(p): the envelope decays by e in this time (inf when it does not decay)."""
        return -1.0 / self.pole.real if self.pole.real < 0 else math.inf


def parse_poles(text: str) -> tuple[complex, ...]:
    """`-0.1+0.2j,-0.1-0.2j,-0.03` -> poles [1/s]."""
    poles = []
    for item in (t.strip() for t in text.split(",")):
        try:
            pole = complex(item.replace(" ", ""))
        except ValueError:
            raise PolePlacementError(f"cannot read the pole {item!r}: write a real pole as -0.03 and a "
                                     "complex one as -0.1+0.2j") from None
        if not (math.isfinite(pole.real) and math.isfinite(pole.imag)):
            raise PolePlacementError(f"the pole {item!r} is not finite")
        poles.append(pole)
    return tuple(poles)


def _unpaired(poles: Sequence[complex]) -> complex | None:
    """A complex pole without its conjugate among the others, if there is one."""
    remaining = list(poles)
    while remaining:
        p = remaining.pop()
        scale = max(abs(p), 1e-300)
        if abs(p.imag) <= _TOLERANCE * scale:
            continue
        partner = next((q for q in remaining if abs(q - p.conjugate()) <= _TOLERANCE * scale), None)
        if partner is None:
            return p
        remaining.remove(partner)
    return None


def characteristic_coefficients(poles: Sequence[complex]) -> tuple[float, float, float]:
    """(c2, c1, c0) of the monic cubic (s - p1)(s - p2)(s - p3)."""
    coefficients = np.poly(np.asarray(poles, complex))
    return float(coefficients[1].real), float(coefficients[2].real), float(coefficients[3].real)


def place_consensus_poles(poles: Sequence[complex], k4: float) -> ConsensusGains:
    """K1, K2, K3 that give eq. (22) the poles `poles` with K4 fixed; refuses what it cannot realise."""
    if len(poles) != 3:
        raise PolePlacementError(f"eq. (23) is a cubic: give exactly 3 poles, got {len(poles)}")
    if not (math.isfinite(k4) and k4 > 0):
        raise PolePlacementError(f"K4 must be a finite number > 0, got {k4:g}")
    for p in poles:
        if p.real >= 0:
            raise PolePlacementError(
                f"the pole {format_pole(p)} is not in the open left half-plane: eq. (22) with positive "
                "gains is always stable, so no gains place it")
    lonely = _unpaired(poles)
    if lonely is not None:
        raise PolePlacementError(
            f"the pole {format_pole(lonely)} has no conjugate partner {format_pole(lonely.conjugate())}: "
            "eq. (23) has real coefficients, so complex poles come in conjugate pairs")
    c2, c1, c0 = characteristic_coefficients(poles)
    if not all(math.isfinite(c) for c in (c2, c1, c0, k4 * (c2 - k4))):
        raise PolePlacementError("these poles are too far from 0: the coefficients of eq. (23) overflow "
                                 "(use poles of at most about 1e100 1/s)")
    k3 = c1 - k4 * (c2 - k4)
    scale = max(abs(c1), k4 * abs(c2 - k4), 1e-300)
    if abs(k3) <= _TOLERANCE * scale:
        raise PolePlacementError(
            f"with K4 = {k4:g} these poles need K3 = c1 - K4 (c2 - K4) = 0, and then c0 = K2 K3 = 0 for "
            f"every K2: the structure of eq. (23) cannot reach c0 = {c0:.6g}; choose another K4")
    if k3 < 0:
        raise PolePlacementError(
            f"with K4 = {k4:g} these poles need K3 = c1 - K4 (c2 - K4) = {k3:.6g}, a negative gain "
            f"(c2 = {c2:.6g}, c1 = {c1:.6g}); choose another K4 or other poles")
    k2 = c0 / k3
    k1 = c2 - k4 - k2
    if k1 <= _TOLERANCE * max(c2, 1e-300):
        raise PolePlacementError(
            f"with K4 = {k4:g} these poles need K1 = c2 - K4 - K2 = {k1:.6g}, not a positive gain "
            f"(the poles' sum c2 = {c2:.6g} must exceed K4 + K2 = {k4 + k2:.6g}); choose a smaller K4 "
            "or faster poles")
    return ConsensusGains(k1, k2, k3, k4)


def consensus_poles(gains: ConsensusGains) -> tuple[complex, ...]:
    """The roots of eq. (23) for these gains."""
    g = gains
    roots = np.roots([1.0, g.k1 + g.k2 + g.k4, g.k3 + g.k2 * g.k4 + g.k4 * g.k1, g.k2 * g.k3])
    return sorted_poles(roots)

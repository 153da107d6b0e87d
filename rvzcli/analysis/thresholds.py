"""Named thresholds of the stability report, in a module that imports nothing (the CLI shows them
as defaults in --help without loading numpy or scipy)."""

from __future__ import annotations

BARELY_STABLE_RATE_1_S = 0.005
"""A loop is 'barely stable' when its slowest pole's real part lies in (-0.005, 0) 1/s."""

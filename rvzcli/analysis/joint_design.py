"""The LQR design of the joint controller's K_jc (eq. 13) and its closed-loop poles.

Per axis the joint plant is d/dt [e, xdot_a] = A [e, xdot_a] + B [v_g, v_a] (rvzcli/control/joint.py).
Without the extension, u = -K_jc x gives the 2x2 loop A - B K_jc. With it, the UGV also receives
K_r (x_r - x_g) (eq. 14), which adds e_r = x_r - x_g as a third state (rvzcli/linear.py joint_loop).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rvzcli.analysis.linear import joint_loop
from rvzcli.analysis.poles import sorted_poles
from rvzcli.control.gains import JOINT_A, JOINT_B, Gain2x2, lqr_gain
from rvzcli.core.errors import RvzError


class JointDesignError(RvzError):
    """Weights the LQR design cannot use; the message says why."""


@dataclass(frozen=True, slots=True)
class JointDesign:
    q: tuple[float, float]
    r: tuple[float, float]
    k_r: float
    gain: Gain2x2
    poles_without_k_r: tuple[complex, ...]  # the 2x2 loop A - B K_jc [1/s]
    poles_with_k_r: tuple[complex, ...]     # the 3x3 loop of eq. (13)-(14) [1/s]


def parse_weights(text: str, name: str) -> tuple[float, float]:
    """`1,63.5` -> (1.0, 63.5): the diagonal of Q or R, both entries finite and > 0."""
    try:
        values = tuple(float(t) for t in text.split(","))
    except ValueError:
        raise JointDesignError(f"--{name}: cannot read {text!r}: give two numbers, e.g. 1,1") from None
    if len(values) != 2:
        raise JointDesignError(f"--{name}: give the two diagonal entries of {name.upper()} (one per "
                               f"{'state e, xdot_a' if name == 'q' else 'input v_g, v_a'}), got {len(values)}")
    if not all(math.isfinite(v) and v > 0 for v in values):
        what = "Q must make the plant detectable" if name == "q" else "R must be positive definite"
        raise JointDesignError(f"--{name}: every entry must be finite and > 0 ({what}), got {text}")
    return values  # type: ignore[return-value]


def design_joint(q: Sequence[float], r: Sequence[float], k_r: float) -> JointDesign:
    if not (math.isfinite(k_r) and k_r >= 0):
        raise JointDesignError(f"K_r must be a finite number >= 0, got {k_r:g}")
    gain = lqr_gain(q, r)
    k = np.array(gain)
    without = np.linalg.eigvals(JOINT_A - JOINT_B @ k)
    return JointDesign((float(q[0]), float(q[1])), (float(r[0]), float(r[1])), k_r, gain,
                       sorted_poles(without), sorted_poles(joint_loop(gain, k_r).poles))

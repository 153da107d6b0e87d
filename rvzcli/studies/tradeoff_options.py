"""The trade-off's option types and defaults, in a module that imports nothing heavy (the CLI
shows the defaults in --help without loading numpy or scipy)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class EffortKind(StrEnum):
    TOTAL = "total"            # effort_ugv_total + effort_uav_total: applied commands u + u_oa
    CONTROLLER = "controller"  # effort_ugv_controller + effort_uav_controller: controller terms only


@dataclass(frozen=True, slots=True)
class ConsensusFamily:
    """Where the consensus designs are drawn, relative to the file's own poles."""

    count: int = 200
    seed: int = 0
    pair_speed: tuple[float, float] = (0.5, 2.0)    # a: factor on the pair's natural frequency
    pair_damping: tuple[float, float] = (0.3, 1.0)  # zeta of the pair
    real_speed: tuple[float, float] = (0.5, 3.0)    # b: factor on the real pole


@dataclass(frozen=True, slots=True)
class JointFamily:
    """The LQR weight grid, relative to the file's R."""

    rho_points: int = 7
    rho_range: tuple[float, float] = (0.1, 10.0)    # overall factor on R (smaller: faster, more effort)
    split_points: int = 5
    split_range: tuple[float, float] = (0.25, 4.0)  # extra factor on R's UAV entry


DEFAULT_CONSENSUS = ConsensusFamily()
DEFAULT_JOINT = JointFamily()

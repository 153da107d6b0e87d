"""The paper's published results (MATLAB), Tables I and II, for comparison with rvz."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PaperResult:
    landing_time_s: float
    effort_ugv: float
    effort_uav: float


# (scenario, controller) -> Table I (scenario 1) / Table II (scenario 2)
PAPER_RESULTS: dict[tuple[int, str], PaperResult] = {
    (1, "joint"): PaperResult(159.72, 0.9680, 0.9797),
    (1, "consensus"): PaperResult(159.88, 0.6138, 1.0767),
    (2, "joint"): PaperResult(170.84, 0.9687, 0.9908),
    (2, "consensus"): PaperResult(176.19, 0.6121, 1.0982),
}

TABLE_NAMES = {1: "TABLE I: Scenario 1 Performance Metrics (two obstacles)",
               2: "TABLE II: Scenario 2 Performance Metrics (three obstacles)"}

# Which paper numbers rvz's open parameters were fitted to (scripts/calibrate.py); every other
# number in the comparison is a prediction.
CALIBRATED: dict[tuple[int, str, str], str] = {
    (1, "consensus", "landing_time_s"): "[descent] trigger_distance_m",
    (1, "joint", "landing_time_s"): "[joint] lqr_r (scale rho)",
    (2, "consensus", "landing_time_s"): "third obstacle height",
}

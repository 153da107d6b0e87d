"""The altitude PD of Sec. III-B/C: hold the cruise altitude, descend once the vehicles are close.

v_z = kp (z_ref - z) - kd zdot, with z_ref the altitude of the UAV's first report (cruise) until the
horizontal UAV-UGV distance first falls below `trigger_distance_m`, then the landing altitude. The
trigger latches: a later excursion does not stop the descent (as a real landing sequence).
"""

from __future__ import annotations

from dataclasses import dataclass

from rvzcli.core.signals import Telemetry


@dataclass(frozen=True, slots=True)
class DescentParams:
    kp_1_s2: float
    kd_1_s: float
    trigger_distance_m: float
    landing_altitude_m: float


class Descent:
    def __init__(self, params: DescentParams) -> None:
        self.params = params
        self.cruise_altitude_m: float | None = None
        self.started_s: float | None = None

    def vertical_acceleration(self, time_s: float, own: Telemetry, separation_m: float) -> float:
        z, zdot = own.position_m[2], own.velocity_m_s[2]
        if self.cruise_altitude_m is None:
            self.cruise_altitude_m = z
        if self.started_s is None and separation_m < self.params.trigger_distance_m:
            self.started_s = time_s
        target = self.params.landing_altitude_m if self.started_s is not None else self.cruise_altitude_m
        return self.params.kp_1_s2 * (target - z) - self.params.kd_1_s * zdot

"""The altitude PD of Sec. III-B/C: hold the cruise altitude, descend once the vehicles are close.

v_z = kp (z_ref - z) - kd zdot, with z_ref the altitude of the UAV's first report (cruise) until the
horizontal UAV-UGV distance first falls below `trigger_distance_m`, then the landing altitude. The
trigger latches: a later excursion does not stop the descent (as a real landing sequence).
Its state lives in the controller's memory row (`Memory`, NaN until set).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import types as nt

from rvzcli.core.layout import end, layout

Memory = layout("DescentMemory", ["cruise_altitude_m", "started_s"])
MEMORY_SIZE = end(Memory)

f8 = nt.float64


@njit(cache=True, _nrt=False)
def vertical_acceleration(time_s: float, z: float, zdot: float, separation_m: float, memory: np.ndarray,
                          kp: float, kd: float, trigger_distance_m: float, landing_altitude_m: float) -> float:
    """v_z for the UAV at altitude z [m] climbing at zdot [m/s], separation_m from its UGV."""
    if math.isnan(memory[Memory.cruise_altitude_m]):
        memory[Memory.cruise_altitude_m] = z
    if math.isnan(memory[Memory.started_s]) and separation_m < trigger_distance_m:
        memory[Memory.started_s] = time_s
    started = not math.isnan(memory[Memory.started_s])
    target = landing_altitude_m if started else memory[Memory.cruise_altitude_m]
    return kp * (target - z) - kd * zdot

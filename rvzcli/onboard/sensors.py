"""What a vehicle's sensors report: LOCAL_POSITION_NED (and GLOBAL_POSITION_INT, the same estimate)
carry truth + bias + white noise, per axis in the paper frame.

Every tick each axis's bias takes a random-walk step b += s sqrt(tick_s) z (s the walk intensity,
[sim] seed's stream of that vehicle, z standard normal), then the report is truth + b + sigma z'.
The bias starts at 0. A draw is a pure function of (the vehicle's key, the tick's time_boot_ms,
the slot), so the noise on one axis does not change when another's is switched on (rvzcli.core.rng).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rvzcli.core import rng
from rvzcli.onboard.state import SENSORS_SIZE, Sensors, VehicleFloats, VehicleInts

BIAS = VehicleFloats.bias_x
REPORTED = VehicleFloats.reported_x


def params_row(position_noise_m: tuple[float, float, float], velocity_noise_m_s: tuple[float, float, float],
               position_walk: float, velocity_walk: float, tick_s: float) -> np.ndarray:
    row = np.zeros(SENSORS_SIZE)
    row[:3], row[3:6] = position_noise_m, velocity_noise_m_s
    row[Sensors.position_walk_m_sqrt_s], row[Sensors.velocity_walk_m_s_sqrt_s] = position_walk, velocity_walk
    row[Sensors.tick_s] = tick_s
    return row


@njit(cache=True, _nrt=False)
def measure(vf: np.ndarray, vi: np.ndarray, p: np.ndarray, counter: int, px: float, py: float, pz: float,
            vx: float, vy: float, vz: float) -> tuple:
    """The reported position and velocity (paper frame) for the true ones; advances the vehicle's bias
    (vf) and keeps the report in vf's reported_* columns."""
    key = vi[VehicleInts.sensor_key]
    root = math.sqrt(p[Sensors.tick_s])
    for i in range(6):
        walk = p[Sensors.position_walk_m_sqrt_s] if i < 3 else p[Sensors.velocity_walk_m_s_sqrt_s]
        if walk != 0.0:
            vf[BIAS + i] += walk * root * rng.normal(key, counter, i)
        noise = p[Sensors.position_noise_x_m + i]
        vf[REPORTED + i] = vf[BIAS + i] + (noise * rng.normal(key, counter, 6 + i) if noise != 0.0 else 0.0)
    truth = (px, py, pz, vx, vy, vz)
    for i in range(6):
        vf[REPORTED + i] += truth[i]
    return vf[REPORTED], vf[REPORTED + 1], vf[REPORTED + 2], vf[REPORTED + 3], vf[REPORTED + 4], vf[REPORTED + 5]

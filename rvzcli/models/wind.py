"""Wind, compiled: the Dryden filters' steps (designed in rvzcli.models.dryden) and the air's velocity
(a steady vector plus the gusts) the UAV's drag acts on."""

from __future__ import annotations

import numpy as np
from numba import njit

from rvzcli.core import rng
from rvzcli.models.dryden import FILTER_SIZE, GUST_STATES, Filter


@njit(cache=True, _nrt=False)
def gust_step(state: np.ndarray, rows: np.ndarray, key: int, counter: int) -> None:
    """Advance the three filters' states (`state`: 3 x GUST_STATES values, flat) by one plant step with
    draw `counter` (>= 1) of stream `key`; `rows`: the three `Filter` rows, flat."""
    for i in range(3):
        f, x = i * FILTER_SIZE, i * GUST_STATES
        z0, z1 = rng.normal(key, counter, 2 * i), rng.normal(key, counter, 2 * i + 1)
        x0, x1 = state[x], state[x + 1]
        state[x] = rows[f + Filter.phi00] * x0 + rows[f + Filter.phi01] * x1 + rows[f + Filter.g00] * z0
        state[x + 1] = rows[f + Filter.phi10] * x0 + rows[f + Filter.phi11] * x1 + rows[f + Filter.g10] * z0 \
            + rows[f + Filter.g11] * z1


@njit(cache=True, _nrt=False)
def gust(state: np.ndarray, rows: np.ndarray, i: int) -> float:
    """Axis i's gust [m/s] (0 = u, 1 = v, 2 = w): the filter's output."""
    f, x = i * FILTER_SIZE, i * GUST_STATES
    return rows[f + Filter.c0] * state[x] + rows[f + Filter.c1] * state[x + 1]


@njit(cache=True, _nrt=False)
def air_velocity(steady_x: float, steady_y: float, steady_z: float, state: np.ndarray, rows: np.ndarray,
                 cu: float, su: float) -> tuple:
    """The air's velocity (paper frame): steady + the gusts, u along (cu, su), v across, w up."""
    u, v, w = gust(state, rows, 0), gust(state, rows, 1), gust(state, rows, 2)
    return steady_x + cu * u - su * v, steady_y + su * u + cu * v, steady_z + w


@njit(cache=True, _nrt=False)
def gust_record(rows: np.ndarray, key: int, state: np.ndarray, out: np.ndarray) -> None:
    """`out.shape[0]` successive steps of `gust_step` from `state` (out: n x 3, the u, v, w after each):
    a long record of what the engine draws, for checking the spectrum."""
    for k in range(out.shape[0]):
        gust_step(state, rows, key, k + 1)
        for i in range(3):
            out[k, i] = gust(state, rows, i)

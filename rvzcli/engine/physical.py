"""The imperfect world's part of a run's arrays: actuator limits and drag ([uav], [ugv] keys), sensor
noise ([sensors]) and wind ([wind]), written into a world built by rvzcli.engine.world. With every key
at its default this writes what the world already holds (no limits: +inf; no drag, no noise, still air),
so a run is what it was before these keys existed."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rvzcli.config.experiment import Experiment, UavSpec, UgvSpec
from rvzcli.engine.layout import GUST_FILTER, GUST_STATE, SENSORS, GlobalInts, Globals
from rvzcli.models import dryden
from rvzcli.onboard import uav_autopilot as uap
from rvzcli.onboard import ugv_autopilot as ugp
from rvzcli.onboard.state import KIND_UAV, SENSORS_SIZE, VehicleInts

WIND_STREAM = 0  # rvzcli.core.rng stream numbers: the wind's, then vehicle v's sensors at 1 + v


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


def uav_limits(vp: np.ndarray, spec: UavSpec) -> None:
    """A UAV's limits and drag into its parameter row (rvzcli.onboard.uav_autopilot.Params)."""
    tilt = _or(spec.max_tilt_rad, uap.MAX_TILT_RAD)
    vp[uap.Params.max_tilt_rad], vp[uap.Params.cos_max_tilt] = tilt, math.cos(tilt)
    vp[uap.Params.max_thrust_n] = _or(spec.max_thrust_to_weight, math.inf) * spec.mass_kg * spec.gravity_m_s2
    vp[uap.Params.max_body_rate_rad_s] = _or(spec.max_body_rate_rad_s, math.inf)
    vp[uap.Params.motor_time_constant_s] = _or(spec.motor_time_constant_s, 0.0)
    vp[uap.Params.drag_kg_s] = _or(spec.drag_coefficient_kg_s, 0.0)
    vp[uap.Params.thrust_n] = spec.mass_kg * spec.gravity_m_s2  # hovering at the start


def ugv_limits(vp: np.ndarray, spec: UgvSpec) -> None:
    vp[ugp.Params.max_speed_m_s] = _or(spec.max_speed_m_s, math.inf)
    vp[ugp.Params.max_accel_m_s2] = _or(spec.max_accel_m_s2, math.inf)
    vp[ugp.Params.max_yaw_rate_rad_s] = _or(spec.max_yaw_rate_rad_s, math.inf)


def apply(exp: Experiment, vp: np.ndarray, vi: np.ndarray, g: np.ndarray, gi: np.ndarray,
          specs: Sequence[UavSpec | UgvSpec]) -> None:
    """Limits per vehicle (specs[v] is vehicle v's), then [sensors] and [wind] (rvzcli.core.rng keys
    from [sim] seed)."""
    from rvzcli.core.rng import stream_key  # numba: the engine is loaded anyway

    seed = _or(exp.sim.seed, 0)
    for v, spec in enumerate(specs):
        if vi[v, VehicleInts.kind] == KIND_UAV:
            uav_limits(vp[v], spec)  # type: ignore[arg-type]
        else:
            ugv_limits(vp[v], spec)  # type: ignore[arg-type]
        vi[v, VehicleInts.sensor_key] = stream_key(int(seed), 1 + v)
    s = exp.sensors
    gi[GlobalInts.has_sensors] = int(s.active)
    g[SENSORS:SENSORS + SENSORS_SIZE] = (*s.position_noise_m, *s.velocity_noise_m_s, s.position_bias_walk_m_sqrt_s,
                                         s.velocity_bias_walk_m_s_sqrt_s, g[Globals.tick_s])
    wind = exp.wind
    gi[GlobalInts.has_wind] = int(wind.active)
    if not wind.active:
        return
    g[Globals.wind_x_m_s], g[Globals.wind_y_m_s], g[Globals.wind_z_m_s] = wind.velocity_m_s
    g[Globals.gust_cos], g[Globals.gust_sin] = dryden.directions(wind.velocity_m_s)
    key = stream_key(int(seed), WIND_STREAM)
    gi[GlobalInts.wind_key] = key
    args = (wind.turbulence_intensity_m_s, wind.turbulence_scale_length_m, wind.airspeed_m_s)
    rows = dryden.filters(*args, exp.sim.step_s)
    g[GUST_FILTER:GUST_FILTER + rows.size] = rows
    state = dryden.initial_state(*args, key)
    g[GUST_STATE:GUST_STATE + state.size] = state

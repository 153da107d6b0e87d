"""Dryden turbulence (MIL-F-8785C, MIL-HDBK-1797): the filters' design (light: no numba; the compiled
steps are rvzcli.models.wind).

The Dryden spectra (one-sided, in the temporal frequency omega [rad/s], Taylor's frozen turbulence
with airspeed V; sigma the intensity, L the scale length, T = L / V):

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (T_u omega)^2)
    Phi_v(omega) = sigma_v^2 (L_v / (pi V)) (1 + 3 (T_v omega)^2) / (1 + (T_v omega)^2)^2     (w alike)

each integrating to sigma^2 over omega in [0, inf). They are the outputs of the shaping filters

    H_u(s) = sigma_u sqrt(2 T_u / pi) / (1 + T_u s)
    H_v(s) = sigma_v sqrt(T_v / pi) (1 + sqrt(3) T_v s) / (1 + T_v s)^2     (w alike)

driven by white noise of unit one-sided PSD in omega (autocorrelation pi delta(tau)). rvz samples
them exactly at the plant step: each filter is a two-state linear system x' = A x + B n, y = C x;
its exact discretisation x_{k+1} = Phi x_k + G z_k (Phi = e^{A dt}, G G^T = the noise covariance
gathered over one step, Van Loan's method; z_k two standard normal draws of rvzcli.core.rng)
reproduces the continuous process at the sample times, so the sampled gusts have the Dryden
autocorrelation and, below the Nyquist frequency, its spectrum (tests/test_wind.py checks the PSD
of a long record made by `rvzcli.models.wind.gust_record`, which calls the engine's `gust_step`).

u is along the steady wind's horizontal direction (east when there is none), v across it (90 degrees
counter-clockwise), w vertical (up). The UAV feels it through linear drag (rvzcli.onboard.uav_autopilot):
F = -c (v_uav - v_wind).
"""

from __future__ import annotations

import math

import numpy as np

from rvzcli.core.layout import end, layout

Filter = layout("DrydenFilter", [
    "phi00", "phi01", "phi10", "phi11",  # e^{A dt}
    "g00", "g10", "g11",  # the lower-triangular factor of the step's noise covariance
    "c0", "c1",  # the output row
])
FILTER_SIZE = end(Filter)
GUST_STATES = 2  # per axis
WIND_SLOTS = 6  # normal draws per step: two per axis


def shaping_filter(sigma: float, scale_length_m: float, airspeed_m_s: float, axis: int) -> tuple[np.ndarray, ...]:
    """(A, B, C) of the Dryden filter of `axis` (0 = u, first order; 1, 2 = v, w) as two-state systems."""
    t = scale_length_m / airspeed_m_s
    if axis == 0:
        a = np.array([[-1.0 / t, 0.0], [0.0, -1.0]])
        b = np.array([[1.0], [0.0]])
        c = np.array([[sigma * math.sqrt(2.0 * t / math.pi) / t, 0.0]])
        return a, b, c
    # (1 + sqrt(3) T s) / (1 + T s)^2 = (1/T^2) (1 + sqrt(3) T s) / (s^2 + 2 s / T + 1 / T^2): controllable form
    a = np.array([[0.0, 1.0], [-1.0 / t**2, -2.0 / t]])
    b = np.array([[0.0], [1.0]])
    k = sigma * math.sqrt(t / math.pi) / t**2
    c = np.array([[k, k * math.sqrt(3.0) * t]])
    return a, b, c


def discretised(a: np.ndarray, b: np.ndarray, c: np.ndarray, dt: float) -> np.ndarray:
    """The filter's row (`Filter`): exact discretisation of x' = A x + B n, n white with one-sided PSD 1
    in omega (E[n(t) n(t + tau)] = pi delta(tau)), by Van Loan's matrix exponential."""
    from scipy.linalg import expm  # scipy: only when a run has turbulence

    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n], m[:n, n:], m[n:, n:] = -a, math.pi * (b @ b.T), a.T
    e = expm(m * dt)
    phi = e[n:, n:].T
    g = lower_factor(phi @ e[:n, n:])
    row = np.zeros(FILTER_SIZE)
    row[Filter.phi00], row[Filter.phi01], row[Filter.phi10], row[Filter.phi11] = phi.ravel()
    row[Filter.g00], row[Filter.g10], row[Filter.g11] = g[0, 0], g[1, 0], g[1, 1]
    row[Filter.c0], row[Filter.c1] = c[0]
    return row


def lower_factor(q: np.ndarray) -> np.ndarray:
    """G lower-triangular with G G^T = q (2 x 2, symmetric positive semi-definite; a zero row stays zero)."""
    q = 0.5 * (q + q.T)
    g = np.zeros((2, 2))
    g[0, 0] = math.sqrt(max(q[0, 0], 0.0))
    g[1, 0] = q[1, 0] / g[0, 0] if g[0, 0] > 0.0 else 0.0
    g[1, 1] = math.sqrt(max(q[1, 1] - g[1, 0] ** 2, 0.0))
    return g


def initial_state(intensity_m_s: tuple[float, float, float], scale_length_m: tuple[float, float, float],
                  airspeed_m_s: float, key: int) -> np.ndarray:
    """The filters' states at t = 0 (flat, 3 GUST_STATES values), drawn from their stationary
    distribution (so the gusts have their full intensity from the start), with draw 0 of stream `key`
    (slots WIND_SLOTS..; the steps use draws 1, 2, ...)."""
    from scipy.linalg import solve_continuous_lyapunov

    from rvzcli.core import rng  # numba: only when a run has turbulence

    state = np.zeros((3, GUST_STATES))
    for i in range(3):
        a, b, _ = shaping_filter(intensity_m_s[i], scale_length_m[i], airspeed_m_s, i)
        g = lower_factor(solve_continuous_lyapunov(a, -math.pi * (b @ b.T)))
        z = np.array([rng.normal(key, 0, WIND_SLOTS + 2 * i), rng.normal(key, 0, WIND_SLOTS + 2 * i + 1)])
        state[i] = g @ z
    return state.ravel()


def filters(intensity_m_s: tuple[float, float, float], scale_length_m: tuple[float, float, float],
            airspeed_m_s: float, dt: float) -> np.ndarray:
    """The three axes' `Filter` rows for plant step dt, flat (3 FILTER_SIZE values)."""
    return np.concatenate([discretised(*shaping_filter(intensity_m_s[i], scale_length_m[i], airspeed_m_s, i), dt)
                           for i in range(3)])


def directions(steady_m_s: tuple[float, float, float]) -> tuple[float, float]:
    """(cos, sin) of the u axis: the steady wind's horizontal direction, east if it has none."""
    speed = math.hypot(steady_m_s[0], steady_m_s[1])
    return (1.0, 0.0) if speed == 0.0 else (steady_m_s[0] / speed, steady_m_s[1] / speed)


def psd(omega: np.ndarray, sigma: float, scale_length_m: float, airspeed_m_s: float, axis: int) -> np.ndarray:
    """The Dryden PSD Phi(omega) of an axis (one-sided in omega [rad/s]): (m/s)^2 / (rad/s)."""
    t = scale_length_m / airspeed_m_s
    x = (t * omega) ** 2
    if axis == 0:
        return sigma**2 * 2.0 * t / math.pi / (1.0 + x)
    return sigma**2 * t / math.pi * (1.0 + 3.0 * x) / (1.0 + x) ** 2



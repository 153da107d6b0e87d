"""Delay margins: how much round-trip link delay each closed loop of an experiment tolerates.

In rvz every feedback signal crosses the link twice: a vehicle's LOCAL_POSITION_NED goes down to
its controllers (`[link] downlink_delay_s`), the setpoint they answer with comes back up
(`uplink_delay_s`). Each loop is therefore, per axis, the retarded equation

    x'(t) = A0 x(t) + A1 x(t - tau),    tau = downlink + uplink delay (the round trip),

with A0 the plant as the autopilot makes it and A1 = B K the controller's feedback (obstacles
neglected, as in rvzcli.analysis.linear):
- consensus, eq. (22): x = [p_g, p_a, pdot_a], UGV velocity u_g = K1 (p_a - p_g) - K2 p_g (p_r = 0),
  UAV acceleration u_a = K3 (p_g - p_a) - K4 pdot_a;
- joint, eq. (13)-(14) with K_r: v_g = -(k11 e + k12 pdot_a) - K_r p_g, v_a = -(k21 e + k22 pdot_a);
- descent: z'' = kp (z_land - z) - kd z' (the thrust linearisation makes the vertical a double integrator).

`attitude = True` adds, for the UAV's horizontal axes, the attitude loop the autopilot closes
onboard (it crosses no link): the horizontal acceleration follows the command through
kp_att / (s^2 + kd_att s + kp_att) (`[uav] attitude_kp_1_s2`, `attitude_kd_1_s`; tilt = a / g for
small angles), a lag of about 2 kd_att / kp_att = 0.2 s that the ideal model of eq. (22) leaves out.

Method: the frequency-sweep crossing test for systems with one delay (J. Chen, G. Gu, C. N. Nett,
"A new method for computing delay margins for stability of linear delay systems", Systems & Control
Letters 26, 1995): a root of det(sI - A0 - A1 e^(-s tau)) is on the imaginary axis at s = j w exactly
when z = e^(-j w tau) is a generalized eigenvalue of the pencil (j w I - A0, A1) with |z| = 1. Sweeping
w > 0, each crossing w_c with its z_c gives the delays tau = (-arg z_c mod 2 pi) / w_c (+ 2 pi k / w_c);
with the loop stable at tau = 0, the smallest is the delay margin (the first root to reach the axis).

The link is sampled: the controllers compute at `rate_hz` and the vehicle holds each setpoint until
the next (zero-order hold). On average that holds a command half a tick longer, so the run's margin
is the continuous one less T/2 (T = 1 / rate_hz). `discrete_margin_ticks` checks that with the exact
sampled model, x_(k+1) = Phi x_k + Gamma K x_(k-d) (ZOH of the plant at T, d whole ticks of round
trip): the least d whose lifted system has a root on or outside the unit circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rvzcli.config.experiment import Experiment
from rvzcli.control.gains import lqr_gain

Matrix = NDArray[np.float64]
METHOD = ("frequency-sweep crossing method for a linear system with one delay (Chen, Gu & Nett 1995): "
          "|z| = 1 generalized eigenvalues of (jwI - A0, A1), tau = -arg(z) / w")
SWEEP_POINTS = 4000  # log-spaced frequencies per decade range below; each crossing is then refined


@dataclass(frozen=True, slots=True)
class DelayLoop:
    """x' = A0 x + A1 x(t - tau) per axis; b and k give A1 = b k (the sampled check needs them apart)."""

    name: str
    a0: Matrix
    b: Matrix  # inputs, one column per command
    k: Matrix  # commands = k x (delayed)

    @property
    def a1(self) -> Matrix:
        return self.b @ self.k


@dataclass(frozen=True, slots=True)
class DelayMargin:
    """A loop's delay margin [s] of round trip and the frequency [rad/s] its roots cross the axis at."""

    name: str
    margin_s: float  # of the continuous loop (inf: no delay destabilises it)
    crossing_rad_s: float
    tick_s: float  # the link's sampling period T

    @property
    def sampled_margin_s(self) -> float:
        """The margin less half a link tick (the zero-order hold's average extra delay)."""
        return self.margin_s - 0.5 * self.tick_s


def _with_attitude(a0: Matrix, b: Matrix, accel_row: int, kp: float, kd: float) -> tuple[Matrix, Matrix]:
    """The plant with the UAV's acceleration (the derivative of state `accel_row`) produced by the
    attitude loop a'' = kp (u - a) - kd a' from the command u (the input column of that row)."""
    n, m = a0.shape[0], b.shape[1]
    big = np.zeros((n + 2, n + 2))
    big[:n, :n] = a0
    big[accel_row, n] = 1.0  # v' = a
    big[n, n + 1] = 1.0
    big[n + 1, n], big[n + 1, n + 1] = -kp, -kd
    bb = np.zeros((n + 2, m))
    bb[:n] = b
    bb[n + 1] = kp * b[accel_row]
    bb[accel_row] = 0.0
    return big, bb


def _horizontal(name: str, k: Matrix, exp: Experiment, attitude: bool) -> DelayLoop:
    """x = [p_g, p_a, pdot_a]: the UGV a velocity integrator, the UAV an acceleration double integrator."""
    a0 = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    if attitude:
        uav = exp.pairs[0][0]
        a0, b = _with_attitude(a0, b, 2, uav.attitude_kp_1_s2, uav.attitude_kd_1_s)
        k = np.hstack([k, np.zeros((2, 2))])
    return DelayLoop(name, a0, b, k)


def consensus_delay_loop(exp: Experiment, attitude: bool = True) -> DelayLoop:
    c = exp.consensus
    k = np.array([[-c.k1 - c.k2, c.k1, 0.0], [c.k3, -c.k3, -c.k4]])
    return _horizontal("consensus", k, exp, attitude)


def joint_delay_loop(exp: Experiment, attitude: bool = True) -> DelayLoop:
    j = exp.joint
    (k11, k12), (k21, k22) = lqr_gain(j.lqr_q, j.lqr_r)
    k = np.array([[k11 - j.k_r, -k11, -k12], [k21, -k21, -k22]])
    return _horizontal("joint", k, exp, attitude)


def descent_delay_loop(exp: Experiment) -> DelayLoop:
    d = exp.descent
    return DelayLoop("descent", np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]),
                     np.array([[-d.kp, -d.kd]]))


def _gaps(loop: DelayLoop, w: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
    """Per frequency w > 0 (an array), min over the pencil's finite eigenvalues z of | |z| - 1 |, and
    that z. (j w I - A0) v = z A1 v is solved as the standard problem mu v = (j w I - A0)^-1 A1 v,
    mu = 1 / z (mu = 0: an infinite z, A1 being singular)."""
    n = loop.a0.shape[0]
    m = 1j * w[:, None, None] * np.eye(n)[None] - loop.a0[None]
    mu = np.linalg.eigvals(np.linalg.solve(m, np.broadcast_to(loop.a1, m.shape)))
    size = np.abs(mu)
    gap = np.where(size > 1e-12, np.abs(size - 1.0), np.inf)
    pick = np.argmin(gap, axis=1)
    rows = np.arange(len(w))
    chosen = mu[rows, pick]
    return gap[rows, pick], np.where(np.abs(chosen) > 1e-12, 1.0 / np.where(chosen == 0, 1.0, chosen), np.inf)


def delay_margin(loop: DelayLoop, tick_s: float, w_max: float | None = None) -> DelayMargin:
    """The loop's delay margin by the frequency-sweep crossing method (module docstring)."""
    from scipy.optimize import minimize_scalar

    fastest = max(1.0, float(np.max(np.abs(np.linalg.eigvals(loop.a0 + loop.a1)))))
    w_top = w_max if w_max is not None else 10.0 * fastest + 10.0 * float(np.linalg.norm(loop.a1, 2))
    w = np.geomspace(1e-4, w_top, SWEEP_POINTS)
    gaps, _ = _gaps(loop, w)
    best = (math.inf, math.nan)
    for i in range(1, len(w) - 1):
        if not (gaps[i] <= gaps[i - 1] and gaps[i] <= gaps[i + 1] and gaps[i] < 0.05):
            continue  # a local minimum near |z| = 1: refine it
        found = minimize_scalar(lambda x: float(_gaps(loop, np.array([x]))[0][0]), bounds=(w[i - 1], w[i + 1]),
                                method="bounded", options={"xatol": 1e-12 * w[i]})
        wc = float(found.x)
        gap, z = _gaps(loop, np.array([wc]))
        if gap[0] > 1e-6:
            continue
        tau = float((-np.angle(z[0])) % (2.0 * math.pi)) / wc
        if tau < best[0]:
            best = (tau, wc)
    return DelayMargin(loop.name, best[0], best[1], tick_s)


def loop_margins(exp: Experiment, attitude: bool = True) -> list[DelayMargin]:
    """The delay margins of the consensus, joint and descent loops of `exp` (round trip, seconds)."""
    tick = exp.link.tick_s
    loops = (consensus_delay_loop(exp, attitude), joint_delay_loop(exp, attitude), descent_delay_loop(exp))
    return [delay_margin(loop, tick) for loop in loops]


def run_margin(margins: list[DelayMargin], controller: str) -> DelayMargin:
    """The smallest margin among the loops a run with this controller closes (its horizontal loop and
    the descent)."""
    closed = [m for m in margins if m.name in (controller, "descent")]
    return min(closed, key=lambda m: m.sampled_margin_s)


# ---------------------------------------------------------------------------- the sampled check

def _zoh(loop: DelayLoop, tick_s: float) -> tuple[Matrix, Matrix]:
    """Phi, Gamma of the plant (A0, b) sampled at tick_s with the command held over each tick."""
    import scipy.linalg

    n, m = loop.b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = loop.a0, loop.b
    e = scipy.linalg.expm(big * tick_s)
    return e[:n, :n], e[:n, n:]


def sampled_radius(loop: DelayLoop, tick_s: float, d: int) -> float:
    """Spectral radius of the sampled loop with a round trip of d whole ticks: the state and the d
    commands in flight, u_k = K x_k applied from tick k + d."""
    phi, gamma = _zoh(loop, tick_s)
    n, m = loop.b.shape
    size = n + m * d
    big = np.zeros((size, size))
    big[:n, :n] = phi
    if d == 0:
        big[:n, :n] += gamma @ loop.k
    else:
        big[:n, n + m * (d - 1):] = gamma  # the oldest command in flight is applied
        big[n:n + m, :n] = loop.k  # the newest command
        for i in range(1, d):
            big[n + m * i:n + m * (i + 1), n + m * (i - 1):n + m * i] = np.eye(m)
    return float(np.max(np.abs(np.linalg.eigvals(big))))


def discrete_margin_ticks(loop: DelayLoop, tick_s: float, upper: int) -> int:
    """The least whole number of ticks of round trip at which the sampled loop is no longer stable
    (spectral radius >= 1), by bisection on [0, upper]; upper + 1 if it is still stable there."""
    if sampled_radius(loop, tick_s, upper) < 1.0:
        return upper + 1
    lo, hi = 0, upper  # stable at lo, not at hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if sampled_radius(loop, tick_s, mid) < 1.0:
            lo = mid
        else:
            hi = mid
    return hi

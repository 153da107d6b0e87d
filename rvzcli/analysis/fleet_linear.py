"""The networked closed loop of a fleet, linear (obstacles neglected, avoidance off, the feedback
linearisations ideal: every UGV an exact single integrator, every UAV an exact double integrator).

Per horizontal axis, in shifted coordinates (every vehicle measured from its place at the
rendezvous: UGV j from p_r + d_j, UAV i on UGV j from p_r + d_j + s_i), the state is
[x_g1 .. x_gG, x_a1 .. x_aA, v_a1 .. v_aA] and
    consensus (fleet eq. 16-17): xdot_gj = K1 mean_{i in A_j}(x_ai - x_gj) - K2 b_j x_gj
                                          + K5 sum_{k in N_j}(x_gk - x_gj)
                                 vdot_ai = K3 (x_gj - x_ai) - K4 v_ai
    joint (eq. 13-15 per pair, e_i = x_ai - x_gj): xdot_gj = mean_{i in A_j}(-(k11 e_i + k12 v_ai)) - K_r x_gj
                                                   vdot_ai = -(k21 e_i + k22 v_ai)
One pair is eq. (22) (and the joint model of rvzcli.analysis.linear) in other coordinates. The
origin is the rendezvous; the loop is stable when every eigenvalue has a negative real part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rvzcli.config.experiment import Experiment
from rvzcli.control.gains import lqr_gain

Matrix = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FleetLoop:
    a: Matrix  # x' = A x per axis
    labels: tuple[str, ...]  # each state's vehicle and quantity ("UGV 2 x", "UAV 1 x", "UAV 1 v")
    vehicles: tuple[str, ...]  # each state's vehicle ("UGV 2")

    @property
    def poles(self) -> NDArray[np.complex128]:
        return np.linalg.eigvals(self.a)

    def slowest_mode(self) -> tuple[complex, dict[str, float]]:
        """The pole with the largest real part and, per vehicle, its share of that mode's
        eigenvector (the squared magnitudes of its states, normalised to sum 1)."""
        values, vectors = np.linalg.eig(self.a)
        k = int(np.argmax(values.real))
        weight = np.abs(vectors[:, k]) ** 2
        share: dict[str, float] = {}
        for vehicle, w in zip(self.vehicles, weight, strict=True):
            share[vehicle] = share.get(vehicle, 0.0) + float(w)
        total = sum(share.values())
        return complex(values[k]), {v: s / total for v, s in share.items()}

    def response(self, x0: Matrix, times: Matrix) -> Matrix:
        import scipy.linalg

        return np.array([scipy.linalg.expm(self.a * t) @ x0 for t in times])


def fleet_loop(exp: Experiment, controller: str = "consensus") -> FleetLoop:
    """The networked loop of `exp`'s fleet under "consensus" or "joint"."""
    order = [g.system_id for g in exp.ugv_order]
    n_g, n_a = len(order), len(exp.uavs)
    carrier = [order.index(u.lands_on) for u in exp.uavs]
    a = np.zeros((n_g + 2 * n_a, n_g + 2 * n_a))
    g, x, v = (lambda j: j), (lambda i: n_g + i), (lambda i: n_g + n_a + i)
    for i in range(n_a):
        a[x(i), v(i)] = 1.0
    if controller == "consensus":
        c = exp.consensus
        for j, ugv in enumerate(exp.ugv_order):
            carried = [i for i in range(n_a) if carrier[i] == j]
            for i in carried:
                a[g(j), x(i)] += c.k1 / len(carried)
                a[g(j), g(j)] -= c.k1 / len(carried)
            a[g(j), g(j)] -= c.k2 * float(ugv.knows_rendezvous)
            for s, t in c.ugv_graph:
                for me, other in ((s, t), (t, s)):
                    if me == ugv.system_id:
                        a[g(j), g(order.index(other))] += c.k5
                        a[g(j), g(j)] -= c.k5
        for i in range(n_a):
            a[v(i), g(carrier[i])] += c.k3
            a[v(i), x(i)] -= c.k3
            a[v(i), v(i)] -= c.k4
    elif controller == "joint":
        (k11, k12), (k21, k22) = lqr_gain(exp.joint.lqr_q, exp.joint.lqr_r)
        for j in range(n_g):
            carried = [i for i in range(n_a) if carrier[i] == j]
            for i in carried:  # e_i = x_ai - x_gj
                m = 1.0 / len(carried)
                a[g(j), x(i)] -= m * k11
                a[g(j), g(j)] += m * k11
                a[g(j), v(i)] -= m * k12
            a[g(j), g(j)] -= exp.joint.k_r
        for i in range(n_a):
            a[v(i), x(i)] -= k21
            a[v(i), g(carrier[i])] += k21
            a[v(i), v(i)] -= k22
    else:
        raise ValueError(f"no fleet linear model for controller {controller!r}")
    ugv_names = [f"UGV {s}" for s in order]
    uav_names = [f"UAV {u.system_id}" for u in exp.uavs]
    labels = tuple([f"{n} x" for n in ugv_names] + [f"{n} x" for n in uav_names] + [f"{n} v" for n in uav_names])
    return FleetLoop(a, labels, tuple(ugv_names + uav_names + uav_names))


def initial_state(exp: Experiment, axis: int) -> Matrix:
    """The shifted state at t = 0 on one axis (0: x, 1: y); the vehicles start at rest."""
    by_id = {g.system_id: g for g in exp.ugvs}
    ugvs = [g.position_m[axis] - g.slot_m[axis] for g in exp.ugv_order]
    uavs = [u.position_m[axis] - by_id[u.lands_on].slot_m[axis] - u.deck_slot_m[axis] for u in exp.uavs]
    return np.array(ugvs + uavs + [0.0] * len(exp.uavs))


def fleet_summary(exp: Experiment, controller: str) -> str:
    """One line: stable or not, the slowest pole and its time constant, and the vehicles its mode
    lives on (those with at least 10 % of its eigenvector, the largest share first)."""
    loop = fleet_loop(exp, controller)
    pole, share = loop.slowest_mode()
    repeated = int(np.sum(np.abs(loop.poles - pole) < 1e-9 * max(1.0, abs(pole))))
    verdict = "stable" if pole.real < 0 else "unstable"
    tau = f"{-1.0 / pole.real:.4g} s" if pole.real < 0 else "none"
    lives = ", ".join(f"{v} {100 * s:.0f} %" for v, s in sorted(share.items(), key=lambda kv: -kv[1]) if s >= 0.1)
    text = f"{pole.real:.4g}" + (f" {pole.imag:+.4g}j" if abs(pole.imag) > 1e-12 else "")
    where = f"its mode lives on {lives}" if repeated == 1 else \
        f"repeated {repeated} times, so any mix of {repeated} modes; one of them lives on {lives}"
    return f"{controller} fleet: {verdict} (slowest pole {text} 1/s, time constant {tau}); {where}"

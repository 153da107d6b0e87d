"""Gain design: pole placement on eq. (23), the LQR design of K_jc, stability reports, writing files."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from conftest import EXPERIMENTS, scenario
from rvzcli.analysis.files import write_keys
from rvzcli.analysis.joint_design import JointDesignError, design_joint, parse_weights
from rvzcli.analysis.linear import consensus_loop
from rvzcli.analysis.poles import (
    PoleInfo,
    PolePlacementError,
    consensus_poles,
    parse_poles,
    place_consensus_poles,
    poles_text,
)
from rvzcli.analysis.stability import BARELY_STABLE_RATE_1_S, Verdict, run_warning, stability_report
from rvzcli.config.experiment import ExperimentError, load_experiment
from rvzcli.control.gains import ConsensusGains
from rvzcli.engine.loop import ControllerChoice

PAPER = ConsensusGains(0.03, 0.034, 0.04, 0.2)
# The roots of eq. (23) with the paper's gains, as printed to 5 significant digits.
PAPER_POLES_ROUNDED = "-0.11717+0.17922j,-0.11717-0.17922j,-0.029663"


def test_the_paper_gains_come_back_from_their_own_poles():
    exact = place_consensus_poles(consensus_poles(PAPER), PAPER.k4)
    for got, want in zip(dataclasses.astuple(exact), dataclasses.astuple(PAPER), strict=True):
        assert got == pytest.approx(want, rel=1e-10)
    # from the poles as a user would type them (5 digits), the gains to the same precision
    typed = place_consensus_poles(parse_poles(PAPER_POLES_ROUNDED), 0.2)
    assert (typed.k1, typed.k2, typed.k3) == pytest.approx((0.03, 0.034, 0.04), rel=1e-4)


def test_the_paper_poles_are_the_ones_the_issue_quotes():
    poles = consensus_poles(PAPER)
    assert poles[0] == pytest.approx(-0.029663, abs=1e-6)
    assert poles[1] == pytest.approx(complex(-0.11717, 0.17922), abs=1e-5)
    assert poles[2] == poles[1].conjugate()


@pytest.mark.parametrize("seed", range(6))
def test_placement_round_trips_through_the_poles(seed: int):
    """Random positive gains -> their poles (real or complex) -> the same gains back."""
    rng = np.random.default_rng(seed)
    gains = ConsensusGains(*(float(g) for g in rng.uniform(0.01, 0.5, 4)))
    poles = consensus_poles(gains)
    back = place_consensus_poles(poles, gains.k4)
    assert dataclasses.astuple(back) == pytest.approx(dataclasses.astuple(gains), rel=1e-8)
    # and the placed gains really have those poles, as eigenvalues of eq. (22)
    eig = consensus_loop(back.k1, back.k2, back.k3, back.k4).poles
    assert np.sort_complex(eig) == pytest.approx(np.sort_complex(np.array(poles)), abs=1e-9)


def test_complex_poles_are_placed():
    poles = parse_poles("-0.1+0.2j,-0.1-0.2j,-0.03")
    gains = place_consensus_poles(poles, 0.1)
    assert min(dataclasses.astuple(gains)) > 0
    assert np.sort_complex(np.array(consensus_poles(gains))) == pytest.approx(
        np.sort_complex(np.array(poles)), abs=1e-12)
    # K3 = c1 - K4 (c2 - K4), K2 = c0 / K3, K1 = c2 - K4 - K2 with c2 = 0.23, c1 = 0.056, c0 = 0.0015
    assert gains.k3 == pytest.approx(0.056 - 0.1 * 0.13)
    assert gains.k2 == pytest.approx(0.0015 / gains.k3)
    assert gains.k1 == pytest.approx(0.23 - 0.1 - gains.k2)


@pytest.mark.parametrize(("poles", "k4", "reason"), [
    ("-0.1+0.2j,-0.1-0.2j,-0.03", 0.2, "K1 = c2 - K4 - K2"),      # K1 comes out exactly zero
    ("-0.01,-0.02,-0.03", 0.2, "not a positive gain"),             # K1 < 0: K4 alone exceeds c2
    ("-0.1,-0.1,-0.8", 0.5, "K3 = c1 - K4 (c2 - K4) = -0.08"),      # 0.17 - 0.5 * 0.5 < 0
    ("-0.1+0.2j,-0.1-0.3j,-0.03", 0.2, "no conjugate partner"),
    ("-0.1+0.2j,-0.1,-0.03", 0.2, "no conjugate partner"),
    ("0.05,-0.2,-0.3", 0.2, "open left half-plane"),
    ("-0.1+0.2j,-0.1-0.2j,0", 0.2, "open left half-plane"),
    ("-0.1,-0.2", 0.2, "exactly 3 poles"),
    ("-0.1,-0.2,-0.3", 0.0, "K4 must be"),
])
def test_unrealisable_poles_are_refused_with_the_reason(poles: str, k4: float, reason: str):
    with pytest.raises(PolePlacementError) as error:
        place_consensus_poles(parse_poles(poles), k4)
    assert reason in str(error.value)
    assert "\n" not in str(error.value)


def test_k3_zero_is_unreachable():
    # -0.1, -0.1, -0.8: c2 = 1, c1 = 0.17, c0 = 0.008. K3 = K4^2 - c2 K4 + c1 vanishes at
    # K4 = (c2 - sqrt(c2^2 - 4 c1)) / 2, and then no K2 gives c0 = K2 K3 = 0.008.
    poles = (complex(-0.1), complex(-0.1), complex(-0.8))
    k4 = (1.0 - math.sqrt(1.0 - 4 * 0.17)) / 2
    with pytest.raises(PolePlacementError, match="cannot reach c0"):
        place_consensus_poles(poles, k4)


def test_unreadable_poles():
    with pytest.raises(PolePlacementError, match="cannot read the pole 'abc'"):
        parse_poles("-0.1,abc,-0.3")
    with pytest.raises(PolePlacementError, match="not finite"):
        parse_poles("-0.1,nan,-0.3")


def test_pole_descriptions():
    pair = PoleInfo(complex(-0.3, 0.4))
    assert pair.natural_frequency_rad_s == pytest.approx(0.5)
    assert pair.damping_ratio == pytest.approx(0.6)
    assert pair.time_constant_s == pytest.approx(1 / 0.3)
    assert PoleInfo(complex(-0.02)).damping_ratio == 1.0
    assert PoleInfo(complex(0.1)).time_constant_s == math.inf
    assert poles_text(consensus_poles(PAPER)) == "-0.02966, -0.1172±0.1792j"


# ----------------------------------------------------------------------------------------- joint


# The joint per-axis plant written out here from eq. (13), independently of rvzcli: state [e, xdot_a] with
# e = x_a - x_g; inputs [v_g, v_a] (UGV velocity, UAV acceleration): de/dt = xdot_a - v_g, d(xdot_a)/dt = v_a.
PLANT_A = np.array([[0.0, 1.0], [0.0, 0.0]])
PLANT_B = np.array([[-1.0, 0.0], [0.0, 1.0]])
PAPER_Q, RVZ_R = (1.0, 1.0), (63.48, 137.43)


def lqr_cost(k: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
    """E[J] = trace(W) over x0 with identity covariance, J = int (x'Qx + u'Ru) dt under u = -Kx; inf if unstable."""
    closed = PLANT_A - PLANT_B @ k
    if max(np.linalg.eigvals(closed).real) >= 0:
        return math.inf
    w = scipy.linalg.solve_continuous_lyapunov(closed.T, -(q + k.T @ r @ k))
    return float(np.trace(w))


@pytest.mark.parametrize(("q_diag", "r_diag"), [(PAPER_Q, RVZ_R), ((2.0, 0.5), (1.0, 3.0)), ((1.0, 1.0), (0.1, 10.0))])
def test_joint_gain_solves_the_riccati_equation_of_the_hand_written_plant(q_diag, r_diag):
    k = np.array(design_joint(q_diag, r_diag, 0.045).gain)
    q, r = np.diag(q_diag), np.diag(r_diag)
    # K = R^-1 B' P with B invertible gives P = B'^-1 R K; it must be the stabilising solution of the ARE
    p = np.linalg.solve(PLANT_B.T, r @ k)
    assert p == pytest.approx(p.T, abs=1e-9)
    assert min(np.linalg.eigvalsh((p + p.T) / 2)) > 0
    residual = PLANT_A.T @ p + p @ PLANT_A - p @ PLANT_B @ np.linalg.inv(r) @ PLANT_B.T @ p + q
    assert np.abs(residual).max() < 1e-9 * max(1.0, np.abs(q).max())
    assert max(np.linalg.eigvals(PLANT_A - PLANT_B @ k).real) < 0


@pytest.mark.skipif(os.uname().machine not in {"x86_64", "amd64"}, reason="OpenBLAS kernel names of x86-64")
def test_joint_gain_is_the_same_bits_whatever_blas_kernel_the_cpu_selects():
    """LAPACK's solution moves in its last bits with the BLAS kernel (FMA or not): the gain must not."""
    code = ("import scipy.linalg, numpy as np; from rvzcli.control.gains import lqr_gain, JOINT_A, JOINT_B;"
            "q, r = np.diag([1.0, 1.0]), np.diag([63.48, 137.43]);"
            "print(repr(scipy.linalg.solve_continuous_are(JOINT_A, JOINT_B, q, r)[0, 1]),"
            " repr(lqr_gain([1.0, 1.0], [63.48, 137.43])))")
    seen = {}
    for kernel in ("Prescott", "Haswell"):  # the portable kernel, and the FMA one of every CPU since 2013
        env = {**os.environ, "OPENBLAS_CORETYPE": kernel}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        lapack, gain = out.stdout.split(" ", 1)
        seen[kernel] = (lapack, gain)
    assert seen["Prescott"][0] != seen["Haswell"][0]  # LAPACK itself differs between the kernels ...
    assert seen["Prescott"][1] == seen["Haswell"][1]  # ... the gain rvz flies with does not


def test_joint_gain_costs_less_than_every_nearby_gain():
    """Brute force: the LQR gain minimises the quadratic cost; perturbing any entry by 1 % or 10 % raises it."""
    q, r = np.diag(PAPER_Q), np.diag(RVZ_R)
    k = np.array(design_joint(PAPER_Q, RVZ_R, 0.045).gain)
    best = lqr_cost(k, q, r)
    p = np.linalg.solve(PLANT_B.T, r @ k)
    assert best == pytest.approx(np.trace(p), rel=1e-9)  # the optimal cost is x0' P x0
    rng = np.random.default_rng(16)
    directions = [np.eye(4)[i].reshape(2, 2) for i in range(4)] + [rng.normal(size=(2, 2)) for _ in range(20)]
    for d in directions:
        for scale in (0.01, 0.1, -0.01, -0.1):
            assert lqr_cost(k + scale * np.abs(k).max() * d / np.abs(d).max(), q, r) > best


def test_joint_poles_are_those_of_eq_13_and_14_written_out():
    design = design_joint(PAPER_Q, RVZ_R, 0.045)
    (k11, k12), (k21, k22) = design.gain
    assert np.sort_complex(np.array(design.poles_without_k_r)) == pytest.approx(
        np.sort_complex(np.linalg.eigvals(PLANT_A - PLANT_B @ np.array(design.gain))))
    k_r = 0.045
    # state [e, e_r, xdot_a]: v_g = -(k11 e + k12 xdot_a) + K_r e_r, v_a = -(k21 e + k22 xdot_a);
    # de/dt = xdot_a - v_g, de_r/dt = -v_g, d(xdot_a)/dt = v_a
    v_g = np.array([-k11, k_r, -k12])
    v_a = np.array([-k21, 0.0, -k22])
    a3 = np.vstack([np.array([0.0, 0.0, 1.0]) - v_g, -v_g, v_a])
    assert np.sort_complex(np.array(design.poles_with_k_r)) == pytest.approx(
        np.sort_complex(np.linalg.eigvals(a3)), abs=1e-12)
    assert all(pole.real < 0 for pole in (*design.poles_without_k_r, *design.poles_with_k_r))
    # with K_r = 0 the e_r state is only driven, never fed back: a pole at 0 joins the 2x2 loop's
    zero = design_joint(PAPER_Q, RVZ_R, 0.0)
    assert max(p.real for p in zero.poles_with_k_r) == pytest.approx(0.0, abs=1e-12)


def test_cheaper_inputs_give_faster_joint_poles():
    slow = design_joint((1.0, 1.0), (100.0, 100.0), 0.045).poles_without_k_r
    fast = design_joint((1.0, 1.0), (1.0, 1.0), 0.045).poles_without_k_r
    assert max(p.real for p in fast) < max(p.real for p in slow)


@pytest.mark.parametrize(("text", "message"), [
    ("1", "give the two diagonal entries"), ("1,0", "> 0"), ("1,x", "cannot read"), ("1,-2", "> 0"),
])
def test_bad_weights(text: str, message: str):
    with pytest.raises(JointDesignError, match=message):
        parse_weights(text, "r")


def test_negative_k_r_is_refused():
    with pytest.raises(JointDesignError, match="K_r"):
        design_joint((1, 1), (1, 1), -0.1)


# ------------------------------------------------------------------------------------- stability


def test_stability_report_on_the_paper_gains_is_eq_22():
    exp = scenario(1)
    report = {loop.name: loop for loop in stability_report(exp)}
    a = np.array([[-0.03, -0.034, 1.0], [-0.03, -0.034, 0.0], [-0.04, 0.0, -0.2]])  # eq. (22)
    eig = np.linalg.eigvals(a)
    assert np.sort_complex(np.array(report["consensus"].poles)) == pytest.approx(np.sort_complex(eig), abs=1e-12)
    assert report["consensus"].verdict() is Verdict.STABLE
    assert report["consensus"].slowest_real_part_1_s == pytest.approx(-0.029663, abs=1e-6)
    # the descent PD: s^2 + 0.48 s + 0.02
    assert sorted(p.real for p in report["descent"].poles) == pytest.approx(
        sorted(np.roots([1, 0.48, 0.02]).real))
    assert all(loop.verdict() is Verdict.STABLE for loop in report.values())


def test_barely_stable_gains_are_flagged_and_simulate_would_warn():
    exp = scenario(1)
    slow = dataclasses.replace(exp, consensus=dataclasses.replace(exp.consensus, k2=0.001))
    consensus = stability_report(slow)[0]
    assert -BARELY_STABLE_RATE_1_S < consensus.slowest_real_part_1_s < 0
    assert consensus.verdict() is Verdict.BARELY_STABLE
    warning = run_warning(slow, ControllerChoice.CONSENSUS)
    assert warning is not None and "consensus: barely stable" in warning and "\n" not in warning
    assert run_warning(slow, ControllerChoice.JOINT) is None  # the joint run does not use K2
    assert run_warning(exp, ControllerChoice.CONSENSUS) is None


# ----------------------------------------------------------------------------------------- files


def test_write_keys_keeps_comments_and_validates(tmp_path: Path):
    path = tmp_path / "exp.toml"
    original = (EXPERIMENTS / "scenario1.toml").read_text()
    path.write_text(original)
    gains = place_consensus_poles(parse_poles("-0.1+0.2j,-0.1-0.2j,-0.03"), 0.1)
    exp = write_keys(path, {"consensus.k1": gains.k1, "consensus.k4": gains.k4}, "# by test")
    text = path.read_text()
    assert exp.consensus.k1 == gains.k1 and exp.consensus.k4 == 0.1
    assert load_experiment(path).consensus.k1 == gains.k1
    # every other line is untouched, the new ones carry the new comment at the old column
    old_lines, new_lines = original.splitlines(), text.splitlines()
    assert len(old_lines) == len(new_lines)
    changed = [(o, n) for o, n in zip(old_lines, new_lines, strict=True) if o != n]
    assert [n.split("=")[0].strip() for _, n in changed] == ["k1", "k4"]
    for old, new in changed:
        assert new.endswith("# by test") and new.index("#") == old.index("#")


def test_write_keys_refuses_an_invalid_result_and_leaves_the_file(tmp_path: Path):
    path = tmp_path / "exp.toml"
    path.write_text((EXPERIMENTS / "scenario1.toml").read_text())
    before = path.read_text()
    with pytest.raises(ExperimentError, match=r"\[consensus\] k1: must be > 0"):
        write_keys(path, {"consensus.k1": -1.0}, "# bad")
    assert path.read_text() == before
    with pytest.raises(ExperimentError, match="missing key"):
        write_keys(path, {"consensus.k9": 1.0}, "# bad")
    assert path.read_text() == before

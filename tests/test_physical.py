"""An imperfect world on numbers: actuator limits hold, sensor noise has its standard deviation, the
Dryden gusts have the Dryden spectrum, drag and the motors' lag follow their first-order laws, every
draw comes from [sim] seed, and every key at its default changes nothing."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import EXPERIMENTS, ROOT
from rvzcli.cli import app
from rvzcli.config.experiment import ExperimentError, load_experiment
from rvzcli.core import rng
from rvzcli.engine.loop import simulate
from rvzcli.engine.results import SENSOR_COLUMNS
from rvzcli.link.tlog import TlogWriter
from rvzcli.models import dryden, wind
from rvzcli.models import quadrotor as quad
from rvzcli.onboard import uav_autopilot as uap

DT = 0.005
S1 = load_experiment(EXPERIMENTS / "scenario1.toml")


def uav_params(**limits: float) -> np.ndarray:
    return uap.params_row(0.65, (7.5e-3, 7.5e-3, 1.3e-2), 0.23, 9.81, (100.0, 20.0, 25.0, 10.0), 0.3, **limits)


def tlog_sha(exp, controller: str, path) -> str:  # type: ignore[no-untyped-def]
    with TlogWriter(path) as tlog:
        simulate(exp, controller, tlog)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def columns(result, *names: str) -> np.ndarray:  # type: ignore[no-untyped-def]
    rows = np.asarray(result.timeseries)
    return rows[:, [result.columns.index(n) for n in names]]


# ------------------------------------------------------------------------------------ defaults


def test_every_new_key_at_its_default_value_writes_the_same_tlog(tmp_path):
    """max_tilt_rad = 35 degrees, no noise, still air, seed 0, spelt out: the file without them, byte for byte."""
    spelt = S1.replace({"uav.max_tilt_rad": math.radians(35.0), "sim.seed": 0,
                        "sensors.position_noise_m": [0.0, 0.0, 0.0], "wind.velocity_m_s": [0.0, 0.0, 0.0],
                        "uav.motor_time_constant_s": 0.0, "uav.drag_coefficient_kg_s": 0.0})
    assert tlog_sha(spelt, "consensus", tmp_path / "a.tlog") == tlog_sha(S1, "consensus", tmp_path / "b.tlog")


# ------------------------------------------------------------------------------------ actuators


@pytest.mark.parametrize(("tilt", "rate"), [(0.1, math.inf), (0.05, 0.2)])
def test_realised_tilt_and_body_rates_never_exceed_their_limits(tilt: float, rate: float):
    """Wild random acceleration setpoints (sigma 20 m/s^2, a new one every 0.2 s) for 50 s."""
    draws = np.random.default_rng(1)
    p, s = uav_params(max_tilt_rad=tilt, max_body_rate_rad_s=rate), quad.initial_state((0.0, 0.0, 5.0), 0.3)
    worst_tilt = worst_rate = 0.0
    for k in range(10_000):
        if k % 40 == 0:
            accel = draws.normal(0.0, 20.0, 3)
        uap.step(s, DT, accel, p)
        worst_tilt = max(worst_tilt, math.acos(math.cos(s[6]) * math.cos(s[8])))
        worst_rate = max(worst_rate, abs(s[7]), abs(s[9]), abs(s[11]))
    assert 0.9 * tilt < worst_tilt <= tilt  # reached, never exceeded
    assert worst_rate <= rate
    if math.isfinite(rate):
        assert worst_rate > 0.9 * rate


def test_the_thrust_limit_caps_the_climb_and_the_motors_lag_is_first_order():
    """Asked for 20 m/s^2 up with U1 <= 1.5 m g: the UAV climbs at 0.5 g. With a 0.1 s lag the thrust
    reaches 1 - 1/e of its step after 0.1 s."""
    p, s = uav_params(max_thrust_to_weight=1.5), quad.initial_state((0.0, 0.0, 5.0), 0.3)
    for _ in range(200):
        uap.step(s, DT, np.array([0.0, 0.0, 20.0]), p)
    assert s[quad.State.zd] == pytest.approx(0.5 * 9.81 * 200 * DT, rel=1e-9)
    p, s = uav_params(motor_time_constant_s=0.1), quad.initial_state((0.0, 0.0, 5.0), 0.3)
    hover = 0.65 * 9.81
    for _ in range(20):  # 0.1 s
        uap.step(s, DT, np.array([0.0, 0.0, 1.0]), p)
    step = 0.65 * 1.0
    assert (p[uap.Params.thrust_n] - hover) / step == pytest.approx(1.0 - math.exp(-1.0), rel=1e-6)


def test_ugv_speed_and_acceleration_never_exceed_their_limits():
    """Scenario 1 with max_speed 0.05 m/s and max_accel 0.01 m/s^2: the tracked point's speed between
    ticks (x_icr = x0: it moves with the applied velocity) stays within the limits; both were active."""
    exp = S1.replace({"ugv.max_speed_m_s": 0.05, "ugv.max_accel_m_s2": 0.01, "sim.duration_s": 60.0})
    result = simulate(exp, "consensus")
    xy = columns(result, "ugv_x_m", "ugv_y_m")
    velocity = np.diff(xy, axis=0) / exp.link.tick_s
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    assert speed.max() <= 0.05 * (1 + 1e-9) and speed.max() > 0.049
    change = np.hypot(*np.diff(velocity, axis=0).T) / exp.link.tick_s
    assert change.max() <= 0.01 * (1 + 1e-6)
    times = {m.name: m.value for m in result.metrics.rows() if m.name.startswith("limited_")}
    assert times["limited_ugv_speed_s"] > 10.0 and times["limited_ugv_accel_s"] > 1.0
    assert times["limited_uav_tilt_s"] == times["limited_uav_thrust_s"] == 0.0
    unlimited = simulate(S1.replace({"sim.duration_s": 1.0}), "consensus")
    assert not any(m.name.startswith("limited_") for m in unlimited.metrics.rows())  # metrics.csv as it was


# ------------------------------------------------------------------------------------ sensors


def noisy_run(seed: int, **sensors: object):  # type: ignore[no-untyped-def]
    keys = {f"sensors.{k}": v for k, v in sensors.items()}
    return simulate(S1.replace({**keys, "sim.seed": seed, "sim.duration_s": 150.0}), "consensus")


def test_position_noise_has_its_standard_deviation_and_the_truth_is_kept_beside_it():
    sigma = (0.02, 0.03, 0.05)
    result = noisy_run(7, position_noise_m=list(sigma), velocity_noise_m_s=[0.01, 0.01, 0.01])
    assert set(SENSOR_COLUMNS) <= set(result.columns)
    error = columns(result, "reported_uav_x_m", "reported_uav_y_m", "reported_uav_z_m") - \
        columns(result, "uav_x_m", "uav_y_m", "uav_z_m")
    assert len(error) > 7000
    assert error.std(axis=0, ddof=1) == pytest.approx(sigma, rel=0.05)
    assert np.abs(error.mean(axis=0)).max() < 4 * max(sigma) / math.sqrt(len(error))
    velocity = columns(result, "reported_uav_vx_m_s") - columns(result, "uav_vx_m_s")
    assert velocity.std(ddof=1) == pytest.approx(0.01, rel=0.05)
    ugv = columns(result, "reported_ugv_x_m") - columns(result, "ugv_x_m")
    assert ugv.std(ddof=1) == pytest.approx(0.02, rel=0.05)
    assert abs(np.corrcoef(ugv[:, 0], error[:, 0])[0, 1]) < 0.05  # each vehicle its own stream


def test_the_bias_is_a_random_walk_of_its_intensity():
    """No white noise: reported - true is the bias alone; its steps have std s sqrt(tick)."""
    result = noisy_run(3, position_bias_walk_m_sqrt_s=0.004)
    bias = columns(result, "reported_uav_x_m", "reported_uav_y_m", "reported_uav_z_m") - \
        columns(result, "uav_x_m", "uav_y_m", "uav_z_m")
    steps = np.diff(bias, axis=0).ravel()
    assert steps.std(ddof=1) == pytest.approx(0.004 * math.sqrt(0.02), rel=0.05)


def test_same_seed_same_tlog_other_seed_other_tlog(tmp_path):
    exp = S1.replace({"sensors.position_noise_m": [0.01, 0.01, 0.01], "sim.duration_s": 5.0,
                      "wind.turbulence_intensity_m_s": [0.5, 0.5, 0.2], "uav.drag_coefficient_kg_s": 0.2})
    a = tlog_sha(exp.replace({"sim.seed": 11}), "joint", tmp_path / "a.tlog")
    assert a == tlog_sha(exp.replace({"sim.seed": 11}), "joint", tmp_path / "b.tlog")
    assert a != tlog_sha(exp.replace({"sim.seed": 12}), "joint", tmp_path / "c.tlog")


UNCOMPILED = """
import hashlib, sys
from pathlib import Path
from rvzcli.config.experiment import load_experiment
from rvzcli.engine.loop import simulate
from rvzcli.link.tlog import TlogWriter
exp = load_experiment(Path(sys.argv[1])).replace({OVERRIDES})
with TlogWriter(Path(sys.argv[2])) as tlog:
    simulate(exp, "consensus", tlog)
print(hashlib.sha256(Path(sys.argv[2]).read_bytes()).hexdigest())
"""
OVERRIDES = {"sim.duration_s": 1.0, "sim.seed": 5, "sensors.position_noise_m": [0.01, 0.02, 0.03],
             "sensors.velocity_bias_walk_m_s_sqrt_s": 0.01, "wind.velocity_m_s": [1.0, 0.5, 0.0],
             "wind.turbulence_intensity_m_s": [0.5, 0.4, 0.2], "uav.drag_coefficient_kg_s": 0.3,
             "uav.motor_time_constant_s": 0.02, "uav.max_tilt_rad": 0.02, "ugv.max_accel_m_s2": 0.05}


def test_noise_wind_and_limits_write_the_same_bytes_uncompiled(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(UNCOMPILED.replace("{OVERRIDES}", repr(OVERRIDES)))
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, str(script), str(EXPERIMENTS / "scenario1.toml"), str(tmp_path / "u.tlog")],
                         env=env, capture_output=True, text=True, timeout=300, check=True).stdout.split()[-1]
    assert out == tlog_sha(S1.replace(OVERRIDES), "consensus", tmp_path / "c.tlog")


# --------------------------------------------------------------------------------------- wind


def test_dryden_gusts_have_the_dryden_spectrum():
    """2^20 steps (87 min at 5 ms) of the engine's compiled filter step; Welch PSD averaged over
    octave bands from 0.02 Hz to 20 Hz within 10 % of MIL-F-8785C's spectra (one-sided in omega, so
    Welch's one-sided PSD in Hz divided by 2 pi)."""
    from scipy.signal import welch

    sigma, scale, airspeed = (1.0, 0.8, 0.5), (36.5, 36.5, 5.0), 2.0
    rows = dryden.filters(sigma, scale, airspeed, DT)
    key = rng.stream_key(3, 0)
    out = np.zeros((2**20, 3))
    wind.gust_record(rows, key, dryden.initial_state(sigma, scale, airspeed, key), out)
    for axis in range(3):
        f, pxx = welch(out[:, axis], fs=1 / DT, nperseg=2**15)
        model = dryden.psd(2 * math.pi * f, sigma[axis], scale[axis], airspeed, axis)
        for low in 0.02 * 2.0 ** np.arange(10):
            band = (f >= low) & (f < 2 * low)
            assert pxx[band].mean() / (2 * math.pi) == pytest.approx(model[band].mean(), rel=0.10), (axis, low)
        # the variance: a record of 290 correlation times T_u = L_u / V estimates it to about 10 %
        assert out[:, axis].var() == pytest.approx(sigma[axis] ** 2, rel=0.25)


def test_drag_pulls_a_hovering_uav_to_the_wind_speed():
    """Zero commanded acceleration, wind 2 m/s east, c = 0.3 kg/s: v(t) = w (1 - exp(-c t / m))."""
    p, s = uav_params(drag_kg_s=0.3), quad.initial_state((0.0, 0.0, 5.0), 0.3)
    p[uap.Params.wind_x_m_s] = 2.0
    for _ in range(400):
        uap.step(s, DT, np.zeros(3), p)
    assert s[quad.State.xd] == pytest.approx(2.0 * (1 - math.exp(-0.3 * 2.0 / 0.65)), rel=1e-3)


def test_wind_needs_drag_and_bad_values_are_one_line(tmp_path):
    with pytest.raises(ExperimentError, match=r"\[wind\]: the wind acts on a UAV through its drag"):
        S1.replace({"wind.velocity_m_s": [1.0, 0.0, 0.0]})
    bad = tmp_path / "bad.toml"
    bad.write_text((EXPERIMENTS / "scenario1.toml").read_text().replace(
        "yaw_kd_1_s = 10.0", "yaw_kd_1_s = 10.0\nmax_tilt_rad = 2.0"))
    result = CliRunner().invoke(app, ["simulate", str(bad), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2
    assert result.output.strip().endswith("[uav] max_tilt_rad: must be strictly between 0 and 1.5708, got 2")


@pytest.mark.parametrize("controller", ["consensus", "joint"])
def test_a_steady_wind_leaves_the_offset_the_linear_loop_predicts(controller: str):
    """No integral action: the drag force c w is a constant input disturbance, so the UAV settles
    where its own gain on e = p_a - p_g balances it: e = (c / m) w / K3 (eq. 17), or / K_jc[1][0]
    (eq. 13); 0.1 m/s of wind keeps it 0.77 m (0.43 m) off its UGV, so it never lands."""
    from rvzcli.control.gains import lqr_gain

    exp = S1.replace({"wind.velocity_m_s": [0.1, 0.0, 0.0], "uav.drag_coefficient_kg_s": 0.2,
                      "sim.duration_s": 600.0})
    result = simulate(exp, controller)
    assert result.metrics.termination.name == "TIME_LIMIT"
    gain = exp.consensus.k3 if controller == "consensus" else lqr_gain(exp.joint.lqr_q, exp.joint.lqr_r)[1][0]
    e_x, e_y = columns(result, "e_x_m", "e_y_m")[-1]
    assert e_x == pytest.approx(0.2 / 0.65 * 0.1 / gain, rel=1e-3)
    assert abs(e_y) < 1e-4


def test_robustness_runs_both_controllers_on_every_draw_and_resumes(tmp_path):
    from rvzcli.studies.sweep import read_table

    out = tmp_path / "rob"
    runner = CliRunner()
    args = ["robustness", str(EXPERIMENTS / "scenario1.toml"), "--runs", "2", "--seed", "4", "-j", "1", "-q",
            "--sample", "sensors.position_noise_m=uniform(0,0.02)", "--sample", "ugv.max_speed_m_s=choice(0.1,0.2)",
            "--sample", "sim.duration_s=10", "--out", str(out)]
    result = runner.invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    rows = read_table(out / "sweep.csv")
    assert [r["controller"] for r in rows] == ["joint", "consensus"] * 2
    assert rows[0]["sensors.position_noise_m"] == rows[1]["sensors.position_noise_m"]  # paired draws
    noise = [float(r["sensors.position_noise_m"].strip("[]").split(",")[0]) for r in rows]
    assert all(0 <= v <= 0.02 for v in noise) and len(set(noise)) == 2
    assert {r["ugv.max_speed_m_s"] for r in rows} <= {"0.1", "0.2"} and "limited_ugv_speed_s" in rows[0]
    summary = (out / "robustness.csv").read_text().splitlines()
    assert summary[0].startswith("controller,runs,landed,success_rate,landing_time_s_p5")
    assert [line.split(",")[:3] for line in summary[1:]] == [["joint", "2", "0"], ["consensus", "2", "0"]]
    assert (out / "robustness.png").stat().st_size > 10_000
    again = runner.invoke(app, ["robustness", "--resume", str(out), "-q"], catch_exceptions=False)
    assert again.exit_code == 0 and read_table(out / "sweep.csv") == rows
    bad = runner.invoke(app, [*args[:-2], "--sample", "consensus.k1=normal(0)", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and bad.output.startswith("error: --sample consensus.k1=normal(0): normal() takes")


@pytest.mark.parametrize("scenario", [1, 2])
def test_with_a_real_quadrotor_and_rover_both_controllers_still_land(scenario: int):
    """experiments/scenarioN-iris-jackal.toml: the paper's scenario with the limits of a 3DR Iris and a
    Clearpath Jackal. The paper's gains ask for far less than these vehicles give, so both still land,
    within 1 % of the unlimited run's time (README: "An imperfect world")."""
    limited = load_experiment(EXPERIMENTS / f"scenario{scenario}-iris-jackal.toml")
    free = load_experiment(EXPERIMENTS / f"scenario{scenario}.toml")
    for controller in ("joint", "consensus"):
        a, b = simulate(limited, controller).metrics, simulate(free, controller).metrics
        assert a.termination.name == "LANDED" and a.collision is None
        assert a.landing_time_s == pytest.approx(b.landing_time_s, rel=0.01)

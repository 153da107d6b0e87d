"""The one engine: compiled and uncompiled give the same bytes; impossible values get one clear
outcome; several pairs fly as the single pair does; controllers are plug-ins (one file each)."""

from __future__ import annotations

import hashlib
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import EXPERIMENTS, ROOT, scenario, shortened
from rvzcli.cli import app
from rvzcli.config.experiment import ExperimentError, load_experiment, parse_experiment
from rvzcli.control import registry
from rvzcli.engine.loop import simulate
from rvzcli.engine.metrics import Termination
from rvzcli.link.tlog import TlogWriter
from rvzcli.reporting.logread import TlogReader

runner = CliRunner()
GOLDEN_TLOGS = {  # regression guards: the four `rvz compare` runs as rvz wrote them before the one engine
    "scenario1-consensus": "c097b1f38380b0d2059a7a6cb931fa1612879c297e9b3e1a2ce83b2ec541ebc8",
    "scenario1-joint": "718322c821b6eef00b162d463910ec5558f81f38446ef3bd5e129ac06ee5c6f0",
    "scenario2-consensus": "8900d63b47915dcf9c36f3531ff5567dbb0d18ab1078b419bd91e7e86964bf99",
    "scenario2-joint": "f8620ee3b5d33852d3c415c4e715a6c390e781c9f00adc16b9a3c626949943e4",
}
WRITE_TLOG = """
import hashlib, sys
from pathlib import Path
from rvzcli.config.experiment import load_experiment
from rvzcli.engine.loop import simulate
from rvzcli.link.tlog import TlogWriter
for name in sys.argv[1:]:
    scenario, controller = name.split("-")
    out = Path(sys.argv[0]).parent / f"{name}.tlog"
    with TlogWriter(out) as tlog:
        simulate(load_experiment(Path("experiments") / f"{scenario}.toml"), controller, tlog)
    print(name, hashlib.sha256(out.read_bytes()).hexdigest())
"""


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_compiled_engine_writes_the_golden_tlogs(tmp_path):
    for name, digest in GOLDEN_TLOGS.items():
        scenario_name, controller = name.split("-")
        with TlogWriter(tmp_path / f"{name}.tlog") as tlog:
            simulate(load_experiment(EXPERIMENTS / f"{scenario_name}.toml"), controller, tlog)
        assert _sha(tmp_path / f"{name}.tlog") == digest, name


def test_uncompiled_engine_writes_the_same_bytes(tmp_path):
    """NUMBA_DISABLE_JIT=1 runs every rule as plain Python (CPython's own norm in place of its
    compiled port): the four compare runs give the compiled engine's tlogs, byte for byte."""
    script = tmp_path / "write.py"
    script.write_text(WRITE_TLOG)
    env = {"NUMBA_DISABLE_JIT": "1", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)}
    names = list(GOLDEN_TLOGS)
    workers = [subprocess.Popen([sys.executable, str(script), *names[i::2]], cwd=ROOT, env=env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE) for i in range(2)]
    printed = {}
    for worker in workers:
        out, err = worker.communicate(timeout=600)
        assert worker.returncode == 0, err[-2000:]
        printed.update(line.split() for line in out.splitlines())
    assert printed == GOLDEN_TLOGS


def _file_with(replacements: dict[str, str]) -> str:
    text = (EXPERIMENTS / "scenario1.toml").read_text()
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


def test_a_link_rate_above_1khz_is_refused_in_one_line(tmp_path):
    """time_boot_ms counts milliseconds: at 2,500 Hz ticks would share a stamp (and the vehicles' time
    order checks would refuse most setpoints), so the rate is refused before anything runs."""
    text = _file_with({"rate_hz = 50.0": "rate_hz = 2500.0", "step_s = 0.005": "step_s = 0.0004"})
    path = tmp_path / "fast.toml"
    path.write_text(text)
    with pytest.raises(ExperimentError, match=r"\[link\] rate_hz: must be > 0 and at most 1000"):
        parse_experiment(text, str(path))
    result = runner.invoke(app, ["simulate", str(path), "--out", str(tmp_path / "run"), "-q"])
    assert result.exit_code == 2 and "at most 1000" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "run").exists()


def test_a_value_the_wire_cannot_carry_ends_the_run_as_diverged(tmp_path):
    """A 1e6 attitude gain makes the UAV's state explode; once a telemetry value overflows float32
    (as pymavlink refuses to pack it) the run ends, diverged, with every packet before it whole."""
    exp = parse_experiment(_file_with({"attitude_kp_1_s2 = 100.0": "attitude_kp_1_s2 = 1e6"}), "gain.toml")
    with TlogWriter(tmp_path / "run.tlog") as tlog:
        result = simulate(exp, "consensus", tlog)
    m = result.metrics
    assert m.termination in (Termination.UNREPRESENTABLE, Termination.DIVERGED)
    assert m.termination.value.startswith("diverged") and m.detail is not None and "t = " in m.detail
    assert m.end_time_s < 5.0
    reader = TlogReader(tmp_path / "run.tlog")
    assert len(list(reader.messages())) == result.packets
    assert not reader.account.skipped and reader.account.truncated_bytes == 0


def test_a_huge_duration_costs_nothing_until_it_is_used():
    """[sim] duration_s = 1e9: no buffer grows with the duration; the run lands as usual."""
    exp = scenario(1)
    long = parse_experiment((EXPERIMENTS / "scenario1.toml").read_text().replace(
        "duration_s = 400.0", "duration_s = 1e9"), "long.toml")
    result, reference = simulate(long, "consensus"), simulate(exp, "consensus")
    assert result.metrics.landing_time_s == reference.metrics.landing_time_s
    assert len(result.timeseries) == len(reference.timeseries)


@pytest.mark.parametrize("controller", ["consensus", "joint"])
def test_three_pairs_100_m_apart_fly_the_single_pairs_trajectories(controller):
    """Each pair of experiments/three-pairs.toml is scenario 1 moved 100 m east per pair, with its own
    obstacles and rendezvous point. Pair 1 flies scenario 1 bit for bit; pairs 2 and 3 to the float32
    resolution of their telemetry at x = 100 and 200 m (1e-5 m): that rounding is the only difference."""
    fleet = simulate(load_experiment(EXPERIMENTS / "three-pairs.toml"), controller)
    single = simulate(scenario(1), controller)
    rows, reference = np.asarray(fleet.timeseries), np.asarray(single.timeseries)
    assert fleet.pairs == 3 and fleet.metrics.termination is Termination.LANDED
    for p, pair in enumerate(fleet.metrics.pairs):
        assert pair.landing_time_s == pytest.approx(single.metrics.landing_time_s, abs=0.021)  # one tick
        assert pair.effort_ugv_total == pytest.approx(single.metrics.effort_ugv_total, rel=1e-4)
        mine = rows[rows[:, 1] == p + 1][:len(reference)]
        shifted = mine[:, 2:].copy()
        shifted[:, [0, 3]] -= 100.0 * p  # uav_x_m, ugv_x_m
        tolerance = 0.0 if p == 0 else 5e-5
        assert np.abs(shifted[:, :6] - reference[:, 1:7]).max() <= tolerance
    assert fleet.metrics.landing_time_s == max(p.landing_time_s for p in fleet.metrics.pairs)


def test_the_plug_ins_are_listed_without_being_imported():
    assert {"consensus", "joint", "leader_follower"} <= set(registry.names())
    result = runner.invoke(app, ["simulate", "--help"])
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    for name in registry.names():
        assert name in text


def test_a_third_controller_runs_from_its_one_file():
    """rvzcli/control/plugins/leader_follower.py is the whole of it: its UGV drives to p_r alone."""
    result = simulate(scenario(1), "leader_follower")
    m = result.metrics
    assert m.termination is Termination.LANDED and m.final_uav_to_rendezvous_m < 0.1
    consensus = simulate(scenario(1), "consensus").metrics
    assert m.effort_ugv_total < consensus.effort_ugv_total  # it never steers toward the UAV


def test_a_plain_python_plug_in_flies_through_the_same_engine(tmp_path):
    plugin = EXPERIMENTS / "python_controller.py"
    assert not registry.get(str(plugin)).compiled
    exp = shortened(scenario(1), 30.0)
    with TlogWriter(tmp_path / "run.tlog") as tlog:
        result = simulate(exp, str(plugin), tlog)
    rows = np.asarray(result.timeseries)
    speed = np.hypot(rows[:, 11] + rows[:, 13], rows[:, 12] + rows[:, 14])  # the UGV's u + oa
    assert result.setpoints_accepted == 2 * len(rows) and result.setpoints_rejected == 0
    assert np.hypot(rows[1:, 11], rows[1:, 12]).max() <= 0.08 + 1e-12  # its own term is limited
    assert speed.max() < 0.2 and math.isfinite(result.metrics.effort_ugv_total)


def test_an_unknown_controller_or_a_broken_plug_in_is_one_line(tmp_path):
    result = runner.invoke(app, ["simulate", "--controller", "pid", "--out", str(tmp_path / "a"), "-q"])
    assert result.exit_code == 2 and "unknown controller 'pid'" in result.output
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('not a controller')\n")
    result = runner.invoke(app, ["simulate", "--controller", str(broken), "--out", str(tmp_path / "b"), "-q"])
    assert result.exit_code == 2 and "RuntimeError: not a controller" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


@pytest.mark.parametrize("controller", ["consensus", "joint"])
def test_a_metrics_only_run_has_the_same_metrics_and_no_rows(controller):
    """`simulate(..., timeseries=False)` (a sweep's runs) records no rows and changes no metric."""
    exp = shortened(scenario(2), 30.0)
    full, metrics_only = simulate(exp, controller), simulate(exp, controller, timeseries=False)
    assert len(full.timeseries) == 1500 and len(metrics_only.timeseries) == 0  # 30 s at 50 Hz
    assert [(m.name, m.value) for m in metrics_only.metrics.rows()] == \
        [(m.name, m.value) for m in full.metrics.rows()]
    assert metrics_only.packets == full.packets

"""The time-effort trade-off: design families, the Pareto front, where the base gains stand, and
`rvz tradeoff` end to end (tiny and short)."""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import scenario
from rvzcli.analysis.poles import PoleInfo, consensus_poles
from rvzcli.cli import app
from rvzcli.engine.loop import ControllerChoice
from rvzcli.studies.sweep import PLAN_FILE, TABLE_FILE
from rvzcli.studies.tradeoff import (
    PAPER_CONSENSUS_GAINS,
    TRADEOFF_FIGURE,
    TRADEOFF_TABLE,
    ConsensusFamily,
    EffortKind,
    JointFamily,
    TradeoffPoint,
    analyse,
    assess,
    consensus_designs,
    joint_designs,
    pareto_front,
    tradeoff_runs,
)

runner = CliRunner()


def point(run: int, time_s: float, effort: float, termination: str = "landed", base: bool = False) -> TradeoffPoint:
    return TradeoffPoint(run, "consensus", base, "", "", "", termination, time_s, effort)


def test_the_front_is_the_non_dominated_landed_points():
    points = [point(0, 160, 0.7), point(1, 150, 0.9), point(2, 170, 0.6), point(3, 155, 1.2),  # 3: beaten by 1
              point(4, 140, 2.0), point(5, 100, 0.1, termination="time_limit"), point(6, 150, 0.95)]
    front = pareto_front(points)
    assert [p.run for p in front] == [2, 0, 1, 4]
    # along the front effort rises while landing time falls
    assert all(a.effort < b.effort and a.landing_time_s > b.landing_time_s for a, b in itertools.pairwise(front))


def test_a_dominated_base_says_how_much_it_could_gain():
    base = point(0, 160, 1.0, base=True)
    others = [point(1, 150, 0.9), point(2, 140, 1.0), point(3, 120, 3.0), point(4, 165, 0.5)]
    result = assess(base, [base, *others])
    assert not result.on_front and result.dominated_by == 2
    assert result.faster_at_no_more_effort.run == 2 and result.time_saving_s == pytest.approx(20.0)
    assert result.cheaper_at_no_more_time.run == 1 and result.effort_saving == pytest.approx(0.1)
    lone = assess(base, [base, point(3, 120, 3.0)])
    assert lone.on_front and lone.time_saving_s == 0.0 and lone.faster_at_no_more_effort is None


def test_consensus_designs_are_realisable_placements_around_the_file_poles():
    exp = scenario(1)
    family = ConsensusFamily(count=40, seed=3)
    designs = consensus_designs(exp, family)
    assert len(designs) == 40 and designs == consensus_designs(exp, family)
    omega0 = abs(consensus_poles(PAPER_CONSENSUS_GAINS)[1])
    real0 = consensus_poles(PAPER_CONSENSUS_GAINS)[0].real
    for poles, gains in designs:
        assert min(gains.k1, gains.k2, gains.k3) > 0 and gains.k4 == exp.consensus.k4
        got = np.sort_complex(np.array(consensus_poles(gains)))
        assert got == pytest.approx(np.sort_complex(np.array(poles)), abs=1e-9)
        complex_pair = [p for p in poles if p.imag != 0]
        if complex_pair:
            info = PoleInfo(complex_pair[0])
            assert 0.5 * omega0 <= info.natural_frequency_rad_s <= 2.0 * omega0 + 1e-12
            assert 0.3 <= info.damping_ratio <= 1.0
            real = next(p for p in poles if p.imag == 0).real
            assert 3.0 * real0 <= real <= 0.5 * real0


def test_joint_designs_scale_the_file_r():
    exp = scenario(1)
    grid = joint_designs(exp, JointFamily(rho_points=3, split_points=2))
    assert len(grid) == 6
    rho, w, r = grid[0]
    assert (rho, w) == pytest.approx((0.1, 0.25))
    assert r == pytest.approx((0.1 * 63.48, 0.1 * 0.25 * 137.43))


def test_the_runs_start_with_the_base_points():
    runs = tradeoff_runs(scenario(1), ConsensusFamily(count=3), JointFamily(rho_points=2, split_points=1), 20.0)
    assert [(r.controller, r.tags["base"]) for r in runs[:2]] == [(ControllerChoice.CONSENSUS, "yes"),
                                                                  (ControllerChoice.JOINT, "yes")]
    assert runs[0].overrides == {"sim.duration_s": 20.0} and runs[0].tags["design"] == "paper's gains"
    assert len(runs) == 2 + 3 + 2 and [r.run for r in runs] == list(range(7))
    assert set(runs[2].overrides) == {"consensus.k1", "consensus.k2", "consensus.k3", "sim.duration_s"}
    assert set(runs[-1].overrides) == {"joint.lqr_r", "sim.duration_s"}


def test_analysis_reads_the_chosen_effort():
    rows = [{"run": "0", "controller": "consensus", "base": "yes", "termination": "landed",
             "landing_time_s": "160.0", "effort_ugv_total": "0.5", "effort_uav_total": "0.2",
             "effort_ugv_controller": "0.7", "effort_uav_controller": "0.25"},
            {"run": "1", "controller": "consensus", "base": "", "termination": "landed",
             "landing_time_s": "150.0", "effort_ugv_total": "0.4", "effort_uav_total": "0.2",
             "effort_ugv_controller": "0.8", "effort_uav_controller": "0.2"}]
    total = analyse(rows, EffortKind.TOTAL)[0]
    assert total.base.base.effort == pytest.approx(0.7) and total.base.dominated_by == 1
    controller = analyse(rows, EffortKind.CONTROLLER)[0]
    assert controller.base.base.effort == pytest.approx(0.95) and controller.base.on_front


def test_tradeoff_command_end_to_end(tmp_path: Path):
    out = tmp_path / "t"
    result = runner.invoke(app, ["tradeoff", "--consensus-count", "2", "--joint-rho-points", "1",
                                 "--joint-split-points", "1", "--duration", "12", "--out", str(out), "-j", "2",
                                 "-q"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "did not land" in result.output  # 12 s is far too short to land
    assert (out / TRADEOFF_FIGURE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with (out / TRADEOFF_TABLE).open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 5 and {r["termination"] for r in rows} == {"time_limit"}
    assert all(math.isnan(float(r["landing_time_s"])) and r["on_front"] == "" for r in rows)
    # re-analysing a finished trade-off runs nothing again
    before = (out / TABLE_FILE).read_bytes()
    again = runner.invoke(app, ["tradeoff", "--resume", str(out), "--effort", "controller", "-q"],
                          catch_exceptions=False)
    assert again.exit_code == 0 and (out / TABLE_FILE).read_bytes() == before
    assert (out / PLAN_FILE).exists()
    refused = runner.invoke(app, ["tradeoff", "--resume", str(out), "--duration", "5"])
    assert refused.exit_code == 2 and "drop --duration" in refused.output


def base_consensus_tags(exp) -> dict[str, str]:
    (first,) = [r for r in tradeoff_runs(exp, ConsensusFamily(count=0), JointFamily(0, (1, 1), 0))
                if r.controller is ControllerChoice.CONSENSUS]
    return first.tags


@pytest.mark.parametrize("key", ["k1", "k2", "k3", "k4"])
def test_base_gains_are_labelled_as_the_papers_only_when_they_are(key: str):
    exp = scenario(1)
    tags = base_consensus_tags(exp)
    # the paper's gains of Sec. IV, typed here: K1 0.03, K2 0.034, K3 0.04, K4 0.2
    assert (exp.consensus.k1, exp.consensus.k2, exp.consensus.k3, exp.consensus.k4) == (0.03, 0.034, 0.04, 0.2)
    assert tags["design"] == "paper's gains" and tags["base"] == "yes"
    assert tags["gains"] == "K1=0.03 K2=0.034 K3=0.04"  # K4 is held fixed by the family
    # any one gain changed, even slightly, is the file's own design
    changed = getattr(exp.consensus, key) * 1.01
    other = dataclasses.replace(exp, consensus=dataclasses.replace(exp.consensus, **{key: changed}))
    other_tags = base_consensus_tags(other)
    assert other_tags["design"] == "file's gains"
    if key != "k4":
        assert f"{key.upper()}={changed:.4g}" in other_tags["gains"].split()
    # a change elsewhere in the file (p_r) leaves the gains the paper's
    moved = dataclasses.replace(exp, rendezvous=dataclasses.replace(exp.rendezvous, point_m=(5.0, 4.0, 0.5)))
    assert base_consensus_tags(moved)["design"] == "paper's gains"

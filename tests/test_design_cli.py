"""`rvz tune consensus`, `rvz tune joint`, `rvz stability` and the simulate warning, through CliRunner."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import EXPERIMENTS
from rvzcli.cli import app
from rvzcli.config.experiment import load_experiment

runner = CliRunner()
PAPER_POLES = "-0.11717+0.17922j,-0.11717-0.17922j,-0.029663"


def invoke(*args: str):
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert "Traceback" not in result.output
    return result


@pytest.mark.parametrize("command", [["tune", "consensus"], ["tune", "joint"], ["stability"], ["sweep"],
                                     ["tradeoff"]])
def test_help_explains_every_option(command: list[str]):
    result = invoke(*command, "--help")
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    options = {"consensus": ["--poles", "--k4", "--write"], "joint": ["--q", "--r", "--k-r", "--write"],
               "stability": ["--margin"],
               "sweep": ["--set", "--sample", "--seed", "--controller", "--jobs", "--cluster", "--out",
                         "--keep-tlogs", "--resume", "--quiet"],
               "tradeoff": ["--consensus-count", "--joint-rho-points", "--effort", "--jobs", "--cluster",
                            "--resume"]}[command[-1]]
    for option in options:
        assert option in text


def test_tune_consensus_recovers_the_paper_gains():
    # the poles written as the first option's value, with its leading minus sign
    result = invoke("tune", "consensus", "--poles", PAPER_POLES, "--k4", "0.2")
    assert result.exit_code == 0
    lines = {line.split()[0]: line.split()[1] for line in result.output.splitlines()
             if line.split() and line.split()[0] in ("K1", "K2", "K3", "K4")}
    assert [round(float(lines[k]), 4) for k in ("K1", "K2", "K3", "K4")] == [0.03, 0.034, 0.04, 0.2]


def consensus_poles_printed(output: str) -> list[complex]:
    """The pole column of `rvz stability`'s consensus table, sorted by real then imaginary part."""
    lines = output.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.strip().startswith("consensus: eq. (22)"))
    end = next(i for i, ln in enumerate(lines) if i > start and ln.strip().startswith("joint:"))
    poles = []
    for line in lines[start:end]:
        first = line.split()[0] if line.split() else ""
        try:
            poles.append(complex(first))
        except ValueError:
            continue
    return sorted(poles, key=lambda p: (p.real, p.imag))


def test_tune_consensus_writes_the_file(tmp_path: Path):
    path = tmp_path / "exp.toml"
    path.write_text((EXPERIMENTS / "scenario1.toml").read_text())
    result = invoke("tune", "consensus", "--poles=-0.2+0.2j,-0.2-0.2j,-0.05", "--k4", "0.25", "--write", str(path))
    assert result.exit_code == 0 and "wrote consensus" in result.output
    exp = load_experiment(path)
    assert exp.consensus.k4 == 0.25
    text = path.read_text()
    assert "# rvz tune consensus --poles=-0.2+0.2j,-0.2-0.2j,-0.05 --k4=0.25" in text
    assert "# paper: p_a0" in text  # other comments kept
    # by hand: (s + 0.05)((s + 0.2)^2 + 0.2^2) = s^3 + 0.45 s^2 + 0.1 s + 0.004, and eq. (23) with K4 = 0.25:
    # K3 = c1 - K4 (c2 - K4) = 0.05, K2 = c0 / K3 = 0.08, K1 = c2 - K4 - K2 = 0.12
    assert (exp.consensus.k1, exp.consensus.k2, exp.consensus.k3) == pytest.approx((0.12, 0.08, 0.05), abs=1e-12)
    stability = invoke("stability", str(path))
    assert stability.exit_code == 0
    assert consensus_poles_printed(stability.output) == pytest.approx(
        sorted([-0.05, complex(-0.2, 0.2), complex(-0.2, -0.2)], key=lambda p: (p.real, p.imag)), abs=1e-5)
    assert "consensus: stable (slowest pole -0.05 1/s, time constant 20 s)" in stability.output


@pytest.mark.parametrize(("args", "message"), [
    (["--poles=-0.1+0.2j,-0.1-0.2j,-0.03"], "K1 = c2 - K4 - K2 = 0"),
    (["--poles=-0.1+0.2j,-0.1-0.3j,-0.03"], "no conjugate partner"),
    (["--poles=0.1,-0.2,-0.3"], "open left half-plane"),
    (["--poles=-0.1,-0.2"], "exactly 3 poles"),
    (["--poles=-0.1,x,-0.3"], "cannot read the pole"),
])
def test_tune_consensus_refusals_are_one_line(args: list[str], message: str, tmp_path: Path):
    path = tmp_path / "exp.toml"
    path.write_text((EXPERIMENTS / "scenario1.toml").read_text())
    before = path.read_text()
    result = invoke("tune", "consensus", *args, "--write", str(path))
    assert result.exit_code == 2
    assert message in result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:")
    assert path.read_text() == before


def test_tune_consensus_write_needs_a_valid_file(tmp_path: Path):
    result = invoke("tune", "consensus", f"--poles={PAPER_POLES}", "--write", str(tmp_path / "none.toml"))
    assert result.exit_code == 2 and "no such file" in result.output


def test_tune_joint_prints_gains_and_both_pole_sets(tmp_path: Path):
    result = invoke("tune", "joint", "--q", "1,1", "--r", "63.48,137.43")
    assert result.exit_code == 0
    text = result.output
    assert "-0.0683793" in text and "0.373177" in text  # K_jc
    assert "without K_r" in text and "with K_r = 0.045" in text
    assert "-0.037453" in text  # the slow pole that K_r adds
    path = tmp_path / "exp.toml"
    path.write_text((EXPERIMENTS / "scenario1.toml").read_text())
    written = invoke("tune", "joint", "--q", "1,2", "--r", "10,20", "--k-r", "0.05", "--write", str(path))
    assert written.exit_code == 0
    joint = load_experiment(path).joint
    assert (joint.lqr_q, joint.lqr_r, joint.k_r) == ((1.0, 2.0), (10.0, 20.0), 0.05)


@pytest.mark.parametrize(("args", "message"), [
    (["--q", "1", "--r", "1,1"], "--q: give the two diagonal entries"),
    (["--q", "1,1", "--r", "1,0"], "--r: every entry must be finite and > 0"),
    (["--q", "1,1", "--r", "1,1", "--k-r", "-1"], "K_r must be"),
])
def test_tune_joint_errors(args: list[str], message: str):
    result = invoke("tune", "joint", *args)
    assert result.exit_code == 2 and message in result.output


def test_stability_report_on_the_paper_gains():
    result = invoke("stability", str(EXPERIMENTS / "scenario1.toml"))
    assert result.exit_code == 0
    text = result.output
    for fragment in ("-0.029663", "-0.11717+0.17922j", "0.5472", "33.71", "consensus: stable",
                     "joint: stable", "descent: stable"):
        assert fragment in text
    bad = invoke("stability", "missing.toml")
    assert bad.exit_code == 2 and "no such file" in bad.output


def test_simulate_warns_before_barely_stable_gains(tmp_path: Path, short_experiment_file: Path):
    slow = tmp_path / "slow.toml"
    slow.write_text(short_experiment_file.read_text().replace("k2 = 0.034 ", "k2 = 0.001 "))
    result = invoke("simulate", str(slow), "--out", str(tmp_path / "run"), "-q")
    assert result.exit_code == 0
    warnings = [line for line in result.output.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "consensus: barely stable" in warnings[0]
    quiet = invoke("simulate", str(short_experiment_file), "--out", str(tmp_path / "run2"), "-q")
    assert "warning:" not in quiet.output
    margin = invoke("stability", str(slow), "--margin", "0.0001")
    assert "consensus: stable" in margin.output

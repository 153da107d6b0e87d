"""Experiment files: the paper's files load; every kind of bad input is one clear line, exit 2."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import EXPERIMENTS
from rvzcli.cli import app
from rvzcli.config.experiment import ExperimentError, load_experiment, parse_experiment, to_toml
from rvzcli.core.frames import Geodetic

SCENARIO1 = (EXPERIMENTS / "scenario1.toml").read_text()


def test_paper_files_load_with_the_paper_values():
    s1 = load_experiment(EXPERIMENTS / "scenario1.toml")
    s2 = load_experiment(EXPERIMENTS / "scenario2.toml")
    assert s1.uav.position_m == (5.0, 4.0, 5.0)
    assert s1.ugv.position_m == (0.0, 1.0)
    assert s1.rendezvous.point_m == (5.0, 2.0, 0.0)
    assert [o.position_m for o in s1.obstacles] == [(1.5, 1.6, 0.0), (3.5, 3.0, 5.6)]
    assert (s1.consensus.k1, s1.consensus.k2, s1.consensus.k3, s1.consensus.k4) == (0.03, 0.034, 0.04, 0.2)
    assert (s1.avoidance.fcr, s1.avoidance.safe_distance_m) == (0.03, 1.0)
    assert (s1.descent.kp, s1.descent.kd, s1.joint.k_r) == (0.02, 0.48, 0.045)
    assert len(s2.obstacles) == 3 and s2.obstacles[:2] == s1.obstacles
    assert s1.home == s2.home == Geodetic(47.397742, 8.545594, 488.0)  # PX4 SITL's default home


def test_resolved_toml_round_trips():
    s1 = load_experiment(EXPERIMENTS / "scenario1.toml")
    again = parse_experiment(to_toml(s1), "resolved.toml")
    assert again == s1


def edit(pattern: str, replacement: str) -> str:
    text, n = re.subn(pattern, replacement, SCENARIO1, count=1, flags=re.MULTILINE)
    assert n == 1, pattern
    return text


BAD_FILES = {
    "malformed": ("[sim\nduration_s = 1", "not valid TOML"),
    "missing key": (edit(r"^fcr = .*$", ""), "[avoidance] fcr: missing key"),
    "mistyped key": (edit(r"^fcr = .*$", 'fcr = "strong"'), "[avoidance] fcr: must be a number"),
    "unknown key": (edit(r"^fcr = .*$", "fcr = 0.03\nfrc = 0.03"), "[avoidance] frc: unknown key"),
    "unknown section": (SCENARIO1 + "\n[extra]\na = 1\n", "[extra]: unknown section"),
    "missing section": (re.sub(r"\[consensus\][^\[]*", "", SCENARIO1), "[consensus]: missing section"),
    "non-finite": (edit(r"^k1 = .*$", "k1 = nan"), "[consensus] k1: must be finite"),
    "infinite": (edit(r"^duration_s = .*$", "duration_s = inf"), "[sim] duration_s: must be finite"),
    "negative radius": (edit(r"^radius_m = .*$", "radius_m = -0.2"), "[obstacles 1] radius_m: must be > 0"),
    "q zero": (edit(r"^safe_distance_m = .*$", "safe_distance_m = 0"), "[avoidance] safe_distance_m: must be > 0"),
    "x0 zero": (edit(r"^x0_m = .*$", "x0_m = 0.0"), "[ugv] x0_m: must be non-zero"),
    "negative gain": (edit(r"^k3 = .*$", "k3 = -0.04"), "[consensus] k3: must be > 0"),
    "bad lqr weight": (edit(r"^lqr_r = .*$", "lqr_r = [1.0, 0.0]"), "[joint] lqr_r: every entry must be > 0"),
    "wrong vector length": (edit(r"^point_m = .*$", "point_m = [5.0, 2.0]"),
                            "[rendezvous] point_m: must be a list of 3"),
    "obstacle contains vehicle": (edit(r"^position_m = \[1.5, 1.6, 0.0\].*$", "position_m = [0.0, 1.1, 0.0]"),
                                  "[obstacles 1] position_m: the obstacle already contains the UGV"),
    "step not dividing tick": (edit(r"^step_s = .*$", "step_s = 0.003"), "[link] rate_hz: the link period"),
    "duplicate ids": (edit(r"^system_id = 2 .*$", "system_id = 1"), "system id 1 is already used"),
    "bool as number": (edit(r"^kd = .*$", "kd = true"), "[descent] kd: must be a number"),
    "bad clearance": (edit(r'^clearance = .*$', 'clearance = "sphere"'),
                      "[avoidance] clearance: must be one of paper, radius"),
    "missing home": (re.sub(r"\[home\][^\[]*", "", SCENARIO1), "[home]: missing section"),
    "latitude off the globe": (edit(r"^latitude_deg = .*$", "latitude_deg = 95.0"),
                               "[home] latitude_deg: must be strictly between -90 and 90, got 95"),
    "longitude out of range": (edit(r"^longitude_deg = .*$", "longitude_deg = 200"),
                               "[home] longitude_deg: must be between -180 and 180"),
    "home altitude as text": (edit(r"^altitude_m = .*$", 'altitude_m = "488 m"'),
                              "[home] altitude_m: must be a number"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_experiment_file_is_one_clear_line_and_exit_2(tmp_path: Path, case: str):
    text, expected = BAD_FILES[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ExperimentError) as raised:
        load_experiment(path)
    message = str(raised.value)
    assert message.startswith(str(path)) and expected in message and "\n" not in message
    result = CliRunner().invoke(app, ["simulate", str(path), "--out", str(tmp_path / "run")])
    assert result.exit_code == 2
    assert expected in result.output.replace("\n", " ") or expected in " ".join(result.output.split())
    assert "Traceback" not in result.output
    assert not (tmp_path / "run").exists()


def test_missing_and_unreadable_files(tmp_path: Path):
    runner = CliRunner()
    missing = runner.invoke(app, ["simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "r1")])
    assert missing.exit_code == 2
    assert missing.output == f"error: {tmp_path / 'nope.toml'}: no such file\n"  # one line, naming the file
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    result = runner.invoke(app, ["simulate", str(binary), "--out", str(tmp_path / "r2")])
    assert result.exit_code == 2 and "Traceback" not in result.output
    (line,) = result.output.splitlines()
    assert line.startswith(f"error: {binary}: cannot read:") and "utf-8" in line
    assert not (tmp_path / "r1").exists() and not (tmp_path / "r2").exists()

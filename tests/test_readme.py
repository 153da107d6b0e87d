"""README.md stays true: its quoted outputs are what the commands print, its worked example runs and does
what it says, what it names exists, and its timings say how they were measured."""

from __future__ import annotations

import csv
import importlib.util
import re
import sys
import tomllib
from pathlib import Path

import pytest

from conftest import ROOT, scenario
from rvzcli.cli import command_names
from rvzcli.config.experiment import load_experiment
from rvzcli.studies.runs import read_metrics

README = (ROOT / "README.md").read_text()


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


figures = load_script("readme_figures")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, str], Path]:
    """Every quoted block as the commands print it now, and the directory the commands ran in (~10 s)."""
    work = tmp_path_factory.mktemp("readme") / "clone"
    return figures.render_blocks(README, keep=work), work


def test_every_quoted_output_is_what_its_command_prints(rendered):
    blocks, _ = rendered
    assert set(figures.quoted_blocks(README)) == set(figures.BLOCKS)
    problems = figures.stale_blocks(README, blocks)
    assert not problems, "\n".join(problems) + "\n(.venv/bin/python scripts/readme_figures.py --write)"


def test_the_table_of_contents_lists_every_heading():
    assert figures.stale_toc(README) == []
    headings = re.findall(r"^## (.+)$", README, flags=re.MULTILINE)
    assert len(headings) >= 10 and all(f"(#{figures.heading_anchor(h)})" in README for h in headings)


def test_a_stale_block_is_reported():
    """The check can fail: one changed digit in a quoted output is found and named."""
    quoted = figures.quoted_blocks(README)
    changed = README.replace(quoted["stability"], quoted["stability"].replace("-0.029663", "-0.029664", 1))
    problems = figures.stale_blocks(changed, {"stability": quoted["stability"]})
    assert len(problems) == 1 and "-0.029664" in problems[0] and "(stability)" in problems[0]


def test_the_five_minute_example_moves_p_r_and_the_obstacle_and_both_controllers_land_there(rendered):
    _, work = rendered
    mine = load_experiment(work / "my_scenario.toml")
    paper = scenario(1)
    assert mine.rendezvous.point_m == (4.0, 3.0, 0.0)
    assert mine.obstacles[0].position_m == (2.0, 2.2, 0.0)
    assert mine.obstacles[1] == paper.obstacles[1] and mine.consensus == paper.consensus  # nothing else moved
    for controller in ("joint", "consensus"):
        run = work / "runs" / f"mine-{controller}"
        metrics = read_metrics(run)
        assert metrics["termination"] == "landed"
        with (run / "timeseries.csv").open() as f:
            last = list(csv.DictReader(f))[-1]
        # the UGV ends at the new p_r, the UAV on it
        assert abs(float(last["ugv_x_m"]) - 4.0) < 0.1 and abs(float(last["ugv_y_m"]) - 3.0) < 0.1
        assert float(metrics["final_separation_m"]) < 0.05
        # obstacle 1 is on the UGV's new path: it entered the detection zone, |p_g - p_o1| - r < q - r
        assert float(metrics["min_clearance_ugv_obstacle1_m"]) < mine.avoidance.safe_distance_m - 0.2
        assert sorted(p.name for p in (run / "plots").glob("*.png")) == [
            "altitude.png", "distance.png", "effort.png", "relative_errors.png", "trajectories.png"]
    with (work / "runs" / "mine-sweep" / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["controller"], r["rendezvous.point_m"]) for r in rows] == [
        ("joint", "[4, 3, 0]"), ("consensus", "[4, 3, 0]"), ("joint", "[5, 2, 0]"), ("consensus", "[5, 2, 0]")]
    # the sweep's runs at the new p_r are the two runs above
    for row in rows[:2]:
        own = read_metrics(work / "runs" / f"mine-{row['controller']}")
        assert float(row["landing_time_s"]) == pytest.approx(float(own["landing_time_s"]), abs=0.01)


def test_the_pictures_are_in_docs_small_and_embedded():
    for name in load_script("docs_figures").FIGURES:
        path = ROOT / "docs" / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size < 200_000
        assert f"](docs/{name})" in README


def test_licence_file_matches_pyproject():
    licence = (ROOT / "LICENSE").read_text()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == {"text": "MIT"} and licence.startswith("MIT License")
    assert "Permission is hereby granted, free of charge" in licence


def test_every_script_and_command_the_readme_names_exists():
    for script in set(re.findall(r"scripts/([\w-]+\.py)", README)):
        assert (ROOT / "scripts" / script).is_file(), script
    commands = set(command_names())
    for command in set(re.findall(r"\.venv/bin/rvz (\w+)", README)) | set(re.findall(r"^\$ rvz (\w+)", README, re.M)):
        assert command in commands, command


def test_timings_say_where_and_how_they_were_measured():
    """Timings move with the machine and its load: each quoted one is dated and names the command that
    measured it, which exists."""
    text = " ".join(README.split())
    claims = [text[max(0, m.start() - 80):m.start() + 200]
              for m in re.finditer(r"measured \d{4}-\d{2}-\d{2}", text)]
    assert len(claims) >= 5  # compare, serve, replay, trade-off, calibrate, rvz bench
    for claim in claims:
        assert "scripts/readme_figures.py --timings" in claim or "rvz bench" in claim, claim
    assert '"--timings"' in (ROOT / "scripts" / "readme_figures.py").read_text()


def test_no_reference_a_reader_cannot_follow():
    for phrase in ("the issue", "NOTES section", "issue 6", "the brief"):
        assert phrase not in README, phrase

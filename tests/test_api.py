"""rvz as a library (rvzcli.api): every public name, its types, columns and units; its DataFrames
equal to the CSV files the CLI writes; read_tlog against rvz inspect and timeseries.csv;
Experiment.replace failing exactly as a file does; `import rvzcli` staying light."""

from __future__ import annotations

import inspect
import json
import math
import subprocess
import sys
import typing
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import rvzcli
from conftest import EXPERIMENTS, ROOT
from rvzcli import api
from rvzcli.cli import app
from rvzcli.config.experiment import ExperimentError, override_text, to_toml
from rvzcli.core.csvfiles import float_rows_csv_text, read_csv, rows_csv_text, to_csv_text, write_csv
from rvzcli.engine.loop import TIMESERIES_COLUMNS, ControllerChoice, simulate
from rvzcli.reporting.logread import TlogError
from rvzcli.studies.run_tables import metric_rows, metrics_frame, timeseries_frame, write_run_tables
from rvzcli.studies.sweep import build_plan
from rvzcli.studies.sweep import read_table as read_sweep_rows

runner = CliRunner()
PUBLIC = sorted(set(rvzcli.__all__) - {"__version__"})


def cli(*args: str) -> str:
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def short_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Scenario 1 cut to 12 s of simulated time (far too short to land)."""
    path = tmp_path_factory.mktemp("short") / "short.toml"
    path.write_text((EXPERIMENTS / "scenario1.toml").read_text().replace("duration_s = 400.0", "duration_s = 12.0"))
    return path


@pytest.fixture(scope="module")
def fast_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Scenario 1 with time scaled by 5 (K1, K2, K4, kd x5; K3, kp x25): lands near t = 29 s."""
    fast = rvzcli.load_experiment(EXPERIMENTS / "scenario1.toml").replace({
        "sim.duration_s": 60.0, "consensus.k1": 0.15, "consensus.k2": 0.17, "consensus.k3": 1.0,
        "consensus.k4": 1.0, "descent.kp": 0.5, "descent.kd": 2.4})
    path = tmp_path_factory.mktemp("fast") / "fast.toml"
    path.write_text(to_toml(fast))
    return path


@pytest.fixture(scope="module")
def api_run(short_file: Path, tmp_path_factory: pytest.TempPathFactory) -> api.Run:
    return rvzcli.simulate(short_file, controller="joint", out=tmp_path_factory.mktemp("api") / "run")


# ----------------------------------------------------------------------------- the package itself


def test_import_rvzcli_imports_no_heavy_module():
    code = ("import sys, rvzcli; heavy = ('numba', 'matplotlib', 'scipy', 'pandas', 'numpy', 'pymavlink'); "
            "print([m for m in heavy if m in sys.modules]); rvzcli.read_tlog; "
            "print([m for m in ('numba', 'matplotlib') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "[]"]  # nothing heavy; using the API loads no numba or matplotlib


def test_every_public_name_is_the_apis_documented_and_typed():
    assert set(PUBLIC) == set(api.__all__) and set(PUBLIC) <= set(dir(rvzcli))
    for name in PUBLIC:
        value = getattr(rvzcli, name)
        assert value is getattr(api, name)
        if callable(value) and not isinstance(value, type):
            assert inspect.getdoc(value), name
            hints = typing.get_type_hints(value)
            assert "return" in hints, name
            assert set(inspect.signature(value).parameters) <= set(hints), name
    for method in (api.Run.load, api.Run.metric, rvzcli.Experiment.replace):
        assert inspect.getdoc(method)
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        _ = rvzcli.simulat


# ------------------------------------------------------------------------------------ CSV format


def test_csv_floats_are_written_as_repr_and_read_back_bit_for_bit(tmp_path: Path):
    rng = np.random.default_rng(3)
    values = rng.integers(0, 2**64, 3000, dtype=np.uint64).view(np.float64)
    values = np.concatenate([values[np.isfinite(values)], rng.standard_normal(1000) * 1e-9,
                             [0.0, -0.0, math.inf, -math.inf, math.nan, 1e16, 1e-5, 0.1, 5e-324]])
    frame = pd.DataFrame({"a": values, "b": np.arange(len(values)), "c": ["x,y" if i % 7 else "" for i in
                                                                         range(len(values))]})
    path = tmp_path / "t.csv"
    write_csv(frame, path)
    cells = ['"x,y"' if i % 7 else "" for i in range(len(values))]  # quoted: it holds a comma
    expected = "a,b,c\n" + "".join(f"{float(a)!r},{i},{c}\n"
                                   for i, (a, c) in enumerate(zip(values, cells, strict=True)))
    assert path.read_text() == expected
    back = read_csv(path)
    assert np.array_equal(back["a"].to_numpy().view(np.uint64)[~np.isnan(values)],
                          values.view(np.uint64)[~np.isnan(values)])  # every bit, signed zeros included
    assert np.isnan(back["a"].to_numpy()).sum() == 1


def test_rows_written_with_the_csv_module_are_the_bytes_pandas_writes():
    rng = np.random.default_rng(5)
    floats = rng.integers(0, 2**64, 2000, dtype=np.uint64).view(np.float64)
    floats = np.concatenate([floats, rng.standard_normal(500) * 10.0 ** rng.integers(-30, 30, 500),
                             [0.0, -0.0, math.inf, -math.inf, math.nan, 1e16, 1e15, 1e-4, 1e-5, 5e-324]])
    texts = ['a,b', 'say "hi"', "", "plain", "line\nbreak", " lead"]
    mixed = [None, math.nan, 0.1, 3, "100", True, np.float64(2.5), np.int64(-7), "x,y"]
    rows = [(float(f), texts[i % len(texts)], mixed[i % len(mixed)]) for i, f in enumerate(floats)]
    frame = pd.DataFrame({"f": pd.Series([r[0] for r in rows], dtype="float64"),
                          "t": pd.Series([r[1] for r in rows], dtype=str),
                          "m": pd.Series([r[2] for r in rows], dtype=object)})
    assert rows_csv_text(["f", "t", "m"], rows) == to_csv_text(frame)
    float_rows = floats.reshape(-1, 5).tolist()  # the timeseries' fast path: rows of floats only
    assert float_rows_csv_text(list("abcde"), float_rows) == rows_csv_text(list("abcde"), float_rows)


def test_a_runs_tables_are_the_bytes_of_their_dataframes(tmp_path: Path, full_runs):
    result = full_runs[(1, "joint")]
    extra = [("note", None, "", "a missing value"), ("ratio", math.nan, "1", 'quoted, "really"')]
    write_run_tables(result, tmp_path, extra)
    assert (tmp_path / "timeseries.csv").read_text() == to_csv_text(
        timeseries_frame(result.timeseries, result.columns), index=True)
    assert (tmp_path / "metrics.csv").read_text() == to_csv_text(
        metrics_frame(metric_rows(result, extra)), index=True)


# ------------------------------------------------------------------------------------- experiments


def test_replace_sets_dotted_keys_and_leaves_the_original_alone():
    exp = rvzcli.load_experiment(EXPERIMENTS / "scenario2.toml")
    changed = exp.replace({"consensus.k1": 0.05, "obstacles.2.position_m.z": 2.0, "uav.position_m": [1, 2, 3]})
    assert changed.consensus.k1 == 0.05 and exp.consensus.k1 == 0.03
    assert changed.obstacles[1].position_m == (3.5, 3.0, 2.0) and exp.obstacles[1].position_m[2] == 5.6
    assert changed.uav.position_m == (1.0, 2.0, 3.0)
    assert changed.replace({"consensus.k1": 0.03, "obstacles.2.position_m.z": 5.6,
                            "uav.position_m": list(exp.uav.position_m)}) == exp
    assert exp.replace(**{"consensus.k1": 0.05}).consensus == changed.consensus  # keyword form
    assert exp.replace() == exp


@pytest.mark.parametrize(("key", "value", "file_line"), [
    ("consensus.k4", -0.1, ("k4 = 0.2 ", "k4 = -0.1 ")),
    ("sim.step_s", "fast", ("step_s = 0.005", 'step_s = "fast"')),
    ("uav.system_id", 2, ("system_id = 1 ", "system_id = 2 ")),
    ("uav.position_m.z", -1.0, ("position_m = [5.0, 4.0, 5.0]", "position_m = [5.0, 4.0, -1.0]")),
])
def test_replace_fails_with_the_files_error_and_the_sweeps(tmp_path: Path, key, value, file_line):
    text = (EXPERIMENTS / "scenario1.toml").read_text()
    assert file_line[0] in text
    bad_file = tmp_path / "bad.toml"
    bad_file.write_text(text.replace(file_line[0], file_line[1], 1))
    with pytest.raises(ExperimentError) as from_file:
        rvzcli.load_experiment(bad_file)
    exp = rvzcli.load_experiment(EXPERIMENTS / "scenario1.toml")
    with pytest.raises(ExperimentError) as from_replace:
        exp.replace({key: value})
    file_message, replace_message = str(from_file.value), str(from_replace.value)
    assert replace_message == f"{exp.source} with {key}={override_text(value)}: " + \
        file_message.removeprefix(f"{bad_file}: ")
    plan = build_plan(EXPERIMENTS / "scenario1.toml", [{key: value}], [ControllerChoice.CONSENSUS])
    with pytest.raises(ExperimentError) as from_sweep:
        plan.experiment(plan.runs[0])
    assert str(from_sweep.value) == replace_message


def test_replace_refuses_keys_the_sweep_refuses():
    exp = rvzcli.load_experiment(EXPERIMENTS / "scenario1.toml")
    for key, message in (("consensus.k9", "[consensus] k9: unknown key"), ("k1", "a key is section.key"),
                         ("obstacles.3.radius_m", "obstacles are numbered 1 to 2"),
                         ("nope.k1", "no section [nope]")):
        with pytest.raises(ExperimentError, match=message.replace("[", r"\[")):
            exp.replace({key: 1.0})


# -------------------------------------------------------------------------------------------- runs


def test_run_has_typed_metrics_with_units_and_a_timeseries_on_time(api_run: api.Run, short_file: Path):
    m = api_run.metrics
    assert list(m.columns) == ["value", "unit", "description"] and m.index.name == "metric"
    assert api_run.termination == "time_limit" and api_run.controller == "joint"
    assert api_run.metric("end_time_s") == pytest.approx(12.0) and isinstance(api_run.metric("packets"), int)
    assert math.isnan(api_run.metric("landing_time_s"))
    assert m.at["landing_time_s", "unit"] == "s" and m.at["effort_ugv_total", "unit"] == "m^2/s"
    assert m.at["effort_uav_total", "unit"] == "m^2/s^3" and m.at["distance_uav_m", "unit"] == "m"
    ts = api_run.timeseries
    assert ts.index.name == "time_s" and list(ts.columns) == list(TIMESERIES_COLUMNS[1:])
    assert (ts.dtypes == np.float64).all()
    assert np.allclose(np.diff(ts.index), 1 / api_run.experiment.link.rate_hz)
    assert (ts["e_x_m"] == ts["uav_x_m"] - ts["ugv_x_m"]).all()
    assert ts.iloc[0][["uav_x_m", "uav_y_m", "uav_z_m"]].tolist() == list(api_run.experiment.uav.position_m)
    assert api_run.experiment == rvzcli.load_experiment(short_file)
    assert api_run.tlog_path == api_run.directory / "run.tlog" and api_run.tlog_path.stat().st_size > 0
    with pytest.raises(api.ApiError, match="no metric 'landing'"):
        api_run.metric("landing")


def test_run_frames_equal_the_files_the_cli_writes(api_run: api.Run, short_file: Path, tmp_path: Path):
    cli("simulate", str(short_file), "-c", "joint", "--out", str(tmp_path / "cli"), "-q")
    for name in ("run.tlog", "metrics.csv", "timeseries.csv"):
        assert (tmp_path / "cli" / name).read_bytes() == (api_run.directory / name).read_bytes(), name
    loaded = rvzcli.Run.load(tmp_path / "cli")
    pd.testing.assert_frame_equal(loaded.metrics, api_run.metrics, check_exact=True)
    pd.testing.assert_frame_equal(loaded.timeseries, api_run.timeseries, check_exact=True)
    assert loaded.experiment == api_run.experiment and loaded.termination == api_run.termination
    raw = pd.read_csv(tmp_path / "cli" / "timeseries.csv")  # plain pandas reads the same numbers
    assert np.array_equal(raw.to_numpy()[:, 1:], api_run.timeseries.to_numpy())


def test_a_run_in_memory_is_the_written_run_without_files(api_run: api.Run, short_file: Path):
    memory = rvzcli.simulate(rvzcli.load_experiment(short_file), "joint")
    assert memory.directory is None and memory.tlog_path is None
    pd.testing.assert_frame_equal(memory.timeseries, api_run.timeseries, check_exact=True)
    pd.testing.assert_frame_equal(memory.metrics, api_run.metrics, check_exact=True)


def test_simulate_refusals(api_run: api.Run, short_file: Path, tmp_path: Path):
    with pytest.raises(api.ApiError, match=r"unknown controller 'pid': expected one of consensus, joint"):
        rvzcli.simulate(short_file, controller="pid")
    with pytest.raises(rvzcli.RvzError, match="already holds a run"):
        rvzcli.simulate(short_file, out=api_run.directory)
    with pytest.raises(ExperimentError, match="no such file"):
        rvzcli.simulate(tmp_path / "missing.toml")


def test_run_load_refuses_what_is_not_a_finished_run(tmp_path: Path, api_run: api.Run):
    with pytest.raises(api.ApiError, match="not a directory"):
        rvzcli.Run.load(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(api.ApiError, match="not an rvz run directory"):
        rvzcli.Run.load(tmp_path / "empty")
    (tmp_path / "empty" / "INCOMPLETE").write_text("incomplete: interrupted\n")
    with pytest.raises(api.ApiError, match=r"did not finish \(incomplete: interrupted\)"):
        rvzcli.Run.load(tmp_path / "empty")


# -------------------------------------------------------------------------------- compare, sweep


def test_compare_is_tables_one_and_two_as_compare_csv_holds_them(tmp_path: Path, full_runs):
    table = rvzcli.compare(scenario=1, out=tmp_path / "cmp")
    assert list(table.columns) == ["scenario", "metric", "controller", "rvz", "paper", "rel_diff"]
    pd.testing.assert_frame_equal(table, read_csv(tmp_path / "cmp" / "compare.csv"), check_exact=True)
    assert set(table["scenario"]) == {1} and set(table["controller"]) == {"joint", "consensus"}
    row = table.set_index(["metric", "controller"]).loc[("landing_time_s", "consensus")]
    assert row["rvz"] == full_runs[(1, "consensus")].metrics.landing_time_s
    assert row["paper"] == 159.88 and row["rel_diff"] == (row["rvz"] - 159.88) / 159.88
    no_paper = table[table["paper"].isna()]
    assert set(no_paper["metric"]) == {"distance_ugv_m", "distance_uav_m", "final_uav_to_rendezvous_m"}
    assert no_paper["rel_diff"].isna().all()
    with pytest.raises(api.ApiError, match="unknown scenario 3"):
        rvzcli.compare(scenario=3)


def test_sweep_returns_sweep_csv_and_matches_the_cli_row_for_row(short_file: Path, tmp_path: Path):
    table = rvzcli.sweep(short_file, {"consensus.k1": [0.02, 0.04], "avoidance.clearance": "paper,radius"},
                         controllers=["consensus", "joint"], out=tmp_path / "api")
    cli("sweep", str(short_file), "--set", "consensus.k1=0.02,0.04", "--set", "avoidance.clearance=paper,radius",
        "-c", "consensus", "-c", "joint", "-j", "1", "--out", str(tmp_path / "cli"), "-q")
    assert (tmp_path / "api" / "sweep.csv").read_bytes() == (tmp_path / "cli" / "sweep.csv").read_bytes()
    pd.testing.assert_frame_equal(table, read_csv(tmp_path / "cli" / "sweep.csv"), check_exact=True)
    assert list(table.columns[:5]) == ["run", "controller", "consensus.k1", "avoidance.clearance", "termination"]
    assert len(table) == 8 and table["run"].tolist() == list(range(8))
    assert table["landing_time_s"].dtype == np.float64 and table["run"].dtype == np.int64
    row = table.iloc[7]  # the last point (k1 = 0.04, radius clearance) under the second controller
    assert (row["consensus.k1"], row["avoidance.clearance"], row["controller"]) == (0.04, "radius", "joint")
    alone = simulate(rvzcli.load_experiment(short_file).replace({"consensus.k1": 0.04, "avoidance.clearance":
                                                                  "radius"}), ControllerChoice.JOINT)
    assert row["effort_ugv_total"] == alone.metrics.effort_ugv_total
    assert row["distance_uav_m"] == alone.metrics.distance_uav_m


def test_sweep_samples_like_the_cli_and_takes_an_experiment_object(short_file: Path, tmp_path: Path):
    exp = rvzcli.load_experiment(short_file)
    table = rvzcli.sweep(exp, {"consensus.k1": "0.01:0.05"}, sample=3, seed=4)
    cli("sweep", str(short_file), "--set", "consensus.k1=0.01:0.05", "--sample", "3", "--seed", "4", "-j", "1",
        "--out", str(tmp_path / "cli"), "-q")
    pd.testing.assert_frame_equal(table, read_csv(tmp_path / "cli" / "sweep.csv"), check_exact=True)
    assert table["consensus.k1"].between(0.01, 0.05).all() and table["consensus.k1"].nunique() == 3
    assert read_sweep_rows(tmp_path / "cli" / "sweep.csv")[0]["consensus.k1"] == repr(float(table["consensus.k1"][0]))


def test_sweep_refusals(short_file: Path):
    with pytest.raises(ExperimentError, match=r"with consensus.k1=-1.0: \[consensus\] k1: must be > 0"):
        rvzcli.sweep(short_file, {"consensus.k1": [0.02, -1.0]})
    with pytest.raises(api.ApiError, match=r"consensus\.k1: no values"):
        rvzcli.sweep(short_file, {"consensus.k1": []})
    with pytest.raises(rvzcli.RvzError, match="needs a count"):
        rvzcli.sweep(short_file, {"consensus.k1": "0.01:0.05"})
    with pytest.raises(api.ApiError, match="unknown controller"):
        rvzcli.sweep(short_file, {"consensus.k1": [0.02]}, controllers="lqr")
    with pytest.raises(api.ApiError, match="keep_tlogs needs out="):
        rvzcli.sweep(short_file, {"consensus.k1": [0.02]}, keep_tlogs=True)


# ------------------------------------------------------------------------------------------- tlogs


def test_read_tlog_counts_equal_rvz_inspect(api_run: api.Run):
    frames = rvzcli.read_tlog(api_run.directory)
    summary = json.loads(cli("inspect", str(api_run.tlog_path), "--json"))
    inspected = {(s["system_id"], s["component_id"], m["type"]): m["count"]
                 for s in summary["systems"] for m in s["messages"]}
    counted = {(int(sy), int(co), kind): int(n) for kind, f in frames.items()
               for (sy, co), n in f.groupby(["src_system", "src_component"]).size().items()}
    assert counted == inspected
    lp = frames["LOCAL_POSITION_NED"]
    assert list(lp.columns) == [*api.TLOG_COLUMNS, "time_boot_ms", "x", "y", "z", "vx", "vy", "vz"]
    assert lp["time_s"].iloc[0] == 0.0
    assert np.allclose(lp["unix_time_s"] - lp["time_s"], api_run.experiment.sim.epoch_unix_s, atol=1e-6, rtol=0)


def test_read_tlog_positions_are_timeseries_positions(api_run: api.Run):
    lp = rvzcli.read_tlog(api_run.tlog_path, types=["local_position_ned"])
    assert list(lp) == ["LOCAL_POSITION_NED"]
    paper = rvzcli.ned_to_paper(lp["LOCAL_POSITION_NED"])
    ts = api_run.timeseries
    for system, prefix in ((api_run.experiment.uav.system_id, "uav"), (api_run.experiment.ugv.system_id, "ugv")):
        mine = paper[paper["src_system"] == system]
        assert len(mine) == len(ts)
        assert np.allclose(mine["time_s"], ts.index, rtol=0, atol=1e-6)
        for axis in "xy":  # float32 on the wire: exactly the float32 of the run's position
            assert (mine[axis].to_numpy() == ts[f"{prefix}_{axis}_m"].to_numpy().astype(np.float32)).all()
    uav = paper[paper["src_system"] == api_run.experiment.uav.system_id]
    assert (uav["z"].to_numpy() == ts["uav_z_m"].to_numpy().astype(np.float32)).all()
    ned = lp["LOCAL_POSITION_NED"]
    assert (paper["x"] == ned["y"]).all() and (paper["y"] == ned["x"]).all() and (paper["z"] == -ned["z"]).all()


def test_read_tlog_types_filter_and_refusals(api_run: api.Run, tmp_path: Path):
    frames = rvzcli.read_tlog(api_run.tlog_path, types=["HEARTBEAT", "COMMAND_ACK"])
    assert sorted(frames) == ["COMMAND_ACK", "HEARTBEAT"] and frames["COMMAND_ACK"].empty
    assert "result" in frames["COMMAND_ACK"].columns
    assert set(frames["HEARTBEAT"]["type"]) == {2, 10, 18}  # quadrotor, ground rover, onboard controller
    with pytest.raises(api.ApiError, match="unknown MAVLink message type 'LOCAL_POSITION'"):
        rvzcli.read_tlog(api_run.tlog_path, types=["LOCAL_POSITION"])
    (tmp_path / "empty.tlog").write_bytes(b"")
    with pytest.raises(TlogError, match="empty"):
        rvzcli.read_tlog(tmp_path / "empty.tlog")
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(api_run.tlog_path.read_bytes()[:-13])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        short = rvzcli.read_tlog(cut)
    assert any("unfinished record" in str(w.message) for w in caught)
    assert sum(map(len, short.values())) == sum(map(len, rvzcli.read_tlog(api_run.tlog_path).values())) - 1


# ------------------------------------------------------------------------------- the README script


def test_the_gain_sweep_script_plots_landing_time_against_k1(fast_file: Path, tmp_path: Path):
    figure = tmp_path / "k1.png"
    script = [sys.executable, str(ROOT / "experiments" / "api_gain_sweep.py"), str(fast_file),
              "--k1", "0.1,0.15", "--out", str(figure), "--jobs", "1"]
    out = subprocess.run(script, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 10_000
    exp = rvzcli.load_experiment(fast_file)
    for k1 in (0.1, 0.15):
        landing = rvzcli.simulate(exp.replace({"consensus.k1": k1})).metric("landing_time_s")
        assert 20 < landing < 60  # the time-scaled scenario lands
        assert f"K1 = {k1:g} 1/s: landed, landing time {landing:.2f} s" in out.stdout


def test_scenario_files_and_controller_names():
    assert rvzcli.CONTROLLERS == ("joint", "consensus") == tuple(c.value for c in ControllerChoice)
    assert [len(rvzcli.load_experiment(rvzcli.scenario_file(n)).obstacles) for n in (1, 2)] == [2, 3]
    with pytest.raises(api.ApiError, match="unknown scenario 3"):
        rvzcli.scenario_file(3)


def test_the_readme_shows_the_script_as_it_is():
    readme = (ROOT / "README.md").read_text()
    script = (ROOT / "experiments" / "api_gain_sweep.py").read_text()
    assert f"```python\n{script}```" in readme

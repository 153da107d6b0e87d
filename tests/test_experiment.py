"""Experiment files: the paper's files load; every kind of bad input is one clear line, exit 2."""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import EXPERIMENTS
from rvzcli.cli import app
from rvzcli.config.experiment import (
    SECTION_TYPES,
    ControllerIds,
    ExperimentError,
    apply_overrides,
    load_experiment,
    load_raw,
    parse_experiment,
    parse_experiment_data,
    to_toml,
)
from rvzcli.config.schema import SCHEMA, Integer, Key, Vector, section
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

# ------------------------------------------------------------------------------ the schema's rules

BASE = load_raw(SCENARIO1, "scenario1.toml")
THREE_PAIRS_PATH = EXPERIMENTS / "three-pairs.toml"
THREE = load_raw(THREE_PAIRS_PATH.read_text(), "three-pairs.toml")


def refused(data: dict, **match: str) -> str:
    """The one-line error `data` gets; the test fails if it loads."""
    with pytest.raises(ExperimentError) as raised:
        parse_experiment_data(data, "exp.toml")
    message = str(raised.value)
    assert message.startswith("exp.toml: ") and "\n" not in message
    return message


def with_value(data: dict, section: str, key: str, value: object, entry: int | None = None) -> dict:
    out = copy.deepcopy(data)
    # optional sections ([sensors], [wind]; [field] with its least table)
    table = out.setdefault(section, dict(OPTIONAL_TABLES.get(section, {}))) if entry is None else out[section][entry]
    if value is DELETE:
        del table[key]
    else:
        table[key] = value
    return out


DELETE = object()
OPTIONAL_TABLES = {"field": {"preset": "forest"}}
# (section as in scenario1.toml, its label in messages, the table's entry in the raw data)
SINGLE_TABLES = [(s.name, "obstacles 1" if s.name == "obstacles" else s.name, 0 if s.array and
                  not s.table_allowed else None) for s in SCHEMA]


def violation(key: Key) -> tuple[object, str] | None:
    """A value breaking `key`'s check (or range), with the message it must get; None if none."""
    if isinstance(key.kind, Integer):
        return key.kind.high + 1, f"must be between {key.kind.low} and {key.kind.high}, got {key.kind.high + 1}"
    if key.check is None:
        return None
    candidates = (-1.0, 0.0, 1e-12, 95.0, 200.0, -2000.0, 2.0e5)
    bad = next(v for v in candidates if not key.check.holds(v))
    if isinstance(key.kind, Vector):
        value = [bad] * key.kind.length
        return value, f"every entry must be {key.check.text}, got {value!r}"
    return bad, f"must be {key.check.text}, got {bad:g}"


ALL_KEYS = [(name, label, entry, key) for name, label, entry in SINGLE_TABLES for key in section(name).keys]


@pytest.mark.parametrize(("name", "label", "entry", "key"), ALL_KEYS, ids=[f"{n}.{k.name}" for n, _, _, k in ALL_KEYS])
def test_every_key_is_checked_as_the_schema_declares(name: str, label: str, entry: int | None, key: Key):
    if key.required:
        assert f"[{label}] {key.name}: missing key" in refused(with_value(BASE, name, key.name, DELETE, entry))
    wrong_type = [1.0] if not isinstance(key.kind, Vector) else "1.0"
    message = refused(with_value(BASE, name, key.name, wrong_type, entry))
    assert message.startswith(f"exp.toml: [{label}] {key.name}: must be ")
    broken = violation(key)
    if broken is not None:
        assert f"[{label}] {key.name}: {broken[1]}" in refused(with_value(BASE, name, key.name, broken[0], entry))
    unknown = with_value(BASE, name, key.name + "_typo", 1.0, entry)
    assert f"[{label}] {key.name}_typo: unknown key" in refused(unknown)


def test_the_schema_and_the_dataclasses_have_the_same_keys():
    for declared in SCHEMA:
        if declared.name == "experiment":
            continue
        fields = [f.name for f in dataclasses.fields(SECTION_TYPES[declared.name])]
        assert list(declared.key_names) == fields, declared.name


def test_scenario1_sets_every_key_without_a_default():
    for name, _, entry in SINGLE_TABLES:
        if name in OPTIONAL_TABLES:  # a section scenario1.toml does without, with a required key
            continue
        if not section(name).required and name not in BASE:
            assert not any(k.required for k in section(name).keys), name  # an optional section: all defaults
            continue
        table = BASE[name] if entry is None else BASE[name][entry]
        required = {k.name for k in section(name).keys if k.required}
        assert required <= set(table), name


def test_defaults_fill_the_keys_a_file_leaves_out():
    exp = parse_experiment_data(with_value(BASE, "experiment", "description", DELETE))
    assert exp.description == ""
    assert exp.ugv.rendezvous_point_m == exp.rendezvous.point_m == (5.0, 2.0, 0.0)
    assert exp.uav.lands_on == exp.ugv.system_id == 2
    assert exp.uav.controller_id is None and exp.ugv.controller_id is None
    assert exp.controller_ids(0) == ControllerIds(joint=100, uav=101, ugv=102)
    assert parse_experiment_data({k: v for k, v in BASE.items() if k != "obstacles"}).obstacles == ()
    own = parse_experiment_data(with_value(BASE, "ugv", "rendezvous_point_m", [6.0, 2.5, 0.0]))
    assert own.ugv.rendezvous_point_m == (6.0, 2.5, 0.0) and own.rendezvous.point_m == (5.0, 2.0, 0.0)


# ------------------------------------------------------------------------------ several vehicles


def test_three_pairs_loads_with_its_own_points_and_derived_controller_ids():
    exp = load_experiment(THREE_PAIRS_PATH)
    assert [(u.system_id, g.system_id) for u, g in exp.pairs] == [(1, 2), (3, 4), (5, 6)]
    assert [g.rendezvous_point_m for _, g in exp.pairs] == [(5.0, 2.0, 0.0), (105.0, 2.0, 0.0), (205.0, 2.0, 0.0)]
    assert [exp.controller_ids(p) for p in range(3)] == [(100, 101, 102), (103, 104, 105), (106, 107, 108)]
    for p, (uav, ugv) in enumerate(exp.pairs):  # each pair is scenario 1 moved by 100 p m along x
        assert uav.position_m == (5.0 + 100 * p, 4.0, 5.0) and ugv.position_m == (100.0 * p, 1.0)
        near = [o for o in exp.obstacles if abs(o.position_m[0] - 100 * p) < 10]
        assert [o.position_m for o in near] == [(1.5 + 100 * p, 1.6, 0.0), (3.5 + 100 * p, 3.0, 5.6)]
    assert len(exp.obstacles) == 6


def test_single_pair_code_fails_in_one_line_on_several_vehicles():
    exp = load_experiment(THREE_PAIRS_PATH)
    for attribute, kind in (("uav", "UAVs"), ("ugv", "UGVs")):
        with pytest.raises(ExperimentError, match=f"this experiment has 3 {kind}; this command flies exactly one"):
            getattr(exp, attribute)
    with pytest.raises(ExperimentError, match="has 3 UAVs"):
        dataclasses.replace(exp, uav=exp.uavs[0])


def test_replacing_the_only_vehicle_keeps_working():
    exp = parse_experiment_data(BASE)
    moved = dataclasses.replace(exp, uav=dataclasses.replace(exp.uav, position_m=(1.0, 2.0, 3.0)))
    assert moved.uav.position_m == (1.0, 2.0, 3.0) and moved.uavs == (moved.uav,) and moved.ugvs == exp.ugvs


def test_a_one_entry_array_is_the_same_as_a_table():
    arrays = copy.deepcopy(BASE)
    arrays["uav"], arrays["ugv"] = [arrays["uav"]], [arrays["ugv"]]
    assert parse_experiment_data(arrays) == parse_experiment_data(BASE)


def pairs_with(uav: dict | None = None, ugv: dict | None = None, link: dict | None = None) -> dict:
    """three-pairs.toml's data with keys of its second UAV / UGV (or of [link]) replaced."""
    out = copy.deepcopy(THREE)
    for section_name, changes in (("uav", uav), ("ugv", ugv)):
        out[section_name][1].update(changes or {})
    out["link"].update(link or {})
    return out


SEVERAL_VEHICLE_RULES = {
    "lands_on left out": ({"uav": {}},
                          "[uav 2] lands_on: missing key (required when there are several UGVs: 2, 4, 6)"),
    "lands_on no such UGV": ({"uav": {"lands_on": 9}},
                             "[uav 2] lands_on: no UGV has system id 9 (UGV system ids: 2, 4, 6)"),
    "two UAVs on one UGV": ({"uav": {"lands_on": 2}},
                            "[uav 2] lands_on: UGV 2 already carries [uav 1]; one UAV per UGV"),
    "UAV id clash": ({"uav": {"system_id": 1}}, "[uav 2] system_id: system id 1 is already used by [uav 1] system_id"),
    "UGV id clash": ({"ugv": {"system_id": 2}}, "[ugv 2] system_id: system id 2 is already used by [ugv 1] system_id"),
    "UAV starts underground": ({"uav": {"position_m": [105.0, 4.0, -1.0]}},
                               "[uav 2] position_m: the UAV must start above the ground (z > 0), got z = -1"),
    "bad key in an entry": ({"ugv": {"x0_m": 0.0}}, "[ugv 2] x0_m: must be non-zero"),
    "controller on a vehicle id": ({"uav": {"controller_id": 5}},
                                   "[uav 2] controller_id: system id 5 is already used by [uav 3] system_id"),
    "derived id clash": ({"ugv": {"controller_id": 107}}, "pair 3's uav controller ([link] uav_controller_id + 6): "
                         "system id 107 is already used by [ugv 2] controller_id"),
    "derived id past 255": ({"link": {"joint_controller_id": 250}},
                            "pair 3's joint controller ([link] joint_controller_id + 6): would be system id 256; "
                            "MAVLink has 255 system ids per link"),
    "pair 1 ids as today": ({"link": {"uav_controller_id": 3}},
                            "[link] uav_controller_id: system id 3 is already used by [uav 2] system_id"),
}


@pytest.mark.parametrize("case", sorted(SEVERAL_VEHICLE_RULES))
def test_several_vehicle_rules_are_one_line_each(case: str):
    changes, expected = SEVERAL_VEHICLE_RULES[case]
    data = pairs_with(**changes)
    if case == "lands_on left out":
        del data["uav"][1]["lands_on"]
    assert expected in refused(data)


def test_a_ugv_without_a_uav_and_an_empty_array_are_refused():
    extra = copy.deepcopy(THREE)
    extra["ugv"].append({**extra["ugv"][2], "system_id": 8, "position_m": [300.0, 1.0]})
    assert "[ugv 4]: no UAV lands on this UGV (system id 8); every UGV carries exactly one UAV" in refused(extra)
    empty = copy.deepcopy(THREE)
    empty["uav"] = []
    assert "[[uav]]: must have at least one entry" in refused(empty)
    shapeless = copy.deepcopy(THREE)
    shapeless["ugv"] = 3
    assert "[[ugv]]: must be a table ([ugv]) or an array of tables ([[ugv]])" in refused(shapeless)


def test_controller_id_overrides_a_consensus_controller_and_the_joint_id_is_derived():
    exp = parse_experiment_data(pairs_with(uav={"controller_id": 200}, ugv={"controller_id": 201}))
    assert exp.controller_ids(1) == ControllerIds(joint=103, uav=200, ugv=201)
    assert exp.controller_ids(0) == (100, 101, 102) and exp.controller_ids(2) == (106, 107, 108)


def test_an_obstacle_on_a_later_pairs_start_names_the_vehicle():
    data = copy.deepcopy(THREE)
    data["obstacles"][2]["position_m"] = [100.0, 1.1, 0.0]
    expected = "[obstacles 3] position_m: the obstacle already contains the UGV 4's start [100.0, 1.0, 0.0]"
    assert expected in refused(data)


def test_overrides_reach_one_entry_of_several_vehicles():
    raw = apply_overrides(THREE, {"uav.2.position_m.z": 6.0, "ugv.3.rendezvous_point_m": [210.0, 2.0, 0.0]})
    exp = parse_experiment_data(raw)
    assert exp.uavs[1].position_m == (105.0, 4.0, 6.0) and exp.ugvs[2].rendezvous_point_m == (210.0, 2.0, 0.0)
    assert exp.uavs[0] == parse_experiment_data(THREE).uavs[0]
    with pytest.raises(ExperimentError, match=r"\[\[uav\]\] entries are numbered 1 to 3 in this experiment"):
        apply_overrides(THREE, {"uav.position_m.z": 6.0})


# ------------------------------------------------------------------------------------- round trips


def test_one_pair_is_written_exactly_as_before_several_vehicles():
    text = to_toml(load_experiment(EXPERIMENTS / "scenario1.toml"))
    written = tomllib.loads(text)
    assert written == BASE  # the same tables, keys and values as the file: no derived key spelt out
    assert [list(written[s]) for s in ("uav", "ugv", "link")] == [list(BASE[s]) for s in ("uav", "ugv", "link")]
    assert "\n[uav]\n" in text and "\n[ugv]\n" in text and "[[uav]]" not in text


def test_several_pairs_round_trip_as_arrays():
    exp = parse_experiment_data(pairs_with(uav={"controller_id": 200}), "three.toml")
    text = to_toml(exp)
    assert text.count("[[uav]]") == 3 and text.count("[[ugv]]") == 3 and text.count("lands_on") == 3
    assert text.count("rendezvous_point_m") == 3 and text.count("controller_id = 200") == 1
    assert parse_experiment(text, "again.toml") == exp


def test_a_one_pair_file_with_its_own_keys_round_trips():
    data = with_value(BASE, "ugv", "rendezvous_point_m", [6.0, 2.5, 0.0])
    data["uav"]["controller_id"] = 120
    exp = parse_experiment_data(data)
    text = to_toml(exp)
    assert "rendezvous_point_m = [6.0, 2.5, 0.0]" in text and "controller_id = 120" in text
    assert parse_experiment(text) == exp and exp.controller_ids(0) == (100, 120, 102)


def test_simulate_flies_several_pairs_and_reports_each(tmp_path: Path):
    result = CliRunner().invoke(app, ["simulate", str(THREE_PAIRS_PATH), "--out", str(tmp_path / "run"), "-q"])
    assert result.exit_code == 0, result.output
    metrics = (tmp_path / "run" / "metrics.csv").read_text()
    for pair in (1, 2, 3):
        assert f"pair{pair}_landing_time_s,159.88" in metrics
    header = (tmp_path / "run" / "timeseries.csv").read_text().splitlines()[0]
    assert header.startswith("time_s,pair,uav_x_m")

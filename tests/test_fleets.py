"""Fleets: several UAVs and UGVs on a communication graph, deck slots, vehicles avoiding each other,
the central joint controller, and the networked linear model (README "Fleets")."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
import scipy.linalg
from typer.testing import CliRunner

from conftest import EXPERIMENTS
from rvzcli.analysis.fleet_linear import fleet_loop, initial_state
from rvzcli.analysis.linear import consensus_loop, joint_loop
from rvzcli.cli import app
from rvzcli.config.experiment import Experiment, load_experiment, load_raw, parse_experiment_data, to_toml
from rvzcli.control import registry
from rvzcli.control.base import Known
from rvzcli.control.gains import lqr_gain
from rvzcli.control.vehicle_avoidance import X, Y, Z
from rvzcli.engine.loop import simulate
from rvzcli.engine.metrics import Termination
from rvzcli.engine.world import build_world

EXAMPLES = ("fleet-4x4-ring", "fleet-crossing", "fleet-2-uavs-1-ugv")


def fleet(name: str) -> Experiment:
    return load_experiment(EXPERIMENTS / f"{name}.toml")


def no_avoidance(exp: Experiment) -> Experiment:
    return dataclasses.replace(exp, avoidance=dataclasses.replace(exp.avoidance, vehicle_safe_distance_m=0.0))


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, str], object]:
    return {(name, c): simulate(fleet(name), c) for name in EXAMPLES for c in ("consensus", "joint")}


@pytest.mark.parametrize("name", EXAMPLES)
@pytest.mark.parametrize("controller", ["consensus", "joint"])
def test_every_uav_lands_on_its_slot_and_no_two_vehicles_touch(runs, name: str, controller: str):
    exp, result = fleet(name), runs[(name, controller)]
    m = result.metrics
    assert m.termination is Termination.LANDED and len(m.pairs) == len(exp.uavs)
    rows = np.asarray(result.timeseries)
    by_id = {g.system_id: g for g in exp.ugvs}
    tolerance = exp.rendezvous.landing_position_tolerance_m
    for p, (pair, uav) in enumerate(zip(m.pairs, exp.uavs, strict=True)):
        assert pair.landing_time_s is not None and pair.landing_time_s <= m.landing_time_s
        assert abs(pair.final_uav_altitude_m - exp.rendezvous.landing_altitude_m) < 0.05
        last = rows[rows[:, 1] == p + 1][-1]
        offset = np.hypot(last[2] - last[5] - uav.deck_slot_m[0], last[3] - last[6] - uav.deck_slot_m[1])
        assert offset < 2 * tolerance  # on its slot (the last row is the tick before the landing step)
        place = by_id[uav.lands_on].slot_m  # and the pair's UGV near its place at the rendezvous
        assert math.hypot(last[5] - place[0], last[6] - place[1]) < 0.6
    assert m.landing_time_s == max(p.landing_time_s for p in m.pairs)
    body = 2 * exp.avoidance.vehicle_radius_m
    assert m.separations and min(s.distance_m for s in m.separations) > body  # least separation > 0 throughout
    # the run's least first, then each vehicle's own least to any other (a UGV that carries every other
    # vehicle has none): the run's is the least of these
    names = [f"UAV {u.system_id}" for u in exp.uavs] + [f"UGV {g.system_id}" for g in exp.ugvs]
    carried = {(f"UAV {u.system_id}", f"UGV {u.lands_on}") for u in exp.uavs}
    measured = {a for a in names for b in names if a != b and (a, b) not in carried and (b, a) not in carried}
    own = m.separations[1:]
    assert sorted(s.first for s in own) == sorted(measured)
    assert all((s.first, s.second) not in carried and (s.second, s.first) not in carried for s in own)
    assert m.separations[0].distance_m == min(s.distance_m for s in own)


def test_without_the_vehicles_virtual_force_the_crossing_paths_collide(runs):
    """fleet-crossing.toml's paths cross: the other vehicles as moving obstacles keep them apart."""
    avoiding = runs[("fleet-crossing", "consensus")].metrics
    blind = simulate(no_avoidance(fleet("fleet-crossing")), "consensus").metrics
    assert blind.termination is Termination.COLLISION and blind.collision == "UGV 2 touched UGV 4"
    assert blind.separations[0].distance_m < 2 * fleet("fleet-crossing").avoidance.vehicle_radius_m
    q = fleet("fleet-crossing").avoidance.vehicle_safe_distance_m
    assert avoiding.separations[0].distance_m < 2 * 0.3 + q  # the force did act (within q of touching)


def test_each_consensus_controller_hears_only_its_vehicle_its_graph_neighbours_and_its_uavs():
    exp = no_avoidance(fleet("fleet-4x4-ring"))
    world, vehicles = build_world(exp, registry.get("consensus"),
                                  ticks_per_call=1, write_tlog=False)
    ids = [v.system_id for v in vehicles]
    heard = {int(world.ci[c, 1]): sorted(ids[v] for v in world.heard[c, :world.ci[c, 5]])
             for c in range(world.ci.shape[0])}
    assert heard[102] == [1, 2, 4, 8]  # UGV 2's controller: UGV 2, its UAV 1, its ring neighbours 4 and 8
    assert heard[105] == [2, 3, 4, 6]
    assert heard[101] == [1, 2]  # UAV 1's controller: UAV 1 and its UGV
    avoiding, _ = build_world(fleet("fleet-4x4-ring"), registry.get(
        "consensus"), ticks_per_call=1, write_tlog=False)
    assert int(avoiding.ci[0, 5]) == 2 + 2 + 6  # and, avoiding, the 6 vehicles it is not paired with


def test_the_central_joint_controller_is_one_system_commanding_every_vehicle():
    exp = fleet("fleet-4x4-ring")
    world, vehicles = build_world(exp, registry.get("joint"),
                                  ticks_per_call=1, write_tlog=False)
    assert world.ci.shape[0] == 1 and int(world.ci[0, 1]) == exp.link.joint_controller_id
    assert int(world.ci[0, 5]) == int(world.ci[0, 6]) == len(vehicles) == 8


def test_the_vehicle_force_reads_known_positions():
    assert (X, Y, Z) == (Known.x_m, Known.y_m, Known.z_m)


def test_one_pair_networked_models_are_eq_22_and_the_joint_model():
    exp = load_experiment(EXPERIMENTS / "scenario1.toml")
    c, j = exp.consensus, exp.joint
    assert np.sort_complex(fleet_loop(exp).poles) == pytest.approx(
        np.sort_complex(consensus_loop(c.k1, c.k2, c.k3, c.k4).poles), abs=1e-12)
    assert np.sort_complex(fleet_loop(exp, "joint").poles) == pytest.approx(
        np.sort_complex(joint_loop(lqr_gain(j.lqr_q, j.lqr_r), j.k_r).poles), abs=1e-12)


# An obstacle-free fleet run against the networked model: positions from the timeseries (shifted to
# each vehicle's place), the model by the matrix exponential. As for one pair (tests/test_linear_model)
# the UAV is not the ideal double integrator: its attitude loop (10 rad/s) realises a commanded
# acceleration about 0.2 s late and setpoints are held for a 20 ms tick. Starting 8 m from their
# places the gap is at most 0.21 m, 2.6 % of the initial offset; 3 % is the stated tolerance.
FLEET_TOLERANCE = 0.03


def deviation(exp: Experiment, controller: str) -> tuple[float, float]:
    """(largest |position_sim - position_linear| over every vehicle, both axes [m], the initial offset)."""
    result = simulate(exp, controller)
    assert result.metrics.termination is Termination.TIME_LIMIT  # (not landed: nobody frozen)
    rows = np.asarray(result.timeseries)[::25]
    loop = fleet_loop(exp, controller)
    order = [g.system_id for g in exp.ugv_order]
    n_g, worst, start = len(order), 0.0, 0.0
    times = rows[rows[:, 1] == 1][:, 0]
    step = scipy.linalg.expm(loop.a * (times[1] - times[0]))  # the rows are equally spaced from t = 0
    for axis in (0, 1):
        x0 = initial_state(exp, axis)
        start = max(start, float(np.abs(x0).max()))
        predicted = np.array(list(itertools.accumulate(range(len(times) - 1), lambda x, _: step @ x, initial=x0)))
        for p, uav in enumerate(exp.uavs):
            mine = rows[rows[:, 1] == p + 1]
            j = order.index(uav.lands_on)
            place = exp.ugv_order[j].slot_m[axis]
            worst = max(worst, float(np.abs(mine[:, 2 + axis] - place - uav.deck_slot_m[axis]
                                            - predicted[:, n_g + p]).max()),
                        float(np.abs(mine[:, 5 + axis] - place - predicted[:, j]).max()))
    return worst, start


@pytest.mark.parametrize("controller", ["consensus", "joint"])
def test_an_obstacle_free_fleet_follows_the_networked_linear_model(controller: str):
    ring = no_avoidance(fleet("fleet-4x4-ring").without_obstacles())
    exp = dataclasses.replace(ring, sim=dataclasses.replace(ring.sim, duration_s=120.0))
    worst, start = deviation(exp, controller)
    assert worst < FLEET_TOLERANCE * start


def test_rvz_stability_prints_the_networked_poles_and_the_slowest_modes_vehicles():
    result = CliRunner().invoke(app, ["stability", str(EXPERIMENTS / "fleet-4x4-ring.toml")])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    pole, share = fleet_loop(fleet("fleet-4x4-ring")).slowest_mode()
    assert f"consensus fleet: stable (slowest pole {pole.real:.4g} 1/s" in text
    top = max(share, key=share.get)
    assert f"its mode lives on {top} {100 * share[top]:.0f} %" in text
    assert "joint fleet: stable" in text and "repeated 4 times" in text


def test_the_busiest_node_of_a_consensus_fleet_stays_put_while_the_joint_controllers_grows_with_n():
    from rvzcli.studies.scale import busiest_node, generated_fleet

    for n in (1, 4, 9):
        exp = generated_fleet(n)
        assert len(exp.uavs) == len(exp.ugvs) == n and exp.consensus.ugv_graph == (
            tuple((2 * p + 2, 2 * ((p + 1) % n) + 2) for p in range(n)) if n > 2 else ())
        consensus, _ = busiest_node(exp, "consensus")
        joint, node = busiest_node(exp, "joint")
        assert consensus == (4 if n < 3 else 5)  # a UGV's controller: its UGV, UAV, two neighbours in; one out
        assert joint == 4 * n and (n == 1 or node.startswith("joint controller"))  # 2N positions in, 2N out


def test_rvz_scale_refuses_bad_pair_counts_in_one_line():
    for text in ("0,2", "1,x", "128"):
        result = CliRunner().invoke(app, ["scale", "--pairs", text, "--out", "/nonexistent/never"])
        assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1 and "--pairs" in result.output


def test_inspect_lists_every_system_and_plot_draws_every_vehicle(tmp_path):
    run, short = tmp_path / "run", tmp_path / "short.toml"  # 20 s: the UAVs pass closest at 8 s
    short.write_text((EXPERIMENTS / "fleet-2-uavs-1-ugv.toml").read_text().replace("duration_s = 400.0",
                                                                                  "duration_s = 20.0"))
    runner = CliRunner()
    result = runner.invoke(app, ["simulate", str(short), "-c", "joint", "-q", "--out", str(run)])
    assert result.exit_code == 0, result.output
    listed = runner.invoke(app, ["inspect", str(run)])
    assert listed.exit_code == 0
    systems = {int(line.split(",")[0].split()[1]) for line in listed.output.splitlines() if line.startswith("system ")}
    assert systems == {1, 2, 3, 100}  # two UAVs, their UGV, the one central joint controller
    from rvzcli.reporting.fleet_plot import least_separation
    from rvzcli.reporting.series import extract_series

    series = extract_series(run / "run.tlog")
    assert [t.system_id for t in series.tracks] == [1, 2, 3]
    _, least = least_separation(series, [(1, 3, (-0.5, 0.0)), (2, 3, (0.5, 0.0))])
    measured = simulate(load_experiment(short), "joint").metrics.separations[0].distance_m
    assert least.min() == pytest.approx(measured, abs=0.02)  # from the telemetry, sampled: as the engine's
    from rvzcli.reporting.fleet_plot import fleet_figure, is_fleet

    assert is_fleet(series)  # so rvz plot writes fleet.png besides the paper's figures
    fleet_figure(series, "fleet").savefig(tmp_path / "fleet.png")
    assert (tmp_path / "fleet.png").stat().st_size > 10_000


def test_a_ugv_no_uav_lands_on_keeps_its_place_in_the_formation_from_its_neighbours_telemetry(tmp_path):
    """A fifth wheel: UGV 9 does not know p_r and carries no UAV; joined to UGV 3 on the graph, it
    drives to p_r + [0, -3], 3 m from UGV 3's place, while the two UAVs land on UGV 3. Its own rows in
    metrics.csv (ugv9_...) agree with what its telemetry and setpoints in the tlog say, and rvz inspect
    lists it."""
    from pymavlink import mavutil

    from rvzcli.reporting.series import extract_series
    from rvzcli.studies.runs import read_metrics

    data = load_raw((EXPERIMENTS / "fleet-2-uavs-1-ugv.toml").read_text())
    data["ugv"].append({**data["ugv"][0], "system_id": 9, "position_m": [-3.0, -3.0], "knows_rendezvous": False,
                        "formation_offset_m": [0.0, -3.0]})
    data["consensus"]["ugv_graph"] = [[3, 9]]
    exp = parse_experiment_data(data)
    path = tmp_path / "fifth-wheel.toml"
    path.write_text(to_toml(exp))
    run = tmp_path / "run"
    runner = CliRunner()
    result = runner.invoke(app, ["simulate", str(path), "-q", "--out", str(run)])
    assert result.exit_code == 0, result.output
    assert "UGV 9 (no UAV)" in result.output  # the summary's line for it
    m = {k: float(v) for k, v in read_metrics(run).items() if k.startswith("ugv9_")}
    assert read_metrics(run)["termination"] == "landed"
    tracks = {t.system_id: t for t in extract_series(run / "run.tlog").tracks}
    me, place = tracks[9].position_m, np.add(exp.rendezvous.point_m[:2], (0.0, -3.0))  # p_r + its offset
    assert m["ugv9_final_ugv_to_rendezvous_m"] == pytest.approx(np.hypot(*(me[-1, :2] - place)), abs=0.01)
    assert m["ugv9_final_ugv_to_rendezvous_m"] < 0.5  # it closed in on its place from 5 m away
    assert m["ugv9_distance_ugv_m"] == pytest.approx(tracks[9].path_length_m()[-1], rel=0.01)
    others = [np.linalg.norm(tracks[s].position_m - me * [1, 1, 0], axis=1) for s in (1, 2, 3)]  # a UGV at z = 0
    assert m["ugv9_min_separation_m"] == pytest.approx(min(d.min() for d in others), abs=0.02)
    clearance = min(np.linalg.norm(me[:, :2] - o.position_m[:2], axis=1).min() - o.radius_m for o in exp.obstacles)
    assert m["ugv9_min_clearance_ugv_m"] == pytest.approx(clearance, abs=0.02)  # spheres; the UGV at z = 0
    log, effort, last = mavutil.mavlink_connection(str(run / "run.tlog"), dialect="common"), 0.0, None
    while (msg := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        if msg.target_system == 9:  # its command held for one tick (eq. 24, zero-order hold)
            effort += (msg.vx ** 2 + msg.vy ** 2) * exp.link.tick_s
            last = msg
    assert last is not None and m["ugv9_effort_ugv_total"] == pytest.approx(effort, rel=0.01)
    listed = runner.invoke(app, ["inspect", str(run / "run.tlog")])
    assert listed.exit_code == 0 and any(line.startswith("system 9,") for line in listed.output.splitlines())


def test_a_fleet_past_255_system_ids_is_refused_in_one_line(tmp_path):
    """The ring's UGV controllers at [link] ugv_controller_id + 3 j: from 250, the third would be 256."""
    text = (EXPERIMENTS / "fleet-4x4-ring.toml").read_text()
    assert "ugv_controller_id = 102 " in text
    path = tmp_path / "too-many.toml"
    path.write_text(text.replace("ugv_controller_id = 102 ", "ugv_controller_id = 250 "))
    result = CliRunner().invoke(app, ["simulate", str(path), "-q", "--out", str(tmp_path / "run")])
    lines = result.output.strip().splitlines()
    assert result.exit_code != 0 and len(lines) == 1 and "Traceback" not in result.output, result.output
    assert lines[0].endswith("would be system id 256; MAVLink has 255 system ids per link"), lines
    assert not (tmp_path / "run").exists()


def test_a_fleet_without_obstacles_writes_its_metrics_with_no_obstacle_in_reach(tmp_path):
    """fleet-crossing.toml has no obstacles: each vehicle's least clearance to any obstacle is inf."""
    from rvzcli.studies.runs import read_metrics

    short = tmp_path / "crossing.toml"
    text = (EXPERIMENTS / "fleet-crossing.toml").read_text()
    short.write_text(text.replace("duration_s = 600.0", "duration_s = 5.0"))
    assert load_experiment(short).sim.duration_s == 5.0 and not load_experiment(short).obstacles
    result = CliRunner().invoke(app, ["simulate", str(short), "-q", "--out", str(tmp_path / "run")])
    assert result.exit_code == 0, result.output
    metrics = read_metrics(tmp_path / "run")
    clearances = [float(v) for k, v in metrics.items() if "min_clearance" in k]
    assert len(clearances) == 2 * 2 and all(c == math.inf for c in clearances)  # a UAV's and a UGV's per pair

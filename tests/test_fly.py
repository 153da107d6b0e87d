"""`rvz fly`: rvz's consensus controllers, the in-process code, flying px4-mode vehicles of `rvz serve`
in lock-step on 127.0.0.1; a vehicle that refuses arming ends the flight with the refusal named."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner
from udp_peers import start_run

from conftest import EXPERIMENTS
from rvzcli.cli import app
from rvzcli.config.experiment import load_experiment
from rvzcli.engine.loop import simulate
from rvzcli.link.tlog import TlogWriter
from rvzcli.live.fly import Flight, FlightAborted, FlyOptions
from rvzcli.live.transport import LiveOptions, Pacing
from rvzcli.live.udp import Direction, LinkAddress, UdpPort
from rvzcli.onboard.state import VehicleInts

LOCKSTEP = LiveOptions(Pacing.LOCKSTEP, answer_timeout_s=3.0, connect_timeout_s=20.0)


@pytest.fixture(scope="module")
def faster_scenario(tmp_path_factory) -> Path:
    """Scenario 1 with time scaled by 10 (gains K1, K2, K4, kd x10; K3, kp x100): lands near t = 14.6 s."""
    text = (EXPERIMENTS / "scenario1.toml").read_text()
    for old, new in (("duration_s = 400.0", "duration_s = 30.0"), ("k1 = 0.03 ", "k1 = 0.3 "),
                     ("k2 = 0.034 ", "k2 = 0.34 "), ("k3 = 0.04 ", "k3 = 4.0 "), ("k4 = 0.2 ", "k4 = 2.0 "),
                     ("kp = 0.02 ", "kp = 2.0 "), ("kd = 0.48 ", "kd = 4.8 ")):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("faster") / "faster.toml"
    path.write_text(text)
    return path


def fly(exp, address, tmp_path: Path, lines: list[str]) -> Flight:
    port = UdpPort(LinkAddress(Direction.OUT, *address))
    try:
        with TlogWriter(tmp_path / "fly.tlog") as tlog:
            flight = Flight(exp, "consensus", {exp.uav.system_id: port, exp.ugv.system_id: port},
                            FlyOptions(connect_timeout_s=20.0, lost_after_s=5.0), tlog, lines.append)
            try:
                flight.fly()
            finally:
                flight.write_metrics(tmp_path)
    finally:
        port.close()
    return flight


def test_fly_lands_px4_vehicles_in_lockstep_as_the_in_process_run(tmp_path, faster_scenario):
    exp = load_experiment(faster_scenario).replace({"uav.autopilot": "px4", "ugv.autopilot": "px4"})
    reference = simulate(load_experiment(faster_scenario), "consensus").metrics.landing_time_s
    assert reference is not None
    run = start_run(exp, tmp_path / "served", LOCKSTEP)
    lines: list[str] = []
    flight = fly(exp, run.address, tmp_path, lines)
    served = run.join(30.0).metrics
    assert flight.outcome == "landed", lines
    assert served.termination.value.startswith("landed")
    # the vehicles held (in AUTO.LOITER) until OFFBOARD: the landing comes that much later, no more
    assert 0 < flight.offboard_s < 0.5
    assert served.landing_time_s == pytest.approx(reference + flight.offboard_s, abs=0.03)
    assert abs(served.landing_time_s - reference) < 0.01 * reference
    assert abs(flight.landing_s - served.landing_time_s) <= exp.link.tick_s  # as the vehicle reported it
    vi = run.transport.run.world.vi
    assert vi[0, VehicleInts.armed] == 0  # the UAV disarmed itself on touchdown (PX4's auto-disarm)
    assert (tmp_path / "fly.tlog").stat().st_size > 0 and (tmp_path / "metrics.csv").exists()


def test_fly_names_the_refusal_of_a_vehicle_that_will_not_arm(tmp_path, faster_scenario):
    exp = load_experiment(faster_scenario).replace({"uav.autopilot": "px4", "ugv.autopilot": "px4",
                                                    "sim.duration_s": 2.0})
    run = start_run(exp, tmp_path / "served", LiveOptions(Pacing.LOCKSTEP, answer_timeout_s=0.5,
                                                          connect_timeout_s=20.0))
    lines: list[str] = []

    port = UdpPort(LinkAddress(Direction.OUT, *run.address))
    try:
        flight = Flight(exp, "consensus", {1: port, 2: port}, FlyOptions(connect_timeout_s=20.0), None,
                        lines.append)
        # the UGV's pre-arm checks fail once the served run has started
        while run.transport.run is None:
            flight._receive(0.05)
            flight._hello()
        run.transport.run.world.vi[1, VehicleInts.prearm_ok] = 0
        with pytest.raises(FlightAborted, match="UGV refused MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_DENIED"):
            flight.fly()
    finally:
        port.close()
    assert any("refused MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_DENIED" in line for line in lines)
    run.join(60.0)


def test_fly_command_refuses_bad_options():
    result = CliRunner().invoke(app, ["fly", "--speed-limit", "0"])
    assert result.exit_code != 0 and "--speed-limit must be > 0" in result.output


def test_fly_holds_both_vehicles_when_one_leaves_the_geofence(tmp_path, faster_scenario):
    exp = load_experiment(faster_scenario).replace({"uav.autopilot": "px4", "ugv.autopilot": "px4",
                                                    "sim.duration_s": 2.0})
    run = start_run(exp, tmp_path / "served", LiveOptions(Pacing.LOCKSTEP, answer_timeout_s=0.5,
                                                          connect_timeout_s=20.0))
    port = UdpPort(LinkAddress(Direction.OUT, *run.address))
    lines: list[str] = []
    try:
        flight = Flight(exp, "consensus", {1: port, 2: port}, FlyOptions(connect_timeout_s=20.0, geofence_m=1.0),
                        None, lines.append)
        with pytest.raises(FlightAborted, match="left the geofence"):
            flight.fly()
    finally:
        port.close()
    run.join(60.0)
    vi = run.transport.run.world.vi
    assert list(vi[:, VehicleInts.mode]) == [1, 1]  # both in hold (AUTO.LOITER)
    assert "aborted: " in flight.outcome

"""`rvz serve`: external controllers over UDP (127.0.0.1 only; every wait bounded)."""

from __future__ import annotations

import csv
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from udp_peers import UAV, UAV_CTRL, UGV, UGV_CTRL, Hold, ScriptedController, encoder, setpoint, start_run

from conftest import EXPERIMENTS, ROOT, scenario, shortened
from rvzcli.config.experiment import load_experiment
from rvzcli.engine.loop import ControllerChoice
from rvzcli.link.signing import load_signing_key
from rvzcli.live.transport import LiveOptions, Pacing
from rvzcli.studies.runs import claim_directory, execute_run, read_metrics

EXAMPLE = ROOT / "experiments" / "external_consensus.py"
# answer timeout well above a loaded CI machine's scheduling delays: a test must not depend on load
LOCKSTEP = LiveOptions(Pacing.LOCKSTEP, answer_timeout_s=3.0, connect_timeout_s=20.0)


def read_rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "timeseries.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def fast_scenario(tmp_path_factory) -> Path:
    """Scenario 1 with time scaled by 5 (gains K1, K2, K4, kd x5; K3, kp x25): lands near t = 29 s."""
    text = (EXPERIMENTS / "scenario1.toml").read_text()
    for old, new in (("duration_s = 400.0", "duration_s = 60.0"), ("k1 = 0.03 ", "k1 = 0.15 "),
                     ("k2 = 0.034 ", "k2 = 0.17 "), ("k3 = 0.04 ", "k3 = 1.0 "), ("k4 = 0.2 ", "k4 = 1.0 "),
                     ("kp = 0.02 ", "kp = 0.5 "), ("kd = 0.48 ", "kd = 2.4 ")):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("fast") / "fast.toml"
    path.write_text(text)
    return path


def test_example_controller_in_lockstep_reproduces_the_in_process_run(tmp_path, fast_scenario):
    exp = load_experiment(fast_scenario)
    reference_dir = claim_directory(tmp_path / "in-process", force=False)
    reference = execute_run(exp, ControllerChoice.CONSENSUS, reference_dir)
    assert reference.metrics.landing_time_s is not None  # the comparison is about a landing

    key_file = tmp_path / "key.txt"
    key_file.write_text("a shared passphrase\n")
    options = LiveOptions(Pacing.LOCKSTEP, answer_timeout_s=5.0, connect_timeout_s=20.0,
                          signing_key=load_signing_key(key_file))
    run = start_run(exp, tmp_path / "served", options)
    example = subprocess.run(
        [sys.executable, str(EXAMPLE), str(fast_scenario), "--link", "udpout:{}:{}".format(*run.address),
         "--signing-key-file", str(key_file), "--timeout", "20"],
        capture_output=True, text=True, timeout=120)
    served = run.join()
    assert example.returncode == 0, example.stderr
    m, r = served.metrics, reference.metrics
    assert m.termination is r.termination
    assert m.landing_time_s == r.landing_time_s  # to the step: the same plant steps, bit for bit
    assert f"descent started at {r.descent_start_s:.2f} s" in example.stdout
    for key in ("distance_ugv_m", "distance_uav_m", "final_separation_m", "final_uav_altitude_m",
                "min_clearance_uav_m", "min_clearance_ugv_m"):
        assert getattr(m, key) == getattr(r, key), key
    # efforts integrate the applied command: float32 off the wire here, float64 in the process
    assert m.effort_ugv_total == pytest.approx(r.effort_ugv_total, rel=1e-6)
    assert m.effort_uav_total == pytest.approx(r.effort_uav_total, rel=1e-6)
    assert math.isnan(m.effort_ugv_controller)  # the wire carries no split into u and u_oa
    ours, theirs = read_rows(run.run_dir), read_rows(reference_dir)
    assert len(ours) == len(theirs)
    for column in ("time_s", "uav_x_m", "uav_y_m", "uav_z_m", "ugv_x_m", "ugv_y_m", "ugv_heading_rad"):
        assert [row[column] for row in ours] == [row[column] for row in theirs], column
    metrics = read_metrics(run.run_dir)
    assert metrics["controller"] == "external"
    assert metrics["lockstep_unanswered_ticks"] == "0"
    assert int(metrics["setpoints_accepted"]) == 2 * len(ours)
    assert metrics["setpoints_rejected"] == "0"


def hover_and_drive(ms: int, _latest) -> list[bytes]:
    """UAV: accelerate north at 0.2 m/s^2; UGV: drive east at 0.3 m/s (NED setpoints)."""
    return [setpoint(encoder(UAV_CTRL), UAV, ms, (0.2, 0.0, 0.0)),
            setpoint(encoder(UGV_CTRL), UGV, ms, (0.0, 0.3, 0.0))]


def test_lost_link_holds_after_the_timeout_and_the_run_reports_it(tmp_path):
    exp = shortened(scenario(1), 5.0)
    # once the controller counts as lost the ticks are paced to real time x speed: x8 keeps the test short
    run = start_run(exp, tmp_path / "lost", dataclasses.replace(LOCKSTEP, speed=8.0))
    controller = ScriptedController(run.address, lambda ms, latest: hover_and_drive(ms, latest) if ms < 1000 else [])
    thread = controller.start()
    result = run.join()
    thread.join(10)
    assert controller.finished
    metrics = read_metrics(run.run_dir)
    last_answer_s, timeout_s = 0.98, exp.link.lost_link_timeout_s
    for name in ("uav", "ugv"):
        assert metrics[f"lost_link_holds_{name}"] == "1"
        assert float(metrics[f"lost_link_first_s_{name}"]) == pytest.approx(last_answer_s + timeout_s)
        assert float(metrics[f"lost_link_held_s_{name}"]) == pytest.approx(
            result.metrics.end_time_s - last_answer_s - timeout_s)
    assert metrics["lockstep_unanswered_ticks"] == "1"  # waited once, then went on without the silent controller
    assert int(metrics["lockstep_lost_ticks"]) == len(read_rows(run.run_dir)) - 50  # 50 ticks answered
    assert float(metrics["link_wall_time_s"]) >= LOCKSTEP.answer_timeout_s + (5.0 - 1.0) / 8.0  # never unpaced
    rows = read_rows(run.run_dir)
    t = np.array([float(r["time_s"]) for r in rows])
    ugv_x = np.array([float(r["ugv_x_m"]) for r in rows])
    uav_y = np.array([float(r["uav_y_m"]) for r in rows])
    hold = t >= last_answer_s + timeout_s + exp.link.tick_s
    # the UGV stopped dead; it had been driving east at 0.3 m/s
    assert ugv_x[hold] == pytest.approx(ugv_x[hold][0], abs=1e-12)
    assert ugv_x[hold][0] - ugv_x[0] == pytest.approx(0.3 * (last_answer_s + timeout_s), rel=1e-6)  # float32
    # the UAV kept its last setpoint (0.2 m/s^2 north) until the hold, then brakes with a = -k v. It peaks
    # a little after the hold began, a little below 0.2 * 1.98 m/s, and decays a little faster than
    # exp(-k t): the attitude loop's lag (time constant ~0.2 s) adds a pole, the slow one near -1.4 k
    speed = np.gradient(uav_y, t)
    peak = int(np.argmax(speed))
    assert last_answer_s + timeout_s <= t[peak] <= last_answer_s + timeout_s + 0.3
    assert speed[peak] == pytest.approx(0.2 * (last_answer_s + timeout_s), rel=0.15)
    assert np.all(np.diff(speed[peak + 10:-1]) < 0)
    k = exp.link.lost_link_brake_1_s
    tail = slice(len(t) - 100, len(t) - 1)  # the last 2 s
    rate = -np.polyfit(t[tail], np.log(speed[tail]), 1)[0]
    assert k < rate < 2 * k
    assert speed[-2] < 0.05 * speed[peak]


def bad_packets(ms: int, _latest) -> list[bytes]:
    """At t = 0.2 s, every kind of bad input before the proper answers; one stale setpoint after."""
    good = hover_and_drive(ms, _latest)
    if ms != 200:
        return good
    uav_ctrl, stranger = encoder(UAV_CTRL), encoder(77)
    corrupt = bytearray(setpoint(uav_ctrl, UAV, ms, (1.0, 0.0, 0.0)))
    corrupt[-1] ^= 0xFF
    heartbeat = stranger.heartbeat_encode(6, 8, 0, 0, 4).pack(stranger)
    unknown = bytearray(heartbeat)
    unknown[7:10] = (60000).to_bytes(3, "little")  # a message id the common dialect lacks: its CRC cannot be checked
    return [
        bytes(unknown),  # malformed: unknown message id
        b"\x00\x01 not mavlink at all",  # malformed
        bytes(corrupt),  # malformed: bad CRC
        setpoint(uav_ctrl, UAV, ms, (1.0, 0.0, 0.0))[:20],  # malformed: truncated
        b"junk" + heartbeat,  # malformed prefix, then a whole packet
        setpoint(uav_ctrl, 42, ms, (1.0, 0.0, 0.0)),  # to an unknown system
        setpoint(uav_ctrl, UAV, ms, (math.nan, 0.0, 0.0)),  # non-finite
        setpoint(uav_ctrl, UAV, ms, (9.0, 0.0, 0.0), frame=mavlink2.MAV_FRAME_BODY_NED),  # frame
        setpoint(encoder(UGV_CTRL), UGV, ms, (0.0, 9.0, 0.0), type_mask=ACC_MASK),  # type_mask
        setpoint(stranger, UAV, ms, (9.0, 0.0, 0.0)),  # not one of the UAV's controllers
        setpoint(uav_ctrl, UAV, ms + 20, (9.0, 0.0, 0.0)),  # answers telemetry not sent yet
        *good,
        setpoint(uav_ctrl, UAV, ms - 20, (9.0, 0.0, 0.0)),  # older than the one just obeyed
    ]


ACC_MASK = 3135


def test_bad_packets_are_counted_and_change_nothing(tmp_path):
    exp = shortened(scenario(1), 1.0)
    results = {}
    for name, answer in (("clean", hover_and_drive), ("dirty", bad_packets)):
        run = start_run(exp, tmp_path / name, LOCKSTEP)
        ScriptedController(run.address, answer).start()
        run.join()
        results[name] = (read_rows(run.run_dir), read_metrics(run.run_dir))
    (clean_rows, clean), (dirty_rows, dirty) = results["clean"], results["dirty"]
    # nothing bad reached a plant (a tick is answered only by a setpoint the vehicle obeyed, so the refused
    # ones in the same burst cannot let the run move on early)
    assert dirty_rows == clean_rows
    assert dirty["link_malformed"] == "5"
    assert dirty["link_unknown_messages"] == "1" and dirty["link_not_logged_unknown_message_id"] == "1"
    data, i, ids = (tmp_path / "dirty" / "run.tlog").read_bytes(), 0, set()
    while i < len(data):  # records: 8-byte stamp, then a MAVLink 2 packet (every one whole)
        ids.add(int.from_bytes(data[i + 15:i + 18], "little"))
        i += 8 + 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
    assert i == len(data) and 60000 not in ids and mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED in ids
    assert dirty["setpoints_to_unknown_system"] == "1"
    expected = {"non_finite_value": 1, "unsupported_frame": 1, "unknown_source": 1,
                "stamped_ahead_of_the_vehicle": 1, "out_of_order": 1}
    for reason in ("unsigned", "bad_signature", "replayed_signature", "unknown_source", "unsupported_frame",
                   "non_finite_value", "stamped_ahead_of_the_vehicle", "out_of_order"):
        assert int(dirty[f"setpoints_refused_uav_{reason}"]) == expected.get(reason, 0), reason
    assert dirty["setpoints_refused_ugv_unsupported_type_mask"] == "1"
    assert int(dirty["setpoints_rejected"]) == 6
    assert dirty["setpoints_accepted"] == clean["setpoints_accepted"] == "100"
    assert dirty["lockstep_unanswered_ticks"] == "0"
    assert "77" in dirty["link_peer_systems"].split()


KEY = bytes(range(32))
SIGNED = LiveOptions(Pacing.LOCKSTEP, answer_timeout_s=3.0, connect_timeout_s=20.0, signing_key=KEY)


def signed_answers(key: bytes | None, replay_at: int | None = None, forge_at: int | None = None):
    """Answers signed with `key` (None: unsigned). Optionally, at one tick, first a replay of the previous
    tick's UAV packet, or a packet signed with another key."""
    uav, ugv = encoder(UAV_CTRL, key), encoder(UGV_CTRL, key)
    wrong = encoder(UAV_CTRL, bytes(32), timestamp=10**12)
    previous: list[bytes] = []

    def answer(ms: int, _latest) -> list[bytes]:
        extra = []
        if ms == replay_at:
            extra.append(previous[0])
        if ms == forge_at:
            extra.append(setpoint(wrong, UAV, ms, (9.0, 0.0, 0.0)))
        packets = [setpoint(uav, UAV, ms, (0.2, 0.0, 0.0)), setpoint(ugv, UGV, ms, (0.0, 0.3, 0.0))]
        previous[:] = packets
        return [*extra, *packets]

    return answer


def test_signed_setpoints_are_obeyed_and_replayed_or_forged_ones_refused(tmp_path):
    exp = shortened(scenario(1), 1.0)
    run = start_run(exp, tmp_path / "signed", SIGNED)
    ScriptedController(run.address, signed_answers(KEY, replay_at=400, forge_at=600)).start()
    run.join()
    m = read_metrics(run.run_dir)
    assert m["setpoints_accepted"] == "100"
    assert m["setpoints_refused_uav_replayed_signature"] == "1"
    assert m["setpoints_refused_uav_bad_signature"] == "1"
    assert m["setpoints_refused_uav_unsigned"] == "0"
    assert m["lost_link_holds_uav"] == "0"


def test_without_the_key_every_setpoint_is_refused_and_the_vehicles_hold(tmp_path):
    exp = shortened(scenario(1), 2.5)
    run = start_run(exp, tmp_path / "unsigned", dataclasses.replace(SIGNED, speed=8.0))
    ScriptedController(run.address, signed_answers(None)).start()
    result = run.join()
    m = read_metrics(run.run_dir)
    ticks = len(read_rows(run.run_dir))
    assert result.setpoints_accepted == 0
    # A refused setpoint is not an answer: the first tick waits once (--answer-timeout) for one the vehicle
    # obeys, then the controller counts as lost and the run goes on paced (real time x 8) without waiting for
    # it; how many of its (refused) setpoints arrive before the run ends then depends on the machine, so only
    # bounds are fixed.
    for name in ("uav", "ugv"):
        assert 1 <= int(m[f"setpoints_refused_{name}_unsigned"]) <= ticks
    assert m["lockstep_unanswered_ticks"] == "1"
    assert float(m["lost_link_first_s_uav"]) == pytest.approx(exp.link.lost_link_timeout_s)
    rows = read_rows(run.run_dir)
    assert {r["ugv_x_m"] for r in rows} == {repr(0.0)}  # never moved


def test_realtime_mode_applies_a_late_answer_at_the_next_tick(tmp_path):
    """The answer to the tick at 500 ms is held back until the next tick's telemetry has arrived, so it misses
    its tick whatever the machine's load, and is obeyed at the next one. The run holds at 0.9 s until the
    controller has answered the 880 ms tick, so every answer up to it is in before the run ends."""
    exp = shortened(scenario(1), 1.0)
    hold = Hold(at_s=0.9)
    run = start_run(exp, tmp_path / "realtime", LiveOptions(Pacing.REALTIME, speed=1.0, connect_timeout_s=20.0),
                    hold=hold)
    held: list[bytes] = []

    def late_once(ms: int, latest) -> list[bytes]:
        if ms >= 880:
            hold.release.set()  # the answers to every earlier tick have been sent
        if ms == 500:
            held.extend(hover_and_drive(ms, latest))  # sent only with the 520 ms answer
            return []
        out = [*held, *hover_and_drive(ms, latest)]
        held.clear()
        return out

    controller = ScriptedController(run.address, late_once)
    controller.start()
    result = run.join()
    m = read_metrics(run.run_dir)
    for name in ("uav", "ugv"):
        assert int(m[f"setpoints_late_{name}"]) >= 1
        refused = [k for k in m if k.startswith(f"setpoints_refused_{name}_")]
        assert refused and all(m[k] == "0" for k in refused), {k: m[k] for k in refused}
    # every whole packet received was either the controller's greeting heartbeat or an obeyed setpoint
    assert result.setpoints_accepted == int(m["link_packets_in"]) - controller.greetings
    assert result.setpoints_accepted >= 2 * 45  # both vehicles' answers to the ticks 0, 20, ..., 880 ms

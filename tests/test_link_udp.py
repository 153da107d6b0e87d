"""The pieces of the UDP link: addresses, framing, signing, what a vehicle refuses, the new keys."""

from __future__ import annotations

import hashlib
import math
import re
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from udp_peers import UAV, UAV_CTRL, UGV, UGV_CTRL, encoder, setpoint

from conftest import EXPERIMENTS, scenario
from rvzcli.config.experiment import ExperimentError, parse_experiment
from rvzcli.engine.loop import EXTERNAL, EngineRun
from rvzcli.engine.world import build_world
from rvzcli.link.signing import SignatureCheck, SigningKeyError, load_signing_key
from rvzcli.live.udp import Direction, Framer, LinkAddress, LinkAddressError, UdpPort, parse_link_address
from rvzcli.onboard.state import REFUSAL_REASONS, REFUSED_FIRST, VehicleFloats, VehicleInts

KEY = hashlib.sha256(b"test key").digest()


@pytest.mark.parametrize(("text", "expected"), [
    ("udpout:127.0.0.1:14550", LinkAddress(Direction.OUT, "127.0.0.1", 14550)),
    ("udpin:0.0.0.0:14555", LinkAddress(Direction.IN, "0.0.0.0", 14555)),
    ("udpin:14555", LinkAddress(Direction.IN, "127.0.0.1", 14555)),  # loopback unless named
    ("udpout:localhost:9", LinkAddress(Direction.OUT, "127.0.0.1", 9)),
])
def test_link_addresses(text, expected):
    assert parse_link_address(text) == expected


@pytest.mark.parametrize("text", ["udp", "serial:/dev/ttyUSB0", "udpin:", "udpin:127.0.0.1:0", "udpout:1:99999"])
def test_bad_link_addresses_are_one_line(text):
    with pytest.raises(LinkAddressError) as raised:
        parse_link_address(text)
    assert "\n" not in str(raised.value) and text in str(raised.value)


def test_sockets_stay_on_the_loopback_interface():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        free = probe.getsockname()[1]
    with UdpPort(parse_link_address(f"udpin:{free}")) as listening:
        assert listening.local == ("127.0.0.1", free)
    with UdpPort(parse_link_address("udpout:127.0.0.1:14550")) as sending:
        assert sending.local[0] == "127.0.0.1"
        assert sending.peers == [("127.0.0.1", 14550)]


def test_the_framer_splits_whole_packets_from_garbage():
    mav = encoder(UAV_CTRL, KEY)
    a, b = setpoint(mav, UAV, 20, (1.0, 2.0, 3.0)), setpoint(encoder(UGV_CTRL), UGV, 20, (0.5, 0.0, 0.0))
    bad_crc = bytearray(b)
    bad_crc[-2] ^= 1
    pieces = list(Framer().split(b"xx" + a + b + bytes(bad_crc) + a[:15]))
    kinds = [(p.message.get_type() if p.message else "junk", len(p.data)) for p in pieces]
    assert kinds == [("junk", 2), ("SET_POSITION_TARGET_LOCAL_NED", len(a)), ("SET_POSITION_TARGET_LOCAL_NED", len(b)),
                     ("junk", len(b) + 15)]
    assert pieces[1].data == a  # signature included: the vehicle checks it


def signed(key: bytes, timestamp: int, ms: int = 20, system: int = UAV_CTRL) -> M.MAVLink_message:
    packet = setpoint(encoder(system, key, timestamp), UAV, ms, (1.0, 0.0, 0.0))
    return M.MAVLink(None).decode(bytearray(packet))


def test_signature_check_accepts_the_key_and_refuses_the_rest():
    check = SignatureCheck(KEY)
    assert check(signed(KEY, 1000)) is None
    assert check(signed(KEY, 1000)) == "replayed signature"  # same stream, same timestamp
    assert check(signed(KEY, 999)) == "replayed signature"
    assert check(signed(KEY, 1001)) is None
    assert check(signed(KEY, 1, system=UGV_CTRL)) is None  # another stream has its own clock
    assert check(signed(bytes(32), 5000)) == "bad signature"
    unsigned = M.MAVLink(None).decode(bytearray(setpoint(encoder(UAV_CTRL), UAV, 20, (1.0, 0.0, 0.0))))
    assert check(unsigned) == "unsigned"


def test_a_forged_packet_does_not_block_the_real_controller():
    """pymavlink's own check_signature records a stream's timestamp before comparing the signature."""
    check = SignatureCheck(KEY)
    assert check(signed(bytes(32), 2**47)) == "bad signature"  # a forgery from the far future
    assert check(signed(KEY, 1000)) is None


def test_signing_keys_from_hex_or_passphrase(tmp_path):
    hex_file, phrase_file, empty = tmp_path / "hex", tmp_path / "phrase", tmp_path / "empty"
    hex_file.write_text(KEY.hex().upper() + "\n")
    phrase_file.write_text("correct horse\n")
    empty.write_text("  \n")
    assert load_signing_key(hex_file) == KEY
    assert load_signing_key(phrase_file) == hashlib.sha256(b"correct horse").digest()  # MAVProxy's rule
    with pytest.raises(SigningKeyError, match="empty"):
        load_signing_key(empty)


TICK_AT_100_MS = 5  # scenario 1 ticks at 50 Hz: tick 5 is t = 0.1 s


class ExternalVehicles:
    """The engine's two vehicles with no controller in the process, their clocks at 100 ms."""

    def __init__(self, signing: bool = False) -> None:
        self.run = EngineRun(scenario(1), None, None, ticks_per_call=10)
        self.check = SignatureCheck(KEY) if signing else None
        self.parser = M.MAVLink(None)
        self.run.begin_tick(TICK_AT_100_MS)

    def inject(self, packet: bytes) -> None:
        verdict = 0
        if self.check is not None and (reason := self.check(self.parser.decode(bytearray(packet)))) is not None:
            verdict = REFUSAL_REASONS.index(reason) + 1
        self.run.inject(packet, TICK_AT_100_MS, verdict)

    def refused(self, vehicle: int = 0) -> dict[str, int]:
        row = self.run.world.vi[vehicle]
        return {r: int(row[REFUSED_FIRST + i]) for i, r in enumerate(REFUSAL_REASONS) if row[REFUSED_FIRST + i]}

    def accepted(self, vehicle: int = 0) -> tuple[int, int]:
        row = self.run.world.vi[vehicle]
        return int(row[VehicleInts.accepted]), int(row[VehicleInts.late])

    def setpoint(self, vehicle: int = 0) -> tuple[float, float, float]:
        row = self.run.world.vf[vehicle]
        return tuple(float(row[VehicleFloats.setpoint_x + i]) for i in range(3))  # type: ignore[return-value]


@pytest.mark.parametrize(("packet", "reason"), [
    (setpoint(encoder(UAV_CTRL), UAV, 100, (math.inf, 0.0, 0.0)), "non-finite value"),
    (setpoint(encoder(UAV_CTRL), UAV, 100, (1.0, 0.0, 0.0), frame=M.MAV_FRAME_LOCAL_ENU), "unsupported frame"),
    (setpoint(encoder(UAV_CTRL), UAV, 100, (1.0, 0.0, 0.0), type_mask=3527), "unsupported type_mask"),
    (setpoint(encoder(UGV_CTRL), UAV, 100, (1.0, 0.0, 0.0)), "unknown source"),  # the UGV's controller
    (setpoint(encoder(UAV_CTRL), UAV, 120, (1.0, 0.0, 0.0)), "stamped ahead of the vehicle"),
    (setpoint(encoder(UAV_CTRL), UAV, 100, (1.0, 0.0, 0.0)), "unsigned"),
])
def test_what_a_vehicle_refuses(packet, reason):
    vehicles = ExternalVehicles(signing=reason == "unsigned")
    vehicles.inject(packet)
    assert vehicles.refused() == {reason: 1}
    assert vehicles.accepted() == (0, 0)
    assert vehicles.setpoint() == (0.0, 0.0, 0.0)  # still hovering


def test_a_vehicle_obeys_in_order_and_counts_late_answers():
    vehicles = ExternalVehicles()
    mav = encoder(UAV_CTRL)
    vehicles.inject(setpoint(mav, UAV, 80, (1.0, 2.0, -3.0)))  # answers older telemetry: late, obeyed
    assert vehicles.setpoint() == (2.0, 1.0, 3.0)  # NED -> ENU
    assert vehicles.accepted() == (1, 1)
    vehicles.inject(setpoint(mav, UAV, 60, (9.0, 9.0, 9.0)))
    vehicles.inject(setpoint(mav, UAV, 80, (9.0, 9.0, 9.0)))
    assert vehicles.refused() == {"out of order": 2}
    vehicles.inject(setpoint(mav, UAV, 100, (0.0, 0.5, 0.0)))
    assert vehicles.setpoint() == (0.5, 0.0, -0.0)
    assert vehicles.accepted() == (2, 1)


def test_external_vehicles_obey_the_joint_id_or_their_own_controller():
    exp = scenario(1)
    world, vehicles = build_world(exp, None, ticks_per_call=1, write_tlog=False)
    assert world.ci.shape[0] == 0  # no controller in the process
    uav, ugv = (v.index for v in vehicles)
    assert set(np.flatnonzero(world.allowed[uav])) == {exp.link.joint_controller_id, exp.link.uav_controller_id}
    assert set(np.flatnonzero(world.allowed[ugv])) == {exp.link.joint_controller_id, exp.link.ugv_controller_id}
    assert EXTERNAL == "external"


SCENARIO1 = (EXPERIMENTS / "scenario1.toml").read_text()


@pytest.mark.parametrize(("pattern", "replacement", "expected"), [
    (r"^lost_link_timeout_s = .*$", "lost_link_timeout_s = 0", "[link] lost_link_timeout_s: must be > 0"),
    (r"^lost_link_brake_1_s = .*$", "", "[link] lost_link_brake_1_s: missing key"),
])
def test_the_lost_link_keys_are_validated(pattern, replacement, expected):
    text, n = re.subn(pattern, replacement, SCENARIO1, count=1, flags=re.MULTILINE)
    assert n == 1
    with pytest.raises(ExperimentError, match=re.escape(expected)):
        parse_experiment(text, "x.toml")
    assert "lost_link_timeout_s" in (EXPERIMENTS / "scenario2.toml").read_text()


def test_signatures_are_checked_first_and_a_replay_is_refused():
    """With signing on, the signature is the first check (an unsigned packet from an unknown source is
    'unsigned'); a wrong key is a bad signature; the same signed packet again is a replay."""
    vehicles = ExternalVehicles(signing=True)
    good = setpoint(encoder(UAV_CTRL, KEY), UAV, 100, (1.0, 0.0, 0.0))
    vehicles.inject(good)
    assert vehicles.accepted() == (1, 0)
    vehicles.inject(good)  # replayed: refused for its signature before its time order is looked at
    vehicles.inject(setpoint(encoder(UAV_CTRL, hashlib.sha256(b"other").digest()), UAV, 100, (2.0, 0.0, 0.0)))
    vehicles.inject(setpoint(encoder(UGV_CTRL), UAV, 100, (3.0, 0.0, 0.0)))  # unsigned AND unknown source
    assert vehicles.refused() == {"replayed signature": 1, "bad signature": 1, "unsigned": 1}
    assert vehicles.setpoint() == (0.0, 1.0, -0.0)  # still the good one (NED north 1 -> ENU y 1)


def test_a_setpoint_for_one_vehicle_never_moves_another():
    vehicles = ExternalVehicles()
    vehicles.inject(setpoint(encoder(UGV_CTRL), UGV, 100, (0.2, 0.1, 0.0)))
    assert vehicles.accepted(1) == (1, 0) and vehicles.accepted(0) == (0, 0)
    assert vehicles.setpoint(1) == pytest.approx((0.1, 0.2, 0.0), abs=1e-7)  # float32 off the wire, ENU
    assert vehicles.setpoint(0) == (0.0, 0.0, 0.0)

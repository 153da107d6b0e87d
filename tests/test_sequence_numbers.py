"""MAVLink sequence numbers: every sender (system, component) numbers its packets 0, 1, 2, ... mod 256,
on both engines, so a ground station reading the tlog (or the live link) counts no lost packets."""

from __future__ import annotations

from collections import defaultdict
from itertools import pairwise
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from conftest import scenario, shortened
from rvzcli.engine.compiled import MemoryTlog
from rvzcli.engine.loop import ControllerChoice, Engine, simulate
from rvzcli.link import endpoints
from rvzcli.reporting.logread import TlogReader


def _sequences(tlog: bytes, tmp_path: Path) -> dict[tuple[int, int], list[int]]:
    path = tmp_path / "run.tlog"
    path.write_bytes(tlog)
    reader = TlogReader(path)
    out: dict[tuple[int, int], list[int]] = defaultdict(list)
    for msg in reader.messages():
        out[(msg.get_srcSystem(), msg.get_srcComponent())].append(msg.get_seq())
    assert reader.account.finished and not reader.account.skipped and reader.account.truncated_bytes == 0
    return out


def test_pack_numbers_packets_as_mavlink_send_does():
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    sent = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    sink = bytearray()
    sent.file = type("Sink", (), {"write": lambda _self, data: sink.extend(data)})()
    packets = []
    for i in range(300):
        packets.append(endpoints.pack(mav, mav.attitude_encode(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)))
        sent.send(sent.attitude_encode(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    assert b"".join(packets) == bytes(sink)
    assert [p[4] for p in packets] == [i % 256 for i in range(300)]


# the plain loop over 12 s (several wraps of every counter); the compiled engine over the whole run,
# descent STATUSTEXT included (tests/test_compiled.py shows both engines write the same bytes)
@pytest.mark.parametrize(("engine", "duration_s"), [(Engine.PLAIN, 12.0), (Engine.COMPILED, None)])
@pytest.mark.parametrize("choice", list(ControllerChoice))
def test_each_senders_sequence_numbers_increase_by_one_mod_256(tmp_path, engine, duration_s, choice):
    exp = scenario(2)
    tlog = MemoryTlog()
    simulate(exp if duration_s is None else shortened(exp, duration_s), choice, tlog, engine=engine)
    sequences = _sequences(tlog.getvalue(), tmp_path)
    if duration_s is None:
        assert tlog.getvalue().count(endpoints.DESCENT_STARTED_TEXT.encode()) == 1
    vehicles = {(exp.uav.system_id, endpoints.VEHICLE_COMPONENT), (exp.ugv.system_id, endpoints.VEHICLE_COMPONENT)}
    assert vehicles <= set(sequences)
    assert len(sequences) == len(vehicles) + (1 if choice is ControllerChoice.JOINT else 2)
    for sender, seqs in sequences.items():
        assert len(seqs) > 600, sender  # at least two wraps
        assert seqs[0] == 0, sender
        assert all((b - a) % 256 == 1 for a, b in pairwise(seqs)), sender

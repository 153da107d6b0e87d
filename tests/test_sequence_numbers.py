"""MAVLink sequence numbers: every sender (system, component) numbers its packets 0, 1, 2, ... mod 256,
so a ground station reading the tlog (or the live link) counts no lost packets."""

from __future__ import annotations

from collections import defaultdict
from itertools import pairwise
from pathlib import Path

import pytest

from conftest import scenario
from rvzcli.engine.loop import ControllerChoice, simulate
from rvzcli.engine.world import CONTROLLER_COMPONENT, DESCENT_STARTED_TEXT, VEHICLE_COMPONENT
from rvzcli.link.tlog import TlogWriter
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


@pytest.mark.parametrize("choice", list(ControllerChoice))
def test_each_senders_sequence_numbers_increase_by_one_mod_256(tmp_path, choice):
    exp = scenario(2)
    with TlogWriter(tmp_path / "whole.tlog") as tlog:
        simulate(exp, choice, tlog)
    data = (tmp_path / "whole.tlog").read_bytes()
    sequences = _sequences(data, tmp_path)
    assert data.count(DESCENT_STARTED_TEXT.encode()) == 1
    vehicles = {(exp.uav.system_id, VEHICLE_COMPONENT), (exp.ugv.system_id, VEHICLE_COMPONENT)}
    assert vehicles <= set(sequences)
    controllers = set(sequences) - vehicles
    assert len(controllers) == (1 if choice is ControllerChoice.JOINT else 2)
    assert {component for _, component in controllers} == {CONTROLLER_COMPONENT}
    for sender, seqs in sequences.items():
        assert len(seqs) > 600, sender  # at least two wraps
        assert seqs[0] == 0, sender
        assert all((b - a) % 256 == 1 for a, b in pairwise(seqs)), sender

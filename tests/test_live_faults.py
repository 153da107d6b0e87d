"""Lock-step through a faulty link: experiments/external_consensus.py flies `rvz serve`'s vehicles with the
fault-injecting proxy (tests/fault_proxy.py) between them, on 127.0.0.1; every wait is bounded.

The scenario is tests/test_serve.py's 5x faster scenario 1 at a 10 Hz link (290 ticks, landing near
t = 29 s), so that a run through the proxy takes about a second of wall clock when nothing is lost.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from fault_proxy import FaultProxy, Faults
from pymavlink.dialects.v20 import common as mavlink2
from typer.testing import CliRunner
from udp_peers import LOOPBACK, UAV, UAV_CTRL, UGV, UGV_CTRL, Peer, ScriptedController, encoder, setpoint, start_run

from conftest import EXPERIMENTS, ROOT
from rvzcli.cli import app
from rvzcli.config.experiment import load_experiment
from rvzcli.engine.layout import Globals
from rvzcli.live.ownership import Owners, source_of
from rvzcli.live.transport import LiveOptions, Pacing
from rvzcli.live.udp import Direction, LinkAddress, UdpPort
from rvzcli.studies.runs import read_metrics

EXAMPLE = ROOT / "experiments" / "external_consensus.py"
OPTIONS = LiveOptions(Pacing.LOCKSTEP, answer_timeout_s=3.0, connect_timeout_s=20.0)
FAST = (("duration_s = 400.0", "duration_s = 60.0"), ("rate_hz = 50.0", "rate_hz = 10.0"),
        ("k1 = 0.03 ", "k1 = 0.15 "), ("k2 = 0.034 ", "k2 = 0.17 "), ("k3 = 0.04 ", "k3 = 1.0 "),
        ("k4 = 0.2 ", "k4 = 1.0 "), ("kp = 0.02 ", "kp = 0.5 "), ("kd = 0.48 ", "kd = 2.4 "))


def write_scenario(directory: Path) -> Path:
    text = (EXPERIMENTS / "scenario1.toml").read_text()
    for old, new in FAST:
        assert old in text
        text = text.replace(old, new)
    path = directory / "fast10.toml"
    path.write_text(text)
    return path


def read_rows(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "timeseries.csv").open() as f:
        return list(csv.DictReader(f))


def plant_metrics(metrics: dict[str, str]) -> dict[str, str]:
    """metrics.csv's rows about the plants (termination, times, efforts, distances, clearances), before the
    link's counters."""
    names = list(metrics)
    return {k: metrics[k] for k in names[:names.index("packets")]}


@dataclass
class Flight:
    rows: list[dict[str, str]]
    metrics: dict[str, str]
    proxy: FaultProxy
    controller_exit: int
    warnings: list[str]


def example(scenario: Path, address: tuple[str, int]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, str(EXAMPLE), str(scenario), "--link", "udpout:{}:{}".format(*address),
                             "--timeout", "10", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


NO_FAULTS = Faults()


def fly(scenario: Path, run_dir: Path, to_server: Faults = NO_FAULTS, to_client: Faults = NO_FAULTS,
        options: LiveOptions = OPTIONS, kill_after_s: float | None = None, competitor: bool = False,
        outage_at_s: float | None = None, outage_s: float = 3.0) -> Flight:
    """One lock-step run of the example controller through the proxy. `kill_after_s`: SIGKILL the
    controller once the run has simulated that long (simulated time: a quiet machine runs the whole
    lock-step flight in a fraction of a wall-clock second); `competitor`: once the example commands both
    vehicles, a second controller with the same system ids sends its own setpoints (full acceleration
    east, full speed north) straight to serve, answering every tick."""
    run = start_run(load_experiment(scenario), run_dir, options)
    with FaultProxy(run.address, to_server, to_client, seed=7, lifetime_s=60.0) as proxy:
        controller = example(scenario, proxy.address)
        try:
            deadline = time.monotonic() + 30.0
            while (kill_after_s is not None or competitor or outage_at_s is not None) \
                    and time.monotonic() < deadline:
                engine = getattr(run.transport, "run", None)
                simulated_s = engine.world.g[Globals.end_s] if engine is not None else -1.0
                if outage_at_s is not None and simulated_s >= outage_at_s and proxy.started is not None:
                    now = time.monotonic() - proxy.started
                    for direction in proxy.directions.values():
                        direction.faults = dataclasses.replace(direction.faults, outage=(now, now + outage_s))
                    break
                if competitor and len(run.transport.owners.owner) == 2:
                    ScriptedController(run.address, wrong_answers, timeout_s=30.0).start()
                    break
                if kill_after_s is not None and simulated_s >= kill_after_s:
                    break
                time.sleep(0.002)
            if kill_after_s is not None:
                controller.kill()
            run.join(60.0)
        finally:
            try:
                controller.wait(15)
            except subprocess.TimeoutExpired:
                controller.kill()
                controller.wait()
    return Flight(read_rows(run_dir), read_metrics(run_dir), proxy, controller.returncode, run.transport.warnings)


def wrong_answers(ms: int, _latest) -> list[bytes]:
    return [setpoint(encoder(UAV_CTRL), UAV, ms, (0.0, 3.0, 0.0)),
            setpoint(encoder(UGV_CTRL), UGV, ms, (1.0, 0.0, 0.0))]


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Path:
    return write_scenario(tmp_path_factory.mktemp("faults"))


@pytest.fixture(scope="module")
def fault_free(scenario, tmp_path_factory) -> Flight:
    flight = fly(scenario, tmp_path_factory.mktemp("free") / "run")
    assert flight.metrics["termination"] == "landed"  # the comparisons are about a landing
    assert flight.controller_exit == 0
    assert flight.metrics["lockstep_unanswered_ticks"] == "0"
    return flight


def test_one_percent_loss_changes_nothing_and_costs_less_than_the_run_again(scenario, fault_free, tmp_path):
    loss = Faults(loss=0.01)
    flight = fly(scenario, tmp_path / "run", loss, loss)
    assert min(flight.proxy.counts(d)["lost"] for d in ("to_server", "to_client")) > 0  # the proxy hurt the link
    assert_same_flight(flight, fault_free)
    # A lost packet costs about one --retry-interval (here some 25 losses, 10 ms each), not --answer-timeout
    # (3 s): within 2x of the fault-free run's wall time. The fault-free run is about half a second, so
    # one scheduling stall of this shared machine can break the ratio: if so, both are measured once more,
    # one right after the other.
    ratio = wall_s(flight) / wall_s(fault_free)
    if ratio >= 2.0:
        again = fly(scenario, tmp_path / "free-again")
        ratio = wall_s(fly(scenario, tmp_path / "again", loss, loss)) / wall_s(again)
    assert ratio < 2.0


def wall_s(flight: Flight) -> float:
    return float(flight.metrics["link_wall_time_s"])


EVERYTHING = Faults(loss=0.10, burst_start=0.01, burst_length=6, duplicate=0.10, reorder=0.10, hold_s=0.02,
                    corrupt=0.05)


def test_every_fault_at_once_and_a_competing_controller_change_nothing(scenario, fault_free, tmp_path):
    """10 % loss, bursts of losses, 10 % duplication, 10 % reordering and 5 % corruption in both directions
    at once, and a second controller with the same system ids from another address (scripts/live_faults.py
    runs each fault on its own: the README's table)."""
    quick = dataclasses.replace(OPTIONS, retry_interval_s=0.005)  # about half the ticks need a resend
    flight = fly(scenario, tmp_path / "run", EVERYTHING, EVERYTHING, quick, competitor=True)
    for kind in ("lost", "burst", "duplicated", "reordered", "corrupted"):
        assert min(flight.proxy.counts(d)[kind] for d in ("to_server", "to_client")) > 0, kind
    assert_same_flight(flight, fault_free)
    assert int(flight.metrics["link_malformed"]) > 0
    assert int(flight.metrics["link_repeated_setpoints"]) > 0  # resent ticks answered again, duplicates
    for name in ("uav", "ugv"):
        assert int(flight.metrics[f"setpoints_refused_{name}_competing_source"]) > 0
    for system in (UAV, UGV):
        assert sum(f"for system {system} from" in w and "competing source" in w for w in flight.warnings) == 1


def assert_same_flight(flight: Flight, fault_free: Flight) -> None:
    assert flight.rows == fault_free.rows  # every tick: time, positions, headings, commands
    assert plant_metrics(flight.metrics) == plant_metrics(fault_free.metrics)  # landing, efforts, clearances
    assert flight.metrics["setpoints_accepted"] == fault_free.metrics["setpoints_accepted"]
    assert flight.metrics["lockstep_unanswered_ticks"] == "0"
    assert flight.metrics["lost_link_holds_uav"] == flight.metrics["lost_link_holds_ugv"] == "0"
    assert int(flight.metrics["lockstep_resends"]) > 0
    assert flight.controller_exit == 0  # told the run ended


def test_an_outage_holds_the_vehicles_and_the_run_resumes_when_the_controller_is_back(scenario, fault_free,
                                                                                       tmp_path):
    options = dataclasses.replace(OPTIONS, answer_timeout_s=0.5)
    flight = fly(scenario, tmp_path / "run", options=options, outage_at_s=3.0)  # 3 s of wall clock from t = 3 s
    m, ref = flight.metrics, fault_free.metrics
    assert m["termination"] == "landed"
    # lost in the outage and found again; on a loaded machine one more answer can miss its timeout
    assert 1 <= int(m["lockstep_unanswered_ticks"]) <= 2
    for name in ("uav", "ugv"):
        assert m[f"lost_link_holds_{name}"] == "1"
    held = float(m["lost_link_held_s_ugv"])
    # simulated time ran paced to real time while the controller was lost: the outage less the answer
    # timeout and the vehicles' own 1 s before holding, plus the tick and the wake-ups the controller
    # needs to answer again on a loaded machine
    assert 3.0 - 0.5 - 1.0 - 0.5 < held < 3.0 - 0.5 - 1.0 + 0.75
    # The UGV stopped and the UAV braked to a hover, so the run resumed about where it stood: it lands about
    # `held` later. Not exactly: the UAV still drifts while braking, and both flew their last setpoint for
    # lost_link_timeout_s before holding.
    delay = float(m["landing_time_s"]) - float(ref["landing_time_s"])
    assert delay == pytest.approx(held, abs=1.0)
    assert flight.controller_exit == 0


def test_a_killed_controller_ends_the_run_as_controller_lost_never_unpaced(scenario, tmp_path):
    options = dataclasses.replace(OPTIONS, answer_timeout_s=0.5, lost_limit_s=2.0, speed=8.0)
    flight = fly(scenario, tmp_path / "run", options=options, kill_after_s=3.0)
    m = flight.metrics
    assert m["termination"] == "controller_lost"
    rows = flight.rows
    answered = int(m["setpoints_accepted"]) // 2  # both vehicles obeyed each answered tick
    last_answer_s = float(rows[answered - 1]["time_s"])
    assert float(m["end_time_s"]) == pytest.approx(last_answer_s + options.lost_limit_s, abs=1e-9)
    assert int(m["lockstep_lost_ticks"]) == len(rows) - answered
    # paced: the answer timeout, then the lost limit's simulated seconds at 8x real time
    assert float(m["link_wall_time_s"]) >= options.answer_timeout_s + options.lost_limit_s / options.speed
    assert m["lost_link_holds_uav"] == m["lost_link_holds_ugv"] == "1"
    assert any("controller lost" in w for w in flight.warnings)


def test_with_signing_the_link_id_tells_two_controllers_behind_one_address_apart():
    def signed(link_id: int) -> bytes:
        mav = mavlink2.MAVLink(None, srcSystem=101, srcComponent=191)
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = bytes(32), True, link_id
        mav.signing.timestamp = 1
        return mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav)

    peer = (LOOPBACK, 5000)
    first, second = source_of(signed(1), peer), source_of(signed(2), peer)
    assert first == (LOOPBACK, 5000, 1) and second == (LOOPBACK, 5000, 2)
    owners = Owners()
    owners.obeyed(UAV, first)
    assert not owners.competing(UAV, first)
    assert owners.competing(UAV, second)
    assert owners.refused[UAV] == 1
    assert owners.release(peer) == [UAV]  # silent for the peer timeout: the vehicle is free again
    assert not owners.competing(UAV, second)


def test_silent_peers_are_dropped_and_come_back_when_they_send():
    with UdpPort(LinkAddress(Direction.IN, LOOPBACK, 0)) as port:
        talker, quiet = Peer(port.local), Peer(port.local)
        try:
            talker.send(b"a"), quiet.send(b"b")
            deadline = time.monotonic() + 5
            while len(port.peers) < 2 and time.monotonic() < deadline:
                port.receive(0.05)
            assert port.drop_silent(1.0) == []
            time.sleep(0.15)
            talker.send(b"c")
            port.receive(0.5)
            assert port.drop_silent(0.1) == [quiet.sock.getsockname()]
            assert port.peers == [talker.sock.getsockname()] and port.gone == [quiet.sock.getsockname()]
            quiet.send(b"d")
            port.receive(0.5)
            assert set(port.peers) == {talker.sock.getsockname(), quiet.sock.getsockname()} and port.gone == []
        finally:
            talker.close()
            quiet.close()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_sigterm_and_sighup_end_a_served_run_as_sigint_does(sig, scenario, tmp_path):
    """`rvz serve` in this process (the main thread, where signals are handled), flown by a stand-in
    controller in a thread that, once it has answered t = 0.5 s, sends this process the signal and stops
    answering (so the signal arrives while the run waits in lock-step, never after it)."""
    port, out = free_port(), tmp_path / "run"
    watcher = Watcher((LOOPBACK, port), until_s=0.5, then=lambda: os.kill(os.getpid(), sig))
    thread = watcher.start()
    result = CliRunner().invoke(app, ["serve", str(scenario), "--link", f"udpin:{LOOPBACK}:{port}", "--out",
                                      str(out), "--connect-timeout", "20", "-q"])
    thread.join(10)
    text = " ".join(result.output.split())
    assert result.exit_code == 128 + sig.value, text
    assert f"interrupted by {sig.name}; what was written is marked INCOMPLETE" in text
    assert (out / "INCOMPLETE").read_text() == f"incomplete: interrupted by {sig.name}\n"
    assert not (out / "metrics.csv").exists()
    assert watcher.powered_off == {UAV, UGV}  # the peer was told, and stopped
    assert any(f"interrupted by {sig.name}" in t for t in watcher.texts)
    span_s, whole = tlog_records(out / "run.tlog")
    assert whole  # every record a whole packet that checks
    assert span_s >= watcher.last_ms / 1000.0  # written up to the last tick the peer saw (not yet 5 s: a flush)


class Watcher:
    """A stand-in controller that answers each tick (hover, stand still) until it has answered `until_s`,
    then calls `then` and answers no more; it notes what the vehicles say until both report
    MAV_STATE_POWEROFF (or 60 s)."""

    def __init__(self, server: tuple[str, int], until_s: float, then: Callable[[], None]) -> None:
        self.server, self.until_ms, self.then = server, round(until_s * 1000), then
        self.uav, self.ugv = encoder(UAV_CTRL), encoder(UGV_CTRL)
        self.latest: dict[int, int] = {}
        self.last_ms, self.seen = -1, 0
        self.powered_off: set[int] = set()
        self.texts: list[str] = []

    def start(self) -> threading.Thread:
        thread = threading.Thread(target=self.run, daemon=True)
        thread.start()
        return thread

    def run(self) -> None:
        peer = Peer(self.server)
        try:
            deadline = time.monotonic() + 60
            hello = encoder(UGV_CTRL)
            for m in itertools.chain(peer.greet(hello.heartbeat_encode(18, 8, 0, 0, 4).pack(hello), deadline),
                                     peer.messages(deadline)):
                self._note(m, peer)
                if self.powered_off == {UAV, UGV}:
                    return
        finally:
            peer.close()

    def _note(self, m: mavlink2.MAVLink_message, peer: Peer) -> None:
        self.seen += 1
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.system_status == mavlink2.MAV_STATE_POWEROFF:
            self.powered_off.add(m.get_srcSystem())
        elif kind == "STATUSTEXT":
            self.texts.append(m.text)
        elif kind == "LOCAL_POSITION_NED":
            self.latest[m.get_srcSystem()] = m.time_boot_ms
            answering = self.last_ms < self.until_ms
            if answering and self.latest.get(UAV) == self.latest.get(UGV) and m.time_boot_ms > self.last_ms:
                self.last_ms = m.time_boot_ms
                peer.send(setpoint(self.uav, UAV, m.time_boot_ms, (0.0, 0.0, 0.0)))
                peer.send(setpoint(self.ugv, UGV, m.time_boot_ms, (0.0, 0.0, 0.0)))
                if self.last_ms >= self.until_ms:
                    self.then()


def tlog_records(path: Path) -> tuple[float, bool]:
    """(simulated time from the first to the last record, whether every record is a whole packet with a
    good CRC)."""
    parser = mavlink2.MAVLink(None)
    data, i, stamps, whole = path.read_bytes(), 0, [], True
    while i < len(data):
        if i + 8 + 3 > len(data):
            return float("nan"), False
        length = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        packet = data[i + 8:i + 8 + length]
        try:
            whole = whole and len(packet) == length and parser.decode(bytearray(packet)) is not None
        except mavlink2.MAVError:
            whole = False
        stamps.append(int.from_bytes(data[i:i + 8], "big"))
        i += 8 + length
    return (stamps[-1] - stamps[0]) / 1e6, whole



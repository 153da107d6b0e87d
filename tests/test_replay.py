"""`rvz replay`: a tlog's packets, in order and paced by their timestamps, to a loopback peer."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rvzcli.cli import app
from rvzcli.reporting.replay import parse_target, replay

runner = CliRunner()
TIMEOUT_S = 20.0


def records(path: Path) -> list[tuple[float, bytes]]:
    """(timestamp [s], packet) of each record of a clean MAVLink 2 tlog, from the format alone."""
    data = path.read_bytes()
    out, offset = [], 0
    while offset < len(data):
        length = 12 + data[offset + 9]
        out.append((int.from_bytes(data[offset:offset + 8], "big") * 1e-6, data[offset + 8:offset + 8 + length]))
        offset += 8 + length
    return out


class UdpPeer:
    """A MAVLink peer on 127.0.0.1: receives datagrams on a thread, noting when each arrived."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.received: list[tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            self.received.append((time.monotonic(), data))

    def wait_for(self, count: int) -> list[tuple[float, bytes]]:
        deadline = time.monotonic() + TIMEOUT_S
        while len(self.received) < count and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.05)  # anything beyond `count` would show up now
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()
        return self.received


@pytest.fixture(scope="module")
def short_tlog(written_run) -> Path:
    return written_run(1, "consensus", 2.0) / "run.tlog"


def test_replay_as_fast_as_possible_delivers_every_packet_in_order(short_tlog):
    expected = [packet for _, packet in records(short_tlog)]
    peer = UdpPeer()
    result = runner.invoke(app, ["replay", str(short_tlog), "--to", f"udpout:127.0.0.1:{peer.port}",
                                 "--speed", "0"], catch_exceptions=False)
    received = [data for _, data in peer.wait_for(len(expected))]
    assert result.exit_code == 0, result.output
    assert len(received) == len(expected) > 500
    assert received == expected  # the log's own bytes, one datagram per packet, in the log's order
    assert f"sent {len(expected)} packets (1.98 s of log)" in " ".join(result.output.split())


def test_replay_is_paced_by_the_log_timestamps(short_tlog):
    log = records(short_tlog)
    speed = 4.0
    peer = UdpPeer()
    started = time.monotonic()
    result = replay(short_tlog, parse_target(f"udpout:127.0.0.1:{peer.port}"), speed)
    arrivals = peer.wait_for(len(log))
    assert [data for _, data in arrivals] == [packet for _, packet in log]
    span = log[-1][0] - log[0][0]
    assert result.log_span_s == pytest.approx(span, abs=1e-6)
    assert result.wall_s >= span / speed
    # no packet leaves before its time: (t_i - t_0) / speed after the start
    for (arrived, _), (stamp, _) in zip(arrivals, log, strict=True):
        assert arrived - started >= (stamp - log[0][0]) / speed - 1e-3


def test_ctrl_c_stops_the_replay_cleanly(short_tlog, monkeypatch):
    peer = UdpPeer()
    calls = {"n": 0}
    real_sleep = time.sleep

    def interrupting_sleep(seconds: float) -> None:
        calls["n"] += 1
        if calls["n"] == 10:
            raise KeyboardInterrupt
        real_sleep(min(seconds, 0.001))

    monkeypatch.setattr("rvzcli.reporting.replay.time.sleep", interrupting_sleep)
    result = runner.invoke(app, ["replay", str(short_tlog), "--to", f"udpout:127.0.0.1:{peer.port}"],
                           catch_exceptions=False)
    monkeypatch.undo()
    assert result.exit_code == 130
    assert "Traceback" not in result.output and "interrupted: replay stopped" in result.output
    # nine pauses completed, each after one tick's packets: what was sent is a prefix of the log
    sent = int(result.output.split("sent ")[1].split()[0])
    received = peer.wait_for(sent)
    assert 0 < sent == len(received) < len(records(short_tlog))
    assert [d for _, d in received] == [p for _, p in records(short_tlog)[:sent]]


def test_replay_over_tcp_streams_the_packets(short_tlog):
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    chunks: list[bytes] = []

    def accept() -> None:
        conn, _ = server.accept()
        with conn:
            while data := conn.recv(65536):
                chunks.append(data)

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    result = replay(short_tlog, parse_target(f"tcp:127.0.0.1:{port}"), 0.0)
    thread.join(timeout=TIMEOUT_S)
    server.close()
    assert b"".join(chunks) == b"".join(p for _, p in records(short_tlog))
    assert result.packets_sent == len(records(short_tlog))


def test_replay_sends_the_whole_records_of_a_truncated_log(tmp_path, short_tlog):
    log = records(short_tlog)
    cut = short_tlog.read_bytes()[:-7]
    path = tmp_path / "cut.tlog"
    path.write_bytes(cut)
    peer = UdpPeer()
    result = runner.invoke(app, ["replay", str(path), "--to", f"udpout:127.0.0.1:{peer.port}", "--speed", "0"],
                           catch_exceptions=False)
    received = peer.wait_for(len(log) - 1)
    assert result.exit_code == 0
    assert [d for _, d in received] == [p for _, p in log[:-1]]
    assert "unfinished record" in " ".join(result.output.split())


@pytest.mark.parametrize(("args", "message"), [
    (["--to", "udp:127.0.0.1:14550"], "expected udpout:HOST:PORT or tcp:HOST:PORT"),
    (["--to", "udpout:127.0.0.1"], "expected udpout:HOST:PORT"),
    (["--to", "udpout:127.0.0.1:99999"], "the port must be a number from 1 to 65535"),
    (["--speed", "-1"], "--speed -1: must be a finite number >= 0"),
    (["--speed", "nan"], "must be a finite number >= 0"),
])
def test_bad_target_or_speed_is_one_line(short_tlog, args, message):
    result = runner.invoke(app, ["replay", str(short_tlog), *args], catch_exceptions=False)
    assert result.exit_code == 2
    assert "Traceback" not in result.output
    assert message in " ".join(result.output.split())


def test_replay_of_a_file_that_is_not_a_tlog_is_one_line(tmp_path):
    path = tmp_path / "empty.tlog"
    path.write_bytes(b"")
    result = runner.invoke(app, ["replay", str(path), "--speed", "0"], catch_exceptions=False)
    assert result.exit_code == 2 and "the file is empty" in result.output

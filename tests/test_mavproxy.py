"""A fleet run streamed live (`rvz simulate --link`) to a real MAVProxy (in the test extra): MAVProxy
detects every vehicle, and passes every vehicle's position on to what it forwards to (--out).
Loopback only; MAVProxy runs non-interactive and is stopped by the test; every wait is bounded."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from typer.testing import CliRunner

from conftest import EXPERIMENTS
from rvzcli.cli import app
from rvzcli.config.experiment import load_experiment

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Lines:
    """A process's output lines, read as they come (a thread)."""

    def __init__(self, stream) -> None:  # type: ignore[no-untyped-def]
        self.lines: list[str] = []
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:  # type: ignore[no-untyped-def]
        for line in stream:
            self.lines.append(line.rstrip())

    def wait_for(self, done, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout_s
        while not done(self.lines) and time.monotonic() < deadline:
            time.sleep(0.05)
        return bool(done(self.lines))


def detected(lines: list[str]) -> set[tuple[int, int]]:
    """(system, component) of MAVProxy's 'Detected vehicle S:C on link 0' lines."""
    found = set()
    for line in lines:
        if line.startswith("Detected vehicle "):
            system, component = line.split()[2].split(":")
            found.add((int(system), int(component)))
    return found


def test_mavproxy_sees_every_vehicle_of_a_fleet_run_streamed_over_the_link(tmp_path: Path):
    from pymavlink import mavutil

    assert MAVPROXY.is_file(), "MAVProxy is in the test extra: .venv/bin/pip install -e '.[test]'"
    source = EXPERIMENTS / "fleet-2-uavs-1-ugv.toml"
    short = tmp_path / "fleet.toml"
    short.write_text(source.read_text().replace("duration_s = 400.0", "duration_s = 2.5"))
    assert load_experiment(short).sim.duration_s == 2.5
    vehicles = {(v.system_id, 1) for v in (*load_experiment(short).uavs, *load_experiment(short).ugvs)}
    assert vehicles == {(1, 1), (2, 1), (3, 1)}
    forwarded = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="common")  # what MAVProxy passes on
    port = free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}",
         f"--out=udpout:127.0.0.1:{forwarded.port.getsockname()[1]}", "--non-interactive",
         f"--state-basedir={tmp_path}"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        out = Lines(proc.stdout)
        assert out.wait_for(lambda lines: any("Waiting for heartbeat" in x for x in lines), 60.0), out.lines
        result = CliRunner().invoke(app, ["simulate", str(short), "--link", f"udpout:127.0.0.1:{port}",
                                          "--speed", "2", "-q", "--out", str(tmp_path / "run")])
        assert result.exit_code == 0, result.output
        assert out.wait_for(lambda lines: vehicles <= detected(lines), 30.0), out.lines
        positions: set[int] = set()
        deadline = time.monotonic() + 10.0
        while positions != {1, 2, 3} and time.monotonic() < deadline:
            m = forwarded.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if m is not None:
                positions.add(m.get_srcSystem())
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        forwarded.close()
    assert vehicles <= detected(out.lines)  # each vehicle its own MAVLink system (autopilot component 1)
    assert positions == {1, 2, 3}  # and every vehicle's position came through MAVProxy
    assert any("rvz: fleet-2-uavs-1-ugv started" in line for line in out.lines)

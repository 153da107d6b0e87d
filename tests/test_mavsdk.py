"""experiments/mavsdk_consensus.py: the consensus law through MAVSDK's Action, Offboard and Telemetry
plugins (the `mavsdk` wheel's own library) flying `rvz serve --autopilot px4` in real time, one
endpoint per vehicle, on 127.0.0.1, on scenario 1 time-scaled by 10 (bounded: 60 s)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from test_fly import faster_scenario  # noqa: F401  (the fixture)

from conftest import ROOT
from rvzcli.config.experiment import load_experiment
from rvzcli.engine.loop import simulate
from rvzcli.live.endpoints import VehiclePorts
from rvzcli.live.transport import LiveOptions, LiveTransport, Pacing
from rvzcli.live.udp import Direction, LinkAddress
from rvzcli.studies.runs import claim_directory, execute_run

pytest.importorskip("mavsdk")
EXAMPLE = ROOT / "experiments" / "mavsdk_consensus.py"
SPEED = 3.0


def test_mavsdk_flies_the_consensus_rendezvous_to_a_landing(tmp_path, faster_scenario):  # noqa: F811
    exp = load_experiment(faster_scenario).replace({"uav.autopilot": "px4", "ugv.autopilot": "px4"})
    any_port = LinkAddress(Direction.IN, "127.0.0.1", 0)
    ports = VehiclePorts([("uav", 1, any_port), ("ugv", 2, any_port)])
    transport = LiveTransport(exp, ports, LiveOptions(Pacing.REALTIME, speed=SPEED, connect_timeout_s=20.0),
                              external=True)  # type: ignore[arg-type]
    example = subprocess.Popen(
        [sys.executable, str(EXAMPLE), str(faster_scenario), "--uav", "udpout://{}:{}".format(*ports.local_of(1)),
         "--ugv", "udpout://{}:{}".format(*ports.local_of(2)), "--period-s", "0.005", "--max-s", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        transport.wait_for_peer()
        result = execute_run(exp, "external", claim_directory(tmp_path / "run", force=False), transport=transport)
        out, err = example.communicate(timeout=60)
    finally:
        example.kill()
        ports.close()
    assert example.returncode == 0, err[-2000:]
    assert "landed after" in out
    m = result.metrics
    assert m.termination.value.startswith("landed")
    reference = simulate(load_experiment(faster_scenario), "consensus").metrics.landing_time_s
    # MAVSDK arms, streams and switches modes in real time, and controls at its own pace: later, not wildly
    print(f"MAVSDK landing {m.landing_time_s:.2f} s, in-process {reference:.2f} s")
    assert reference < m.landing_time_s < 2.0 * reference
    rows = dict((r[0], r[1]) for r in transport.metric_rows())
    assert rows["commands_refused"] == 0
    assert all(v == 0 for k, v in rows.items() if k.startswith("setpoints_refused_"))

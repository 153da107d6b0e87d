#!/usr/bin/env python3
"""The live link under faults: `rvz serve` (lock-step) and experiments/external_consensus.py, each its own
process, with the fault-injecting proxy of tests/fault_proxy.py between them (127.0.0.1 only).

    .venv/bin/python scripts/live_faults.py [--cases NAME,...] [--cap 90] [--out DIR]

The scenario is tests/test_serve.py's: scenario 1 with time scaled by 5 (lands near t = 29 s). For each
fault case it prints the wall time of the run (from serve's summary), the termination and landing time,
and how far the run is from the fault-free one: the largest difference of any position column of
timeseries.csv at a common tick, and of the two total efforts. A case still running after `--cap`
seconds is stopped (SIGINT) and reported as such.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from fault_proxy import FaultProxy, Faults  # noqa: E402

EXAMPLE = ROOT / "experiments" / "external_consensus.py"
POSITIONS = ("uav_x_m", "uav_y_m", "uav_z_m", "ugv_x_m", "ugv_y_m", "ugv_heading_rad")


def fast_scenario(directory: Path, rendezvous: str | None = None) -> Path:
    text = (ROOT / "experiments" / "scenario1.toml").read_text()
    for old, new in (("duration_s = 400.0", "duration_s = 60.0"), ("k1 = 0.03 ", "k1 = 0.15 "),
                     ("k2 = 0.034 ", "k2 = 0.17 "), ("k3 = 0.04 ", "k3 = 1.0 "), ("k4 = 0.2 ", "k4 = 1.0 "),
                     ("kp = 0.02 ", "kp = 0.5 "), ("kd = 0.48 ", "kd = 2.4 ")):
        text = text.replace(old, new)
    name = "fast.toml"
    if rendezvous is not None:
        text = text.replace("point_m = [5.0, 2.0, 0.0]", f"point_m = {rendezvous}")
        name = "wrong.toml"
    path = directory / name
    path.write_text(text)
    return path


@dataclass
class Case:
    name: str
    to_server: Faults = field(default_factory=Faults)
    to_client: Faults = field(default_factory=Faults)
    kill_controller_s: float | None = None  # wall clock after the start
    competitor_s: float | None = None  # a second controller (wrong p_r) started then, straight to serve
    signal_s: float | None = None  # SIGTERM to serve then
    serve_args: tuple[str, ...] = ()


CASES = [
    Case("fault-free"),
    Case("1% loss each way", Faults(loss=0.01), Faults(loss=0.01)),
    Case("1% telemetry loss", to_client=Faults(loss=0.01)),
    Case("1% setpoint loss", Faults(loss=0.01)),
    Case("10% loss each way", Faults(loss=0.10), Faults(loss=0.10)),
    Case("bursts (2% start, mean 8) each way", Faults(burst_start=0.02, burst_length=8),
         Faults(burst_start=0.02, burst_length=8)),
    Case("10% duplication each way", Faults(duplicate=0.10), Faults(duplicate=0.10)),
    Case("10% reordering each way", Faults(reorder=0.10), Faults(reorder=0.10)),
    Case("5% corruption each way", Faults(corrupt=0.05), Faults(corrupt=0.05)),
    Case("jitter 0-5 ms each way", Faults(jitter_s=0.005), Faults(jitter_s=0.005)),
    Case("3 s outage both ways at 0.5 s", Faults(outage=(0.5, 3.5)), Faults(outage=(0.5, 3.5))),
    Case("controller killed at 0.5 s", kill_controller_s=0.5),
    Case("competing controller at 0.3 s", competitor_s=0.3),
    Case("SIGTERM to serve at 0.5 s", signal_s=0.5),
]


@dataclass
class Outcome:
    wall_s: float
    termination: str
    landing_s: float
    end_s: float
    rows: list[dict[str, str]]
    metrics: dict[str, str]
    note: str = ""


def read_csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def run_case(case: Case, scenario: Path, work: Path, cap_s: float, answer_timeout: float) -> Outcome:
    run_dir = work / re.sub(r"[^A-Za-z0-9]+", "-", case.name)
    port = _free_port()
    serve = subprocess.Popen(
        [sys.executable, "-m", "rvzcli", "serve", str(scenario), "--link", f"udpin:127.0.0.1:{port}",
         "--out", str(run_dir), "--answer-timeout", str(answer_timeout), "--connect-timeout", "30", "--quiet",
         *case.serve_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env={**os.environ, "COLUMNS": "200"})
    _wait_for_port(serve)
    proxy = FaultProxy(("127.0.0.1", port), case.to_server, case.to_client, seed=1, lifetime_s=cap_s + 30).start()
    controller = subprocess.Popen(
        [sys.executable, str(EXAMPLE), str(scenario), "--link", "udpout:{}:{}".format(*proxy.address),
         "--timeout", "10", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = time.monotonic()
    competitor = None
    note = ""
    try:
        while serve.poll() is None and time.monotonic() - started < cap_s:
            if proxy.started is None:  # the timings count from the run's first packet
                time.sleep(0.002)
                continue
            elapsed = time.monotonic() - proxy.started
            if case.kill_controller_s is not None and elapsed >= case.kill_controller_s and controller.poll() is None:
                controller.kill()
            if case.competitor_s is not None and competitor is None and elapsed >= case.competitor_s:
                wrong = fast_scenario(work, "[-5.0, 2.0, 0.0]")
                competitor = subprocess.Popen(
                    [sys.executable, str(EXAMPLE), str(wrong), "--link", f"udpout:127.0.0.1:{port}", "--timeout", "10",
                     "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            if case.signal_s is not None and elapsed >= case.signal_s:
                serve.send_signal(signal.SIGTERM)
                case.signal_s = None
            time.sleep(0.01)
        if serve.poll() is None:
            serve.send_signal(signal.SIGINT)
            note = f"stopped after {cap_s:g} s"
        out, err = serve.communicate(timeout=30)
    finally:
        for p in (controller, competitor):
            if p is not None:
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        proxy.close()
    wall = time.monotonic() - started
    rate = re.search(r"simulated / wall-clock time\W+([0-9.]+|inf)", out)
    metrics = {r["metric"]: r["value"] for r in read_csv(run_dir / "metrics.csv")}
    rows = read_csv(run_dir / "timeseries.csv")
    end = float(metrics.get("end_time_s", "nan"))
    if not metrics:
        note = (note + "; " if note else "") + f"the tlog reaches t = {tlog_span_s(run_dir / 'run.tlog'):.2f} s"
    if rate and float(rate.group(1)) > 0:
        wall = end / float(rate.group(1))
    incomplete = run_dir / "INCOMPLETE"
    if incomplete.exists():
        note = (note + "; " if note else "") + incomplete.read_text().strip()
    controller_rc = controller.returncode
    note = (note + "; " if note else "") + f"controller exit {controller_rc}"
    if err.strip():
        warnings = [line for line in err.splitlines() if "warning" in line.lower()]
        if warnings:
            note += "; " + " | ".join(w.strip() for w in warnings[:2])
    return Outcome(wall, metrics.get("termination", "-"), float(metrics.get("landing_time_s", "nan") or "nan"),
                   end, rows, metrics, note)


def tlog_span_s(path: Path) -> float:
    """Simulated time from the first to the last whole record of a tlog (8-byte stamp [us], packet)."""
    if not path.exists():
        return math.nan
    data, i, stamps = path.read_bytes(), 0, []
    while i + 8 + 12 <= len(data):
        length = 8 + data[i + 9] + 12 + (13 if data[i + 10] & 1 else 0)
        if i + length > len(data):
            break
        stamps.append(int.from_bytes(data[i:i + 8], "big"))
        i += length
    return (stamps[-1] - stamps[0]) / 1e6 if stamps else math.nan


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for_port(serve: subprocess.Popen[str]) -> int:
    """Until serve prints 'waiting up to ... to send to udpin:127.0.0.1:PORT ...' on stderr (its socket is open)."""
    assert serve.stderr is not None
    deadline = time.monotonic() + 60
    text = ""
    while time.monotonic() < deadline:
        line = serve.stderr.readline()
        if not line:
            break
        text += line
        match = re.search(r"udpin:127\.0\.0\.1:(\d+)", line)
        if match and int(match.group(1)) != 0:
            return int(match.group(1))
    raise SystemExit(f"serve did not say its port: {text}")


def divergence(rows: list[dict[str, str]], reference: list[dict[str, str]]) -> tuple[float, int]:
    """The largest |difference| of a position column over the common ticks, and the first tick that differs."""
    worst, first = 0.0, -1
    for i, (a, b) in enumerate(zip(rows, reference, strict=False)):
        for c in POSITIONS:
            d = abs(float(a[c]) - float(b[c]))
            if d > 0 and first < 0:
                first = i
            worst = max(worst, d)
    return worst, first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", help="comma-separated case names (substrings) to run; default all")
    parser.add_argument("--cap", type=float, default=90.0, help="wall-clock seconds a case may take")
    parser.add_argument("--answer-timeout", type=float, default=2.0)
    parser.add_argument("--out", type=Path, help="keep the run directories here")
    args = parser.parse_args()
    work = args.out or Path(tempfile.mkdtemp(prefix="live-faults-"))
    work.mkdir(parents=True, exist_ok=True)
    scenario = fast_scenario(work)
    wanted = [c for c in CASES if c.name == "fault-free" or not args.cases
              or any(s.strip() in c.name for s in args.cases.split(","))]
    reference: Outcome | None = None
    print("| case | wall s | termination | landing s | end s | max position diff m (first tick) "
          "| effort diff UGV / UAV | notes |")
    print("|---|---|---|---|---|---|---|---|")
    for case in wanted:
        o = run_case(case, scenario, work, args.cap, args.answer_timeout)
        if reference is None:
            reference = o
        worst, first = divergence(o.rows, reference.rows)
        efforts = []
        for name in ("effort_ugv_total", "effort_uav_total"):
            a, b = o.metrics.get(name), reference.metrics.get(name)
            efforts.append(f"{abs(float(a) - float(b)):.3g}" if a and b else "-")
        landing = "-" if math.isnan(o.landing_s) else f"{o.landing_s:.2f}"
        where = f" ({first})" if first >= 0 else ""
        print(f"| {case.name} | {o.wall_s:.2f} | {o.termination.split(':')[0]} | {landing} | {o.end_s:.2f} "
              f"| {worst:.3g}{where} | {' / '.join(efforts)} | {o.note} |", flush=True)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""The consensus controllers of eq. (16)-(18) as a separate process, flying `rvz serve`'s vehicles
over UDP with pymavlink only (no rvz import): an example of a controller written outside rvz.

    rvz serve experiments/scenario1.toml --link udpin:127.0.0.1:14555        # terminal 1
    python experiments/external_consensus.py experiments/scenario1.toml      # terminal 2

It reads what the paper's controllers need from the same experiment file (tomllib): the gains
[consensus] k1..k4, the rendezvous point p_r (known to the UGV's controller only), the obstacles and
[avoidance] (virtual force, eq. 11-12), the altitude PD [descent] and the landing altitude, and the
system ids. Per tick it waits for LOCAL_POSITION_NED of both vehicles stamped with the same
time_boot_ms, computes both controllers from those float32 values exactly as rvz's in-process
controllers do (so a lock-step run reproduces the in-process run), and sends each vehicle a
SET_POSITION_TARGET_LOCAL_NED stamped with that time_boot_ms, which is how rvz recognises the answer
to a tick: the UGV a velocity (type_mask 3527), the UAV an acceleration (3135), in the NED frame.
When rvz sends a tick's telemetry again (lock-step: an answer or a telemetry packet was lost), the
controller answers that tick again with the same setpoints; telemetry older than the newest it has
(reordered on the way) is ignored.
It speaks as two MAVLink systems, [link] ugv_controller_id and uav_controller_id, and with
--signing-key-file signs every packet (MAVLink 2 signing). It stops when both vehicles report
MAV_STATE_POWEROFF (the run ended), or after --timeout seconds without telemetry.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import re
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # speak MAVLink 2 from the first packet (needed for signing)

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

VELOCITY_ONLY, ACCELERATION_ONLY = 3527, 3135  # SET_POSITION_TARGET_LOCAL_NED type_mask
AUTOPILOT_COMPONENT = mavlink2.MAV_COMP_ID_AUTOPILOT1
MY_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER


@dataclass(frozen=True)
class Settings:
    """What the two controllers know, from the experiment file. Paper frame: x east, y north, z up."""

    k1: float
    k2: float
    k3: float
    k4: float
    rendezvous_xy: tuple[float, float]
    obstacles: tuple[tuple[tuple[float, float, float], float], ...]  # (centre, radius)
    fcr: float
    safe_distance_m: float
    clearance_paper: bool  # eq. (11) as printed, d = |p - p_o| - r^2 (else |p - p_o| - r)
    descent_kp: float
    descent_kd: float
    trigger_distance_m: float
    landing_altitude_m: float
    uav_id: int
    ugv_id: int
    uav_controller_id: int
    ugv_controller_id: int


def load_settings(path: Path) -> Settings:
    data = tomllib.loads(path.read_text(encoding="utf-8"))

    def f(section: str, key: str) -> float:
        return float(data[section][key])

    return Settings(
        k1=f("consensus", "k1"), k2=f("consensus", "k2"), k3=f("consensus", "k3"), k4=f("consensus", "k4"),
        rendezvous_xy=(float(data["rendezvous"]["point_m"][0]), float(data["rendezvous"]["point_m"][1])),
        obstacles=tuple((tuple(float(c) for c in o["position_m"]), float(o["radius_m"]))  # type: ignore[misc]
                        for o in data.get("obstacles", [])),
        fcr=f("avoidance", "fcr"), safe_distance_m=f("avoidance", "safe_distance_m"),
        clearance_paper=data["avoidance"]["clearance"] == "paper",
        descent_kp=f("descent", "kp"), descent_kd=f("descent", "kd"),
        trigger_distance_m=f("descent", "trigger_distance_m"),
        landing_altitude_m=f("rendezvous", "landing_altitude_m"),
        uav_id=int(data["uav"]["system_id"]), ugv_id=int(data["ugv"]["system_id"]),
        uav_controller_id=int(data["link"]["uav_controller_id"]),
        ugv_controller_id=int(data["link"]["ugv_controller_id"]),
    )


# ------------------------------------------------------------------------------- the controllers

def virtual_force(p: tuple[float, float, float], s: Settings) -> tuple[float, float, float]:
    """u_oa of eq. (12), summed over the obstacles whose clearance d is in (0, q)."""
    fx = fy = fz = 0.0
    q = s.safe_distance_m
    for (ox, oy, oz), r in s.obstacles:
        dx, dy, dz = p[0] - ox, p[1] - oy, p[2] - oz
        d = math.sqrt(dx * dx + dy * dy + dz * dz) - (r * r if s.clearance_paper else r)
        if not 0.0 < d < q:
            continue
        gain = s.fcr / (d * d) * (1.0 / d - 1.0 / q) / d
        fx += gain * (p[0] - ox)
        fy += gain * (p[1] - oy)
        fz += gain * (p[2] - oz)
    return fx, fy, fz


def ugv_command(pg: tuple[float, float, float], pa: tuple[float, float, float],
                s: Settings) -> tuple[float, float, float]:
    """u_g = K1 (p_a - p_g) + K2 (p_r - p_g), eq. (16), plus u_oa at z = 0 (eq. 18): a velocity."""
    xr, yr = s.rendezvous_xy
    ux = s.k1 * (pa[0] - pg[0]) + s.k2 * (xr - pg[0])
    uy = s.k1 * (pa[1] - pg[1]) + s.k2 * (yr - pg[1])
    fx, fy, _ = virtual_force((pg[0], pg[1], 0.0), s)
    return ux + fx, uy + fy, 0.0 + 0.0


class UavController:
    """u_a = K3 (p_g - p_a) - K4 pdot_a, eq. (17), the altitude PD descent and u_oa (eq. 18)."""

    def __init__(self, s: Settings) -> None:
        self.s = s
        self.cruise_altitude_m: float | None = None  # the UAV's first reported altitude
        self.descent_started_s: float | None = None

    def command(self, time_s: float, pa: tuple[float, float, float], va: tuple[float, float, float],
                pg: tuple[float, float, float]) -> tuple[float, float, float]:
        s = self.s
        ux = s.k3 * (pg[0] - pa[0]) - s.k4 * va[0]
        uy = s.k3 * (pg[1] - pa[1]) - s.k4 * va[1]
        if self.cruise_altitude_m is None:
            self.cruise_altitude_m = pa[2]
        if self.descent_started_s is None and math.hypot(pa[0] - pg[0], pa[1] - pg[1]) < s.trigger_distance_m:
            self.descent_started_s = time_s  # latches: the landing sequence does not stop once begun
        target = s.landing_altitude_m if self.descent_started_s is not None else self.cruise_altitude_m
        uz = s.descent_kp * (target - pa[2]) - s.descent_kd * va[2]
        fx, fy, fz = virtual_force(pa, s)
        return ux + fx, uy + fy, uz + fz


def newer_or_same(ms: int, than_ms: int) -> bool:
    """time_boot_ms order, with its wrap at 2^32 ms (49.7 days)."""
    return (ms - than_ms) % 2**32 < 2**31


def enu(n: float, e: float, d: float) -> tuple[float, float, float]:
    """MAVLink local NED (x north, y east, z down) to the paper's frame (x east, y north, z up)."""
    return e, n, -d


# -------------------------------------------------------------------------------------- the link

def load_key(path: Path) -> bytes:
    """64 hex digits, or a passphrase whose SHA-256 is the key (as `rvz serve --signing-key-file`)."""
    text = path.read_text(encoding="utf-8").strip()
    return bytes.fromhex(text) if re.fullmatch(r"[0-9a-fA-F]{64}", text) else hashlib.sha256(text.encode()).digest()


def encoder(conn: mavutil.mavfile, system_id: int, key: bytes | None) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(conn, srcSystem=system_id, srcComponent=MY_COMPONENT)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)  # 10 us since 2015-01-01
    return mav


def run(args: argparse.Namespace) -> int:
    s = load_settings(args.experiment)
    key = load_key(args.signing_key_file) if args.signing_key_file else None
    conn = mavutil.mavlink_connection(args.link, source_system=s.ugv_controller_id,
                                      source_component=MY_COMPONENT, dialect="common")
    ugv_mav, uav_mav = encoder(conn, s.ugv_controller_id, key), encoder(conn, s.uav_controller_id, key)
    uav = UavController(s)

    def heartbeats() -> None:
        for mav in (ugv_mav, uav_mav):
            mav.heartbeat_send(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                               mavlink2.MAV_STATE_ACTIVE)

    heartbeats()  # tells a listening `rvz serve` where we are
    latest: dict[int, mavlink2.MAVLink_local_position_ned_message] = {}
    powered_off: set[int] = set()
    answered_ms, ticks, repeated = -1, 0, set()  # repeated: vehicles whose answered tick came again
    answer: tuple[int, tuple[float, float, float], tuple[float, float, float]] | None = None

    def send(ms: int, vel: tuple[float, float, float], acc: tuple[float, float, float]) -> None:
        ugv_mav.set_position_target_local_ned_send(
            ms, s.ugv_id, AUTOPILOT_COMPONENT, mavlink2.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY,
            0.0, 0.0, 0.0, vel[1], vel[0], -vel[2], 0.0, 0.0, 0.0, 0.0, 0.0)
        uav_mav.set_position_target_local_ned_send(
            ms, s.uav_id, AUTOPILOT_COMPONENT, mavlink2.MAV_FRAME_LOCAL_NED, ACCELERATION_ONLY,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, acc[1], acc[0], -acc[2], 0.0, 0.0)

    last_heard = next_heartbeat = time.monotonic()
    while powered_off != {s.uav_id, s.ugv_id}:
        now = time.monotonic()
        if now >= next_heartbeat:
            heartbeats()
            next_heartbeat = now + 1.0
        if now - last_heard > args.timeout:
            print(f"external_consensus: no telemetry for {args.timeout:g} s; stopping after {ticks} ticks",
                  file=sys.stderr)
            return 1
        msg = conn.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True,
                              timeout=min(1.0, next_heartbeat - now))
        if msg is None or msg.get_srcSystem() not in (s.uav_id, s.ugv_id):
            continue
        last_heard = time.monotonic()
        if msg.get_type() == "HEARTBEAT":
            if msg.system_status == mavlink2.MAV_STATE_POWEROFF:
                powered_off.add(msg.get_srcSystem())
            continue
        source, previous = msg.get_srcSystem(), latest.get(msg.get_srcSystem())
        if previous is not None and not newer_or_same(msg.time_boot_ms, previous.time_boot_ms):
            continue  # overtaken on the way by a later tick's
        latest[source] = msg
        if msg.time_boot_ms == answered_ms and answer is not None:  # the tick sent again: answer it again
            repeated.add(source)
            if repeated >= {s.uav_id, s.ugv_id}:
                repeated.clear()
                send(*answer)
            continue
        a, g = latest.get(s.uav_id), latest.get(s.ugv_id)
        if a is None or g is None or a.time_boot_ms != g.time_boot_ms:
            continue
        ms = answered_ms = a.time_boot_ms  # both vehicles' telemetry of one tick: answer it, stamped with it
        repeated.clear()
        pa, va, pg = enu(a.x, a.y, a.z), enu(a.vx, a.vy, a.vz), enu(g.x, g.y, g.z)
        answer = (ms, ugv_command(pg, pa, s), uav.command(ms / 1000.0, pa, va, pg))
        send(*answer)
        ticks += 1
    if not args.quiet:
        started = "never" if uav.descent_started_s is None else f"at {uav.descent_started_s:.2f} s"
        print(f"external_consensus: the run ended; answered {ticks} ticks; descent started {started}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", type=Path, help="the experiment TOML `rvz serve` runs")
    parser.add_argument("--link", default="udpout:127.0.0.1:14555",
                        help="where `rvz serve` listens (mavutil address; default %(default)s)")
    parser.add_argument("--signing-key-file", type=Path, help="sign every packet with this key (64 hex digits "
                        "or a passphrase), as `rvz serve --signing-key-file` expects")
    parser.add_argument("--timeout", type=float, default=10.0,
                        help="stop after this many seconds without telemetry (default %(default)s)")
    parser.add_argument("--quiet", action="store_true", help="print nothing when the run ends")
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (OSError, KeyError, ValueError, tomllib.TOMLDecodeError) as exc:
        print(f"external_consensus: {exc!r}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

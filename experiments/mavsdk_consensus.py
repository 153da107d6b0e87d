#!/usr/bin/env python3
"""The consensus controllers of eq. (16)-(18) flown through MAVSDK only (its Action, Offboard and
Telemetry plugins; `pip install mavsdk`, whose wheel carries the MAVSDK library), as researchers fly
PX4 vehicles: rvz's vehicles in px4 mode, one endpoint and one MAVSDK instance per vehicle.

    rvz serve experiments/scenario1.toml --autopilot px4 --mode realtime \\
        --link uav=udpin:127.0.0.1:14541 --link ugv=udpin:127.0.0.1:14542                  # terminal 1
    python experiments/mavsdk_consensus.py experiments/scenario1.toml \\
        --uav udpout://127.0.0.1:14541 --ugv udpout://127.0.0.1:14542                      # terminal 2

The law is external_consensus.py's (the same file, beside this one: eq. 16-18, the virtual force and
the descent PD, from the experiment file). MAVSDK speaks as the joint controller's system id
([link] joint_controller_id), which both vehicles obey. It waits for both vehicles, arms them
(Action.arm), sets a first setpoint and starts offboard (Offboard.start), then every --period-s
reads both positions (Telemetry.position_velocity_ned) and sets the UGV's velocity
(Offboard.set_velocity_ned) and the UAV's acceleration (Offboard.set_acceleration_ned); MAVSDK
streams the latest setpoint itself. When the UAV reports it has landed (Telemetry.landed_state, or
disarmed: PX4's auto-disarm) it disarms the UGV. MAVSDK runs in real time at its own rate, so
serve the run with --mode realtime (lock-step needs setpoints stamped with the tick's time).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from external_consensus import UavController, enu, load_settings, ugv_command
from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import AccelerationNed, Offboard, VelocityNedYaw
from mavsdk.plugins.telemetry import LandedState, Telemetry


class Vehicle:
    """One vehicle through its own MAVSDK instance (as one mavsdk_server per system)."""

    def __init__(self, url: str, my_id: int, timeout_s: float) -> None:
        config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        config.system_id = my_id
        self.mavsdk = Mavsdk(config)
        result = self.mavsdk.add_any_connection(url)
        if result != ConnectionResult.SUCCESS:
            raise RuntimeError(f"{url}: {result.name}")
        system = self.mavsdk.first_autopilot(timeout_s)
        if system is None:
            raise RuntimeError(f"{url}: no autopilot within {timeout_s:g} s")
        self.system = system
        self.action, self.offboard, self.telemetry = Action(system), Offboard(system), Telemetry(system)

    def close(self) -> None:
        self.mavsdk.destroy()


def fly(args: argparse.Namespace) -> float:
    """The flight; returns the vehicle time [s] the landing was reported at."""
    s = load_settings(args.experiment)
    joint = int(__import__("tomllib").loads(args.experiment.read_text())["link"]["joint_controller_id"])
    uav, ugv = Vehicle(args.uav, joint, args.timeout), Vehicle(args.ugv, joint, args.timeout)
    try:
        law = UavController(s)
        for v in (uav, ugv):
            v.action.arm()
        ugv.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        uav.offboard.set_acceleration_ned(AccelerationNed(0.0, 0.0, 0.0))
        time.sleep(0.3)  # MAVSDK streams the setpoint: PX4 takes OFFBOARD only after a stream
        for v in (uav, ugv):
            v.offboard.start()
        start = time.monotonic()
        while time.monotonic() - start < args.max_s:
            for name, v in (("UAV", uav), ("UGV", ugv)):
                if not v.system.is_connected():
                    raise RuntimeError(f"lost the {name} (no HEARTBEAT): the run ended without a landing")
            a, g = uav.telemetry.position_velocity_ned(), ugv.telemetry.position_velocity_ned()
            pa = enu(a.position.north_m, a.position.east_m, a.position.down_m)
            va = enu(a.velocity.north_m_s, a.velocity.east_m_s, a.velocity.down_m_s)
            pg = enu(g.position.north_m, g.position.east_m, g.position.down_m)
            landed = uav.telemetry.landed_state() == LandedState.ON_GROUND or not uav.telemetry.armed()
            if landed:
                wall = time.monotonic() - start
                try:
                    ugv.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
                    ugv.action.disarm()
                except Exception as exc:  # rvz serve ends its run at the landing: nobody answers any more
                    print(f"mavsdk_consensus: the UGV did not disarm ({exc}); the run has ended", file=sys.stderr)
                return wall
            vel = ugv_command(pg, pa, s)
            acc = law.command(time.monotonic() - start, pa, va, pg)
            ugv.offboard.set_velocity_ned(VelocityNedYaw(vel[1], vel[0], -vel[2], 0.0))
            uav.offboard.set_acceleration_ned(AccelerationNed(acc[1], acc[0], -acc[2]))
            time.sleep(args.period_s)
        raise RuntimeError(f"no landing within {args.max_s:g} s")
    finally:
        uav.close()
        ugv.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", type=Path, help="the experiment TOML `rvz serve` runs")
    parser.add_argument("--uav", default="udpout://127.0.0.1:14541", help="the UAV's MAVSDK connection URL")
    parser.add_argument("--ugv", default="udpout://127.0.0.1:14542", help="the UGV's MAVSDK connection URL")
    parser.add_argument("--period-s", type=float, default=0.02, help="control period, wall clock [s]")
    parser.add_argument("--timeout", type=float, default=20.0, help="wait this long for each vehicle [s]")
    parser.add_argument("--max-s", type=float, default=600.0, help="give up after this long [s]")
    args = parser.parse_args(argv)
    try:
        wall = fly(args)
    except Exception as exc:  # MAVSDK's errors name the plugin call and its result
        print(f"mavsdk_consensus: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    print(f"mavsdk_consensus: landed after {wall:.2f} s of wall clock in offboard")
    return 0


if __name__ == "__main__":
    sys.exit(main())

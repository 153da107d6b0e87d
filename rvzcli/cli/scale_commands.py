"""`rvz scale`: the scalability study of fleets (rvzcli.studies.scale)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rvzcli.cli.common import ForceOption, console, err_console, user_errors, warn_line
from rvzcli.core.errors import RvzError


def scale_command(
    pairs: Annotated[str, typer.Option(
        "--pairs", help="Numbers of pairs N, comma separated (each 1 to 127).")] = "1,2,4,8,16,32,64",
    out: Annotated[Path, typer.Option(
        "--out", "-o", help="Directory for scale.csv and scale.png.")] = Path("telemetry_logs/scale"),
    force: ForceOption = False,
) -> None:
    """Fleets of N pairs in a generated formation, both controllers: landing time of the last UAV,
    effort per vehicle, least separation, the busiest MAVLink node's packets per tick, the link's
    bytes per second and wall time per simulated second; writes scale.csv and scale.png."""
    with user_errors():
        counts = _counts(pairs)
        from rvzcli.studies import scale
        from rvzcli.studies.runs import output_directory

        with output_directory(out, force, "scale", warn_line) as work:
            rows = scale.scale_study(counts, say=lambda m: err_console.print(f"scale: {m}..."))
            scale.write_csv(rows, work / "scale.csv")
            scale.figure(rows, work / "scale.png")
    console.print(f"{'N':>4} {'controller':>10} {'landed last [s]':>15} {'UGV effort':>10} {'UAV effort':>10} "
                  f"{'least sep [m]':>13} {'busiest node pkt/tick':>21} {'link B/s':>9} {'wall ms/sim s':>13}",
                  markup=False, soft_wrap=True)
    for r in rows:
        console.print(f"{r.pairs:>4} {r.controller:>10} {r.landing_time_last_s:>15.2f} {r.effort_ugv_mean:>10.4f} "
                      f"{r.effort_uav_mean:>10.4f} {r.least_separation_m:>13.3f} "
                      f"{r.busiest_node_packets_per_tick:>21d} "
                      f"{r.link_bytes_per_s:>9.0f} {r.wall_ms_per_simulated_s:>13.2f}", markup=False, soft_wrap=True)
    console.print(f"wrote {out / 'scale.csv'} and {out / 'scale.png'}", markup=False, soft_wrap=True)


def _counts(text: str) -> tuple[int, ...]:
    try:
        counts = tuple(int(p) for p in text.split(",") if p.strip())
    except ValueError:
        raise RvzError(f"--pairs {text!r}: expected whole numbers separated by commas, e.g. 1,2,4") from None
    if not counts or any(not 1 <= n <= 127 for n in counts):
        raise RvzError(f"--pairs {text!r}: each number of pairs must be between 1 and 127 (255 system ids)")
    return counts


def register(app: typer.Typer) -> None:
    app.command("scale")(scale_command)

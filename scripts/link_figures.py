"""The figures of README "An imperfect link": `rvz sweep` over the [link] keys, scenario 1's gains.

    .venv/bin/python scripts/link_figures.py [--out DIR]     # writes docs/link-delay.png, docs/link-loss.png

1. Delay: `rvz sweep` over `link.uplink_delay_s` (the round trip; downlink 0: only the sum matters to
   the loops) from 0 to 1.2 x the larger run margin of `rvz stability`, both controllers, on scenario 1
   without its obstacles (the linear models neglect them) and with them: landing time and applied
   effort (eq. 24) against the round trip, each controller's predicted margin drawn in.
2. Loss: `rvz sweep` over `link.loss_probability` 0 .. 0.9 and `link.loss_burst_length` 1, 3, 10 on
   scenario 1 (obstacles and all), three seeds each, both controllers: landing time and effort.
The sweeps' directories stay under --out (default a scratch directory) with their sweep.csv.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
RVZ = [sys.executable, "-m", "rvzcli"]
COLOURS = {"consensus": "tab:blue", "joint": "tab:orange"}


REUSE = False  # --reuse: keep a sweep.csv already in --out (to redraw the figures)


def sweep(experiment: Path, out: Path, *sets: str) -> Path:
    """`rvz sweep EXPERIMENT --set ... -c consensus -c joint --out OUT`; the sweep.csv it wrote."""
    if REUSE and (out / "sweep.csv").exists():
        return out / "sweep.csv"
    args = [*RVZ, "sweep", str(experiment), *(x for s in sets for x in ("--set", s)), "-c", "consensus",
            "-c", "joint", "--out", str(out), "--force", "-q"]
    subprocess.run(args, cwd=ROOT, check=True)
    return out / "sweep.csv"


def margins(experiment: Path) -> dict[str, float]:
    from rvzcli.analysis.delay import loop_margins, run_margin
    from rvzcli.config.experiment import load_experiment

    found = loop_margins(load_experiment(experiment))
    return {c: run_margin(found, c).sampled_margin_s for c in COLOURS}


def delay_figure(free: Path, full: Path, margin: dict[str, float], target: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for path, style, label in ((free, "-o", "no obstacles"), (full, ":x", "scenario 1 (obstacles)")):
        table = pd.read_csv(path)
        for controller, rows in table.groupby("controller"):
            rows = rows.sort_values("link.uplink_delay_s")
            tau = rows["link.uplink_delay_s"]
            colour = COLOURS[str(controller)]
            top.plot(tau, rows["landing_time_s"], style, color=colour, ms=3, label=f"{controller}, {label}")
            effort = (rows["effort_ugv_total"] + rows["effort_uav_total"]).where(rows["termination"] != "collision")
            bottom.semilogy(tau, effort, style, color=colour, ms=3)
            hit = rows[rows["termination"] == "collision"]
            if len(hit):
                first = float(hit["link.uplink_delay_s"].min())
                top.axvline(first, color=colour, lw=0.8, ls=":")
                top.annotate(f"{controller} collides from {first:.2f} s", (first, 140), rotation=90, fontsize=8,
                             ha="right", color=colour)
    for controller, m in margin.items():
        for ax in (top, bottom):
            ax.axvline(m, color=COLOURS[controller], lw=0.8, ls="--")
        top.annotate(f"{controller} margin {m:.3f} s", (m, top.get_ylim()[1]), rotation=90, va="top", ha="right",
                     fontsize=8, color=COLOURS[controller])
    top.set_ylabel("landing time [s] (gap: did not land)")
    bottom.set_ylabel("effort UGV + UAV, applied (eq. 24)\n(to the end of the run; not after collisions)")
    bottom.set_xlabel("round-trip link delay [s] (uplink_delay_s; downlink 0)")
    top.legend(fontsize=8, loc="upper left")
    top.set_title("Scenario 1's gains: landing and effort against the link's round-trip delay")
    fig.tight_layout()
    fig.savefig(target, dpi=110)


def loss_figure(path: Path, target: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    table = pd.read_csv(path)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    styles = {1.0: "-", 3.0: "--", 10.0: ":"}
    failed_y = 330.0  # runs that did not land are drawn as x at the top
    for (controller, burst), rows in table.groupby(["controller", "link.loss_burst_length"]):
        colour, style = COLOURS[str(controller)], styles[float(burst)]
        landed = rows[rows["termination"] == "landed"]
        by_p = landed.groupby("link.loss_probability")
        landing = by_p["landing_time_s"].median()
        effort = (landed["effort_ugv_total"] + landed["effort_uav_total"]).groupby(landed["link.loss_probability"])
        top.plot(landing.index, landing.values, style, color=colour, label=f"{controller}, burst length {burst:g}")
        top.plot(landed["link.loss_probability"], landed["landing_time_s"], ".", color=colour, ms=3)
        failed = rows[rows["termination"] != "landed"]
        shift = 0.006 * (list(COLOURS).index(str(controller)) * 2 - 1)  # consensus left, joint right
        top.plot(failed["link.loss_probability"] + shift, [failed_y] * len(failed), "x", color=colour, ms=6)
        bottom.semilogy(effort.median().index, effort.median().values, style + "o", color=colour, ms=3)
    top.axhline(failed_y, color="grey", lw=0.5)
    top.annotate("x: a seed that did not land (collision or time limit)", (0.3, failed_y - 12), fontsize=8)
    top.set_ylabel("landing time [s]\n(dots: 3 seeds; line: median)")
    bottom.set_ylabel("effort UGV + UAV, applied (eq. 24)")
    bottom.set_ylabel("effort UGV + UAV, applied\n(eq. 24; median of the landed)")
    bottom.set_xlabel("loss probability (each direction, each sender)")
    top.legend(fontsize=8, loc="center left")
    top.set_title("Scenario 1: landing and effort against packet loss (Gilbert-Elliott)")
    fig.tight_layout()
    fig.savefig(target, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="keep the sweeps here")
    parser.add_argument("--reuse", action="store_true", help="redraw from the sweep.csv files already in --out")
    args = parser.parse_args()
    global REUSE
    REUSE = args.reuse
    from rvzcli.config.experiment import load_experiment, to_toml

    with tempfile.TemporaryDirectory(prefix="rvz-link-") as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        scenario = ROOT / "experiments" / "scenario1.toml"
        free = out / "scenario1-no-obstacles.toml"
        free.write_text(to_toml(load_experiment(scenario).without_obstacles()))
        margin = margins(free)
        top = 1.2 * max(margin.values())
        delays = f"link.uplink_delay_s=0:{top:.4f}:41"
        delay_figure(sweep(free, out / "delay-free", delays), sweep(scenario, out / "delay-obstacles", delays),
                     margin, DOCS / "link-delay.png")
        loss = sweep(scenario, out / "loss", "link.loss_probability=0:0.9:10", "link.loss_burst_length=1,3,10",
                     "sim.seed=1,2,3")
        loss_figure(loss, DOCS / "link-loss.png")
        print(f"margins: {margin}; wrote docs/link-delay.png, docs/link-loss.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Figures of `rvz environments` (rvzcli.studies.environments): the rates, the least clearances,
the landing times, and the virtual force's failures beside the CBF's runs on the same fields."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from rvzcli.core.world import Obstacle, Shape
from rvzcli.reporting.choices import PlotFormat
from rvzcli.reporting.plot import UAV_COLOUR, UGV_COLOUR, _circle, _footprint, _new_figure, save_figure
from rvzcli.studies import environments as study

COLOURS = {"landed": "tab:green", "stuck": "tab:orange", "collision": "tab:red", "time_limit": "tab:grey",
           "diverged": "black"}
METHOD_COLOURS = {"virtual_force": "tab:purple", "cbf": "tab:cyan", "virtual_force+cbf": "tab:brown"}
FAILURE_CASES = 4


def write_figures(out: Path, settings: study.StudySettings, rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    """rates.png, clearance.png, landing.png and failures.png in `out`."""
    figures = {"rates": rates_figure(rows), "clearance": clearance_figure(rows), "landing": landing_figure(rows),
               "failures": failures_figure(settings, rows)}
    return [save_figure(fig, out / f"{name}.png", PlotFormat.PNG) for name, fig in figures.items()]


def _label(key: Sequence[Any]) -> str:
    return " / ".join(str(k) for k in key)


def rates_figure(rows: Sequence[Mapping[str, Any]]) -> Figure:
    """Left: each controller x method's share of terminations; right: the share landed per layout."""
    fig = _new_figure(15.0, 6.0)
    left, right = fig.subplots(1, 2, width_ratios=(1.0, 1.4))
    table = study.rate_rows(rows)
    labels = [_label(r[:2]) for r in table]
    y = np.arange(len(table))
    start = np.zeros(len(table))
    for i, t in enumerate(study.TERMINATIONS):
        share = np.array([r[3 + i] for r in table], float)
        left.barh(y, share, left=start, color=COLOURS[t], label=t)
        start += share
    left.set_yticks(y, labels)
    left.invert_yaxis()
    left.set_xlabel("share of runs [%]")
    left.set_title(f"terminations ({table[0][2]} runs each)" if table else "terminations")
    left.legend(fontsize=8, loc="lower right")
    layouts = list(dict.fromkeys((r["preset"], r["density_per_m2"]) for r in rows))
    keys = list(dict.fromkeys((r["controller"], r["method"]) for r in rows))
    width = 0.8 / max(1, len(keys))
    for j, key in enumerate(keys):
        shares = []
        for layout in layouts:
            members = [r for r in rows if (r["controller"], r["method"]) == key and (r["preset"], r["density_per_m2"])
                       == layout]
            shares.append(100.0 * sum(r["termination"] == "landed" for r in members) / max(1, len(members)))
        right.bar(np.arange(len(layouts)) + (j - (len(keys) - 1) / 2) * width, shares, width,
                  color=METHOD_COLOURS.get(key[1]), alpha=1.0 if key[0] == "consensus" else 0.55,
                  hatch="" if key[0] == "consensus" else "//", label=_label(key))
    right.set_xticks(np.arange(len(layouts)), [f"{p}\n{d:g} /m²" if p != "wall-with-gap" else p for p, d in layouts])
    right.set_ylabel("landed [%]")
    right.set_title("landed, per field layout")
    right.legend(fontsize=7, ncol=3)
    fig.suptitle("rvz environments: how the runs ended")
    return fig


def clearance_figure(rows: Sequence[Mapping[str, Any]]) -> Figure:
    """The distribution of each run's least clearance (both vehicles, every obstacle, every step)."""
    fig = _new_figure(10.0, 5.5)
    ax = fig.subplots()
    values = [float(r["min_clearance_m"]) for r in rows if np.isfinite(float(r["min_clearance_m"]))]
    bins = np.linspace(min(-0.05, min(values, default=0.0)), min(1.5, max(values, default=1.0)), 80)
    for method, colour in METHOD_COLOURS.items():
        data = [float(r["min_clearance_m"]) for r in rows if r["method"] == method]
        ax.hist(np.clip(data, bins[0], bins[-1]), bins, histtype="step", linewidth=1.6, color=colour,
                label=f"{method} (least {min(data, default=np.nan):.3f} m)")
    ax.axvline(0.0, color="red", linewidth=1.0, label="surface: collision below")
    ax.set_xlabel("least clearance of a run [m] (distance to the nearest obstacle's surface, at every plant step)")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    ax.set_title("least clearance per run, both controllers")
    return fig


def landing_figure(rows: Sequence[Mapping[str, Any]]) -> Figure:
    """Landing times of the runs that landed, per controller x method."""
    fig = _new_figure(10.0, 5.0)
    ax = fig.subplots()
    keys = list(dict.fromkeys((r["controller"], r["method"]) for r in rows))
    data = [[float(r["landing_time_s"]) for r in rows if (r["controller"], r["method"]) == k
             and r["termination"] == "landed"] for k in keys]
    ax.boxplot([d if d else [np.nan] for d in data], tick_labels=[_label(k) for k in keys], vert=False)
    ax.set_xlabel("landing time [s] (runs that landed)")
    ax.set_title("landing times")
    return fig


def failure_cases(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Fields where consensus with the virtual force collided (first) or got stuck and with the CBF
    landed: up to FAILURE_CASES, of different layouts where there are."""
    by_field: dict[Any, dict[str, Mapping[str, Any]]] = {}
    for r in rows:
        if r["controller"] == "consensus":
            by_field.setdefault(r["field"], {})[r["method"]] = r
    cases = [m["virtual_force"] for m in by_field.values() if len(m) == len(study.METHODS)
             and m["virtual_force"]["termination"] in ("collision", "stuck") and m["cbf"]["termination"] == "landed"]
    cases.sort(key=lambda r: (r["termination"] != "collision", r["field"]))
    chosen: list[Mapping[str, Any]] = []
    for r in cases:  # a collision first, then one of each other layout
        if len(chosen) < FAILURE_CASES and (not chosen or all(c["preset"] != r["preset"] or c["termination"]
                                                              != r["termination"] for c in chosen)):
            chosen.append(r)
    return chosen + [r for r in cases if r not in chosen][:FAILURE_CASES - len(chosen)]


def failures_figure(settings: study.StudySettings, rows: Sequence[Mapping[str, Any]]) -> Figure:
    """Top views: each failure case's field (rows) flown by consensus with each method (columns)."""
    from rvzcli.config.experiment import read_experiment_text
    from rvzcli.engine.loop import simulate

    cases = failure_cases(rows)
    fig = _new_figure(15.0, 4.6 * max(1, len(cases)))
    axes = fig.subplots(max(1, len(cases)), len(study.METHODS), squeeze=False)
    base = read_experiment_text(settings.base)
    for i, r in enumerate(cases):
        case = study.FieldCase(int(r["field"]), str(r["preset"]), float(r["density_per_m2"]), int(r["seed"]))
        for j, method in enumerate(study.METHODS):
            exp = study.experiment_for(settings, base, case, method)
            result = simulate(exp, "consensus")
            ts = np.asarray(result.timeseries)
            ax = axes[i, j]
            _draw_field(ax, exp.obstacles)
            ax.plot(ts[:, 4], ts[:, 5], color=UGV_COLOUR, label="UGV")
            ax.plot(ts[:, 1], ts[:, 2], color=UAV_COLOUR, label="UAV", linewidth=0.9)
            ax.plot(ts[-1, 4], ts[-1, 5], "s", color=UGV_COLOUR)
            ax.plot(ts[-1, 1], ts[-1, 2], "^", color=UAV_COLOUR)
            px, py, _ = exp.ugv.rendezvous_point_m
            ax.plot(px, py, "x", color="red", markersize=9)
            m = result.metrics
            least = min(*m.min_clearance_ugv_m, *m.min_clearance_uav_m)
            ax.set_title(f"{case.preset} {case.density_per_m2:g}/m², seed {case.seed}: {method}\n"
                         f"{m.termination.name.lower()} at {m.end_time_s:.1f} s, least clearance {least:.3f} m",
                         fontsize=9)
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("consensus on the fields where the virtual force failed: the same field with each method "
                 "(top view; trees' height decides whether the UAV meets them)")
    return fig


def _draw_field(ax: Any, obstacles: Sequence[Obstacle]) -> None:
    for o in obstacles:
        if o.shape is Shape.SPHERE:
            x, y = _circle(o.radius_m)  # type: ignore[arg-type]
            ax.fill(o.position_m[0] + x, o.position_m[1] + y, color="black", alpha=0.7)
            continue
        x, y = _footprint(o, 0.0)
        ax.fill(x, y, color="black", alpha=0.35 + 0.5 * min(1.0, _top(o) / 8.0))


def _top(o: Obstacle) -> float:
    """The height of an obstacle's top [m]."""
    half = o.height_m / 2 if o.shape is Shape.CYLINDER else o.size_m[2] / 2  # type: ignore[index, operator]
    return o.position_m[2] + half

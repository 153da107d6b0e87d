"""`rvz plot` for fleets: every vehicle's trajectory (top view and 3-D), each pair's error to its
deck slot, and the least separation between vehicles over time (fleet.png, written when the log
holds more than one UAV-UGV pair). Drawn from the tlog; the pairs and slots from experiment.toml
beside it when there is one."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from rvzcli.config.experiment import Experiment, ExperimentError, load_experiment
from rvzcli.reporting.series import AERIAL_TYPES, RunSeries, Track

MAX_SAMPLES = 1500  # times at which the separations are evaluated


def is_fleet(series: RunSeries) -> bool:
    return len(series.tracks) > 2


def _experiment(series: RunSeries) -> Experiment | None:
    path = series.source.parent / "experiment.toml"
    try:
        return load_experiment(path) if path.is_file() else None
    except ExperimentError:
        return None


def _pairs(exp: Experiment | None) -> list[tuple[int, int, tuple[float, float]]]:
    return [] if exp is None else [(u.system_id, u.lands_on, u.deck_slot_m) for u in exp.uavs]


def _at(track: Track, t: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, track.time_s, track.position_m[:, i]) for i in range(3)])


def least_separation(series: RunSeries, pairs: Sequence[tuple[int, int, tuple[float, float]]]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """t [s] and the least distance between any two vehicles then [m] (a UAV and the UGV it lands
    on apart), from the reported positions."""
    tracks = series.tracks
    t = np.linspace(0.0, series.end_s, min(MAX_SAMPLES, max(2, len(tracks[0].time_s))))
    p = np.stack([_at(tr, t) for tr in tracks])  # (vehicles, times, 3)
    exempt = {(a, g) for a, g, _ in pairs} | {(g, a) for a, g, _ in pairs}
    least = np.full(t.shape, np.inf)
    for i in range(len(tracks)):
        for j in range(i + 1, len(tracks)):
            if (tracks[i].system_id, tracks[j].system_id) not in exempt:
                least = np.minimum(least, np.linalg.norm(p[i] - p[j], axis=1))
    return t, least


def fleet_figure(series: RunSeries, title: str) -> Figure:
    exp = _experiment(series)
    pairs = _pairs(exp)
    fig = Figure(figsize=(15, 9), layout="constrained")
    FigureCanvasAgg(fig)
    top, errors = fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 3)
    space, separation = fig.add_subplot(2, 2, 2, projection="3d"), fig.add_subplot(2, 2, 4)
    colour = {}
    for a, g, _ in pairs:
        colour[a] = colour[g] = f"C{len(colour) // 2 % 10}"
    for tr in series.tracks:
        aerial = tr.mav_type in AERIAL_TYPES
        style = dict(color=colour.get(tr.system_id), linestyle="-" if aerial else "--", linewidth=1.2)
        label = f"{'UAV' if aerial else 'UGV'} {tr.system_id}"
        top.plot(tr.position_m[:, 0], tr.position_m[:, 1], label=label, **style)
        top.plot(*tr.position_m[0, :2], "o", color=style["color"] or "k", markersize=3)
        space.plot(tr.position_m[:, 0], tr.position_m[:, 1], tr.position_m[:, 2], **style)
    if exp is not None:
        for o in exp.obstacles:
            top.add_patch(_circle(o.position_m, o.radius_m))
        top.plot(*exp.rendezvous.point_m[:2], "rx", markersize=9, label="p_r")
    top.set(xlabel="x (east) [m]", ylabel="y (north) [m]", title="top view (UAV solid, UGV dashed)", aspect="equal")
    if len(series.tracks) <= 16:
        top.legend(fontsize=7, ncol=2)
    space.set(xlabel="x [m]", ylabel="y [m]", zlabel="z (up) [m]", title="3-D")
    by_id = {tr.system_id: tr for tr in series.tracks}
    for a, g, slot in pairs:
        if a in by_id and g in by_id:
            uav, ugv = by_id[a], by_id[g]
            gp = _at(ugv, uav.time_s)
            err = np.hypot(uav.position_m[:, 0] - gp[:, 0] - slot[0], uav.position_m[:, 1] - gp[:, 1] - slot[1])
            errors.plot(uav.time_s, err, color=colour.get(a), linewidth=1, label=f"UAV {a} on UGV {g}")
    errors.set(yscale="log", xlabel="time [s]", ylabel="|p_a - s - p_g| [m]",
               title="each pair's horizontal error to its deck slot" if pairs else
               "(no experiment.toml: pairs unknown)")
    if 0 < len(pairs) <= 16:
        errors.legend(fontsize=7)
    t, least = least_separation(series, pairs)
    separation.plot(t, least, "k-", linewidth=1)
    separation.set(xlabel="time [s]", ylabel="least distance [m]",
                   title=f"least separation between vehicles (a UAV and its UGV apart): {least.min():.3f} m at "
                         f"{t[int(np.argmin(least))]:.1f} s")
    fig.suptitle(title)
    return fig


def _circle(centre: Sequence[float], radius: float):  # type: ignore[no-untyped-def]
    from matplotlib.patches import Circle

    return Circle((centre[0], centre[1]), radius, color="k", alpha=0.6)

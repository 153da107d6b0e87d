"""`rvz plot` and `rvz compare --plots`: the paper's figures, drawn from tlogs.

Two steps, so the data can be checked apart from the pixels: `series.extract_series` gets the
signals from the tlog; the `*_figure` functions here only draw them (matplotlib `Figure` objects on
the Agg canvas, no pyplot, no screen). The experiment file beside a tlog is read only for what a
tlog cannot carry: the obstacles, the detection zone (q and the clearance of eq. 11) and p_r.

Figures (one run, or several runs of one scenario in the same axes, as the paper compares them):
trajectories (Fig. 3/4/7/8), distance travelled (Fig. 5), relative errors (Fig. 6/9), altitude with
the descent start, control effort (eq. 24) over time.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from rvzcli.config.experiment import ExperimentError, load_experiment
from rvzcli.core.errors import RvzError
from rvzcli.core.world import Clearance, Obstacle, Shape
from rvzcli.reporting.choices import PlotFormat
from rvzcli.reporting.logread import tlog_of
from rvzcli.reporting.series import RunSeries, Setpoints, extract_series
from rvzcli.studies.runs import is_marked, mark_directory

UAV_COLOUR, UGV_COLOUR = "tab:blue", "tab:orange"
CONTROLLER_STYLE = {"joint": ("tab:red", "-"), "consensus": ("tab:green", "--")}
FIGURES = ("trajectories", "distance", "relative_errors", "altitude", "effort")


class PlotError(RvzError):
    pass


@dataclass(frozen=True, slots=True)
class Scene:
    """What the experiment file adds to a tlog: obstacles, their detection zone, p_r."""

    experiment: str
    obstacles: tuple[Obstacle, ...]
    safe_distance_m: float
    clearance: Clearance
    rendezvous_m: tuple[float, float, float]

    def zone_radius_m(self, obstacle: Obstacle) -> float:
        """Centre distance within which the virtual force acts: clearance d < q (eq. 11-12)."""
        r = obstacle.radius_m
        return self.safe_distance_m + (r * r if self.clearance is Clearance.PAPER else r)

    @property
    def zone_rule(self) -> str:
        if self.clearance is Clearance.PAPER:
            return "radius q + r² (eq. 11 as printed, d = |p - p_o| - r²)"
        return "radius q + r (d = |p - p_o| - r)"


@dataclass(frozen=True, slots=True)
class LoadedRun:
    tlog: Path
    series: RunSeries
    scene: Scene | None
    note: str | None  # why the scene is missing, if it is

    @property
    def experiment(self) -> str:
        return self.scene.experiment if self.scene is not None else self.tlog.parent.name

    @property
    def label(self) -> str:
        return self.series.controller


def load_run(source: Path) -> LoadedRun:
    tlog = tlog_of(source)
    series = extract_series(tlog)
    exp_file = tlog.parent / "experiment.toml"
    if not exp_file.is_file():
        return LoadedRun(tlog, series, None, "no experiment.toml beside the tlog: obstacles and p_r not drawn")
    try:
        exp = load_experiment(exp_file)
    except ExperimentError as exc:
        return LoadedRun(tlog, series, None, f"obstacles and p_r not drawn: {exc}")
    a = exp.avoidance
    scene = Scene(exp.name, exp.obstacles, a.safe_distance_m, a.clearance, exp.rendezvous.point_m)
    return LoadedRun(tlog, series, scene, None)


# ------------------------------------------------------------------------------------------ figures


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _title(runs: Sequence[LoadedRun]) -> str:
    names = sorted({r.experiment for r in runs})
    controllers = " vs ".join(f"{r.label} controller{'s' if r.label == 'consensus' else ''}" for r in runs)
    return f"{', '.join(names)}: {controllers}"


def _style(run: LoadedRun, index: int, several: bool) -> tuple[str | None, str]:
    if not several:
        return None, "-"
    colour, line = CONTROLLER_STYLE.get(run.label, (f"C{index}", "-"))
    return colour, line


def _sphere(ax: object, centre: Sequence[float], radius: float, solid: bool, **style: object) -> None:
    u, v = np.mgrid[0:2 * np.pi:25j, 0:np.pi:13j]
    # cut at the ground (z = 0): nothing of the scene is below it
    xyz = (centre[0] + radius * np.cos(u) * np.sin(v), centre[1] + radius * np.sin(u) * np.sin(v),
           np.maximum(centre[2] + radius * np.cos(v), 0.0))
    if solid:
        ax.plot_surface(*xyz, **style)  # type: ignore[attr-defined]
    else:
        ax.plot_wireframe(*xyz, rstride=2, cstride=2, **style)  # type: ignore[attr-defined]


def _footprint(o: Obstacle, grow: float, n: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """The outline (x, y) of a cylinder's or box's footprint, grown by `grow` m (rounded corners)."""
    cx, cy = o.position_m[0], o.position_m[1]
    if o.shape is Shape.CYLINDER:
        x, y = _circle(o.radius_m + grow)  # type: ignore[operator]
        return cx + x, cy + y
    hx, hy = o.size_m[0] / 2, o.size_m[1] / 2  # type: ignore[index]
    xs, ys = [], []
    for k, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):  # corners, counter-clockwise
        a = np.linspace(k * np.pi / 2, (k + 1) * np.pi / 2, n if grow > 0 else 1)
        xs.append(sx * hx + grow * np.cos(a))
        ys.append(sy * hy + grow * np.sin(a))
    x, y = np.concatenate([*xs, xs[0][:1]]), np.concatenate([*ys, ys[0][:1]])
    c, s = np.cos(o.yaw_rad), np.sin(o.yaw_rad)
    return cx + c * x - s * y, cy + s * x + c * y


def _draw_shape(ax3: object, top: Axes, o: Obstacle, q: float) -> None:
    """A cylinder or box (at t = 0) in the 3-D view and the top view, its detection zone (surface
    distance d < q) dashed; a moving obstacle's velocity as an arrow (10 s of travel)."""
    c = o.position_m
    if o.shape is not Shape.SPHERE:
        low, high = (c[2] - o.height_m / 2, c[2] + o.height_m / 2) if o.shape is Shape.CYLINDER else \
            (c[2] - o.size_m[2] / 2, c[2] + o.size_m[2] / 2)  # type: ignore[index, operator]
        x, y = _footprint(o, 0.0)
        low = max(low, 0.0)
        for z in (low, high):  # outlines of the bottom and the top, and the vertical edges
            ax3.plot(x, y, np.full_like(x, z), color="black", linewidth=1.0)  # type: ignore[attr-defined]
        for k in range(0, len(x) - 1, max(1, (len(x) - 1) // 8)):
            ax3.plot([x[k], x[k]], [y[k], y[k]], [low, high], color="black", linewidth=1.0)  # type: ignore[attr-defined]
        top.fill(x, y, color="black", alpha=0.8)
        zx, zy = _footprint(o, q)
        top.plot(zx, zy, color="grey", linestyle="--", linewidth=1.0)
    if any(o.velocity_m_s):
        v = o.velocity_m_s
        top.annotate("", (c[0] + 10 * v[0], c[1] + 10 * v[1]), (c[0], c[1]),
                     arrowprops={"arrowstyle": "->", "color": "purple"})


def _circle(radius: float, n: int = 120) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0.0, 2.0 * np.pi, n)
    return radius * np.cos(a), radius * np.sin(a)


def trajectories_figure(runs: Sequence[LoadedRun]) -> Figure:
    """Per run: the 3-D paths (Fig. 3/4/7/8) and a top view, with obstacles, detection zones, p_r."""
    fig = _new_figure(14.0, 6.5 * len(runs))
    grid = fig.add_gridspec(len(runs), 2, width_ratios=(1.2, 1.0))
    for row, run in enumerate(runs):
        s, scene = run.series, run.scene
        ax3 = fig.add_subplot(grid[row, 0], projection="3d")
        top = fig.add_subplot(grid[row, 1])
        for track, name, colour in ((s.uav, "UAV", UAV_COLOUR), (s.ugv, "UGV", UGV_COLOUR)):
            p = track.position_m
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, label=f"{name} (system {track.system_id})")
            ax3.scatter(*p[0], color=colour, marker="o", s=25)
            top.plot(p[:, 0], p[:, 1], color=colour, label=f"{name} (system {track.system_id})")
            top.plot(p[0, 0], p[0, 1], "o", color=colour, markersize=5)
        handles: list[Line2D] = []
        if scene is not None:
            for i, o in enumerate(scene.obstacles):
                if o.shape is not Shape.SPHERE or any(o.velocity_m_s):
                    _draw_shape(ax3, top, o, scene.safe_distance_m)
                if o.shape is not Shape.SPHERE:
                    continue
                c, zone = o.position_m, scene.zone_radius_m(o)
                _sphere(ax3, c, o.radius_m, True, color="black", alpha=0.8, linewidth=0)
                _sphere(ax3, c, zone, False, color="grey", linewidth=0.3, alpha=0.4)
                cx, cy = _circle(zone)
                ax3.plot(c[0] + cx, c[1] + cy, np.full_like(cx, c[2]), color="grey", linestyle="--",
                         linewidth=1.0)
                ox, oy = _circle(o.radius_m)
                top.fill(c[0] + ox, c[1] + oy, color="black", alpha=0.8)
                top.plot(c[0] + cx, c[1] + cy, color="grey", linestyle="--", linewidth=1.0)
                top.annotate(f"o{i + 1} (z = {c[2]:g} m)", (c[0], c[1] + zone), ha="center", va="bottom",
                             fontsize=8)
            rx, ry, rz = scene.rendezvous_m
            ax3.scatter([rx], [ry], [rz], color="red", marker="x", s=60)
            top.plot([rx], [ry], "x", color="red", markersize=9)
            handles = [
                Line2D([], [], color="black", marker="o", linestyle="", label="obstacle (radius r)"),
                Line2D([], [], color="grey", linestyle="--",
                       label=f"detection zone: d < q = {scene.safe_distance_m:g} m, {scene.zone_rule}"),
                Line2D([], [], color="red", marker="x", linestyle="", label="rendezvous point p_r"),
            ]
        for ax in (ax3, top):
            ax.set_xlabel("x (east) [m]")
            ax.set_ylabel("y (north) [m]")
        ax3.set_zlabel("z (up) [m]")
        ax3.set_zlim(bottom=0.0)
        ax3.set_aspect("equal")  # spheres look like spheres
        ax3.view_init(elev=20.0, azim=-60.0)
        top.set_aspect("equal", adjustable="datalim")
        top.grid(True, alpha=0.3)
        ax3.set_title(f"{run.label}: 3-D trajectories")
        top.set_title(f"{run.label}: top view (zones cut at the obstacle's height)")
        own, _labels = top.get_legend_handles_labels()
        top.legend(handles=[*own, *handles], fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1),
                   ncol=2)
        if run.note:
            top.text(0.01, 0.01, run.note, transform=top.transAxes, fontsize=7, va="bottom")
    fig.suptitle(f"Trajectories - {_title(runs)}")
    return fig


def distance_figure(runs: Sequence[LoadedRun]) -> Figure:
    """Distance travelled over time, UAV (top) and UGV (bottom), as the paper's Fig. 5."""
    fig = _new_figure(9.0, 7.0)
    axes = fig.subplots(2, 1, sharex=True)
    several = len(runs) > 1
    for i, run in enumerate(runs):
        colour, line = _style(run, i, several)
        for ax, track, name, own in ((axes[0], run.series.uav, "UAV", UAV_COLOUR),
                                     (axes[1], run.series.ugv, "UGV", UGV_COLOUR)):
            d = track.path_length_m()
            ax.plot(track.time_s, d, color=colour or own, linestyle=line,
                    label=f"{run.label}: {d[-1]:.3f} m")
            ax.set_ylabel(f"{name} distance travelled [m]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend()
    axes[1].set_xlabel("time [s]")
    fig.suptitle(f"Distance travelled - {_title(runs)}")
    return fig


def relative_errors_figure(runs: Sequence[LoadedRun]) -> Figure:
    """e_x and e_y = p_a - p_g over time (Fig. 6/9)."""
    fig = _new_figure(9.0, 7.0)
    axes = fig.subplots(2, 1, sharex=True)
    several = len(runs) > 1
    for i, run in enumerate(runs):
        colour, line = _style(run, i, several)
        t, ex, ey = run.series.relative_errors()
        axes[0].plot(t, ex, color=colour or "tab:purple", linestyle=line, label=run.label)
        axes[1].plot(t, ey, color=colour or "tab:brown", linestyle=line, label=run.label)
    for ax, axis in zip(axes, "xy", strict=True):
        ax.axhline(0.0, color="black", linewidth=0.6)
        ax.set_ylabel(f"e_{axis} = {axis}_a - {axis}_g [m]")
        ax.grid(True, alpha=0.3)
        ax.legend()
    axes[1].set_xlabel("time [s]")
    fig.suptitle(f"Relative position errors UAV - UGV - {_title(runs)}")
    return fig


def altitude_figure(runs: Sequence[LoadedRun]) -> Figure:
    """The UAV's altitude over time, with the descent start (from the controller's STATUSTEXT)."""
    fig = _new_figure(9.0, 4.5)
    ax = fig.subplots()
    several = len(runs) > 1
    for i, run in enumerate(runs):
        colour, line = _style(run, i, several)
        colour = colour or UAV_COLOUR
        track = run.series.uav
        ax.plot(track.time_s, track.position_m[:, 2], color=colour, linestyle=line,
                label=f"{run.label}: UAV altitude")
        start = run.series.descent_start_s
        if start is not None:
            ax.axvline(start, color=colour, linestyle=":", label=f"{run.label}: descent start, t = {start:.2f} s")
        else:
            ax.plot([], [], " ", label=f"{run.label}: descent start not in the log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("UAV altitude z [m]")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.suptitle(f"UAV altitude - {_title(runs)}")
    return fig


_EFFORT_UNITS = {"velocity": ("m²/s²", "m²/s"), "acceleration": ("m²/s⁴", "m²/s³")}


def effort_figure(runs: Sequence[LoadedRun]) -> Figure:
    """Per vehicle: u_x^2 + u_y^2 of the applied setpoint, and its integral (eq. 24) over time."""
    fig = _new_figure(12.0, 7.0)
    axes = fig.subplots(2, 2, sharex=True)
    several = len(runs) > 1
    for i, run in enumerate(runs):
        colour, line = _style(run, i, several)
        for row, (sp, name, own) in enumerate(((run.series.ugv_setpoints, "UGV", UGV_COLOUR),
                                               (run.series.uav_setpoints, "UAV", UAV_COLOUR))):
            if sp is None:
                axes[row, 0].plot([], [], " ", label=f"{run.label}: no setpoints to the {name} in the log")
                continue
            power, total = sp.effort()
            inst_unit, total_unit = _EFFORT_UNITS[sp.kind]
            axes[row, 0].plot(sp.time_s, power, color=colour or own, linestyle=line, linewidth=0.9,
                              label=run.label)
            axes[row, 1].plot(sp.time_s, total, color=colour or own, linestyle=line,
                              label=f"{run.label}: {total[-1]:.4f} {total_unit}")
            axes[row, 0].set_ylabel(f"{name} u_x² + u_y² [{inst_unit}]")
            axes[row, 1].set_ylabel(f"{name} ∫(u_x² + u_y²) dt [{total_unit}]")
            axes[row, 0].set_title(f"{name}: applied {_what(sp)}, instantaneous")
            axes[row, 1].set_title(f"{name}: cumulative effort (eq. 24)")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"Control effort - {_title(runs)}")
    return fig


def _what(sp: Setpoints) -> str:
    return "velocity setpoint u" if sp.kind == "velocity" else "acceleration setpoint u"


DRAW = {
    "trajectories": trajectories_figure,
    "distance": distance_figure,
    "relative_errors": relative_errors_figure,
    "altitude": altitude_figure,
    "effort": effort_figure,
}


# ------------------------------------------------------------------------------------------- files


def save_figure(fig: Figure, path: Path, fmt: PlotFormat) -> Path:
    """Write atomically: a figure is either complete on disk or absent."""
    tmp = path.with_name(f".{path.name}.part")
    fig.savefig(tmp, format=fmt.value, dpi=120)
    os.replace(tmp, path)
    return path


def _claim_plot_directory(out_dir: Path, files: Sequence[str]) -> None:
    """Figures may replace only figures rvz wrote: in a directory rvz marked (a run's or comparison's,
    whose plots/ it is, or one it created for --out). A new directory is created and marked; in any
    other directory a file of the same name is refused in one line."""
    if out_dir.is_symlink():
        raise PlotError(f"{out_dir}: is a symbolic link; name a real directory for the figures")
    if out_dir.is_dir():
        if is_marked(out_dir) or is_marked(out_dir.parent):
            return
        in_the_way = [name for name in files if (out_dir / name).exists()]
        if in_the_way:
            raise PlotError(f"{out_dir}: already holds {in_the_way[0]}, which rvz did not write; choose "
                            "another --out")
        return
    try:
        out_dir.mkdir(parents=True)
        if not is_marked(out_dir.parent):
            mark_directory(out_dir, "plots")
    except OSError as exc:
        raise PlotError(f"{out_dir}: cannot create the plot directory: {exc.strerror}") from None


def write_figures(runs: Sequence[LoadedRun], out_dir: Path, fmt: PlotFormat, prefix: str = "") -> list[Path]:
    _claim_plot_directory(out_dir, [f"{prefix}{name}.{fmt.value}" for name in FIGURES])
    written = []
    for name in FIGURES:
        fig = DRAW[name](runs)
        written.append(save_figure(fig, out_dir / f"{prefix}{name}.{fmt.value}", fmt))
    return written


def plot_run(source: Path, out_dir: Path | None = None,
             fmt: PlotFormat = PlotFormat.PNG) -> tuple[LoadedRun, list[Path]]:
    """The figures of one run (a run directory or a tlog); default output: `plots/` beside the tlog."""
    run = load_run(source)
    return run, write_figures([run], out_dir if out_dir is not None else run.tlog.parent / "plots", fmt)


def plot_comparison(runs: Sequence[LoadedRun], out_dir: Path, prefix: str,
                    fmt: PlotFormat = PlotFormat.PNG) -> list[Path]:
    """Several runs of one scenario in the same figures (paper Fig. 5, 6, 9)."""
    return write_figures(runs, out_dir, fmt, prefix)

"""rvz as a library: experiments, runs, comparisons, sweeps and tlogs as Python objects and pandas
DataFrames, for notebooks and scripts. Every name here is also importable from `rvzcli` itself.

    import rvzcli
    exp = rvzcli.load_experiment("experiments/scenario1.toml").replace({"consensus.k1": 0.05})
    run = rvzcli.simulate(exp, controller="consensus", out="telemetry_logs/k1-0.05")
    run.metrics.at["landing_time_s", "value"], run.timeseries["uav_z_m"]

The API sits above the engine and uses the same functions as the CLI (execute_run, the sweep planner
and backends, the comparison, pymavlink's tlog reader): a DataFrame here equals the CSV file the CLI
writes for the same run. Frames: positions and vectors of runs are in the paper frame (x east, y
north, z up, metres); `read_tlog` keeps MAVLink's NED as logged, and `ned_to_paper` converts it.
Errors in the input (a bad experiment key, an unknown controller, an existing directory) raise
`RvzError` subclasses whose message is the CLI's one-line error.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

if TYPE_CHECKING:
    from rvzcli.engine import loop

from rvzcli.config.experiment import Experiment, ExperimentError, override_text, to_toml
from rvzcli.config.experiment import load_experiment as _load_experiment_file
from rvzcli.config.scenarios import scenario_path
from rvzcli.control.choice import ControllerChoice
from rvzcli.core import frames
from rvzcli.core.errors import RvzError
from rvzcli.reporting.logread import DIALECT, TlogReader, require_usable, tlog_of
from rvzcli.reporting.tables import comparison_frame
from rvzcli.studies import run_tables
from rvzcli.studies.compare import run_comparison
from rvzcli.studies.runs import INCOMPLETE, claim_directory, execute_run
from rvzcli.studies.sweep import (
    SetSpec,
    Sweep,
    build_plan,
    choose_backend,
    grid_points,
    parse_set,
    plan_runs,
    read_sweep_frame,
    sample_points,
)

PathLike = str | os.PathLike[str]
CONTROLLERS = ("joint", "consensus")  # the paper's two; rvzcli.control.registry.names() lists every plug-in
"""The controller names `simulate`, `sweep` and the CLI's `--controller` accept."""
SCENARIOS = (1, 2)


class ApiError(RvzError, ValueError):
    """A call the API cannot carry out (unknown controller, not a run directory, ...); one line."""


__all__ = [
    "CONTROLLERS", "ApiError", "Experiment", "ExperimentError", "Run", "RvzError", "compare", "load_experiment",
    "ned_to_paper", "read_tlog", "scenario_file", "simulate", "sweep",
]


# ------------------------------------------------------------------------------------ experiments


def load_experiment(path: PathLike) -> Experiment:
    """Read and validate an experiment file (TOML, units in the key names, paper frame); raises
    ExperimentError with the CLI's one-line message. `Experiment.replace` overrides keys."""
    return _load_experiment_file(Path(path))


def _experiment(experiment: Experiment | PathLike) -> Experiment:
    return experiment if isinstance(experiment, Experiment) else load_experiment(experiment)


def _sweep_controller(name: str) -> ControllerChoice:
    """Sweeps run the paper's two controllers (their rows carry the paper's metrics)."""
    try:
        return ControllerChoice(name)
    except ValueError:
        raise ApiError(f"unknown controller {name!r} for a sweep; choose one of {', '.join(CONTROLLERS)}") from None


def _controller(name: str) -> str:
    """A controller plug-in's name ("joint", "consensus", ... or a plug-in file's path), checked."""
    from rvzcli.control import registry

    try:
        registry.get(str(name))
    except registry.ControllerError as exc:
        raise ApiError(str(exc)) from None
    return str(name)


# ------------------------------------------------------------------------------------------- runs


@dataclass(frozen=True, eq=False)
class Run:
    """One finished run.

    - `metrics`: DataFrame indexed by metric name, columns `value` (float, int or text), `unit`,
      `description`: the rows of metrics.csv (termination, landing_time_s [s], effort_* of eq. 24 in
      m^2/s (UGV) and m^2/s^3 (UAV), distances [m], clearances [m], packet counters).
    - `timeseries`: float64 DataFrame indexed by `time_s` [s of simulated time], one row per link
      tick, the columns of timeseries.csv: true positions [m] in the paper frame, e and e_r [m],
      each controller's term u and virtual force oa (UGV [m/s], UAV [m/s^2]).
    - `directory`: the run directory (run.tlog, metrics.csv, timeseries.csv, experiment.toml), or
      None for a run kept in memory (`simulate(..., out=None)`).
    """

    experiment: Experiment
    controller: str
    metrics: pd.DataFrame
    timeseries: pd.DataFrame
    directory: Path | None = None

    @property
    def termination(self) -> str:
        """Why the run ended: "landed", "time_limit", "collision" or "diverged"."""
        return str(self.metrics.at["termination", "value"])

    @property
    def tlog_path(self) -> Path | None:
        """The run's MAVLink log (read it with `read_tlog`), None for a run kept in memory."""
        return None if self.directory is None else self.directory / "run.tlog"

    def metric(self, name: str) -> Any:
        """One metric's value, e.g. `run.metric("landing_time_s")` (NaN: did not land)."""
        if name not in self.metrics.index:
            raise ApiError(f"no metric {name!r}; the run has {', '.join(self.metrics.index)}")
        return self.metrics.at[name, "value"]

    @classmethod
    def load(cls, run_dir: PathLike) -> Run:
        """Read any finished run directory back (as `rvz simulate`, `rvz compare` or `rvz serve`
        wrote it): the same DataFrames the run had in memory."""
        directory = Path(run_dir)
        if not directory.is_dir():
            raise ApiError(f"{directory}: not a directory")
        marker = directory / INCOMPLETE
        if marker.is_file():
            reason = marker.read_text(encoding="utf-8", errors="replace").strip()
            raise ApiError(f"{directory}: the run did not finish ({reason})")
        missing = [n for n in (run_tables.METRICS_FILE, run_tables.TIMESERIES_FILE, "experiment.toml")
                   if not (directory / n).is_file()]
        if missing:
            raise ApiError(f"{directory}: not an rvz run directory (no {', '.join(missing)})")
        try:
            metrics = run_tables.read_metrics_frame(directory)
            timeseries = run_tables.read_timeseries(directory)
        except (ValueError, KeyError, UnicodeDecodeError) as exc:
            raise ApiError(f"{directory}: its CSV files cannot be read ({exc})") from None
        experiment = load_experiment(directory / "experiment.toml")
        return cls(experiment, str(metrics.at["controller", "value"]), metrics, timeseries, directory)

    @classmethod
    def from_result(cls, result: loop.RunResult, directory: Path | None = None,
                    extra_rows: Sequence[run_tables.MetricRow] = ()) -> Run:
        """A Run of the engine's result, with the DataFrames its CSV files hold."""
        return cls(result.experiment, str(result.controller),
                   run_tables.metrics_frame(run_tables.metric_rows(result, extra_rows)),
                   run_tables.timeseries_frame(result.timeseries), directory)


ProgressCallback = Callable[[float, float], None]


def simulate(experiment: Experiment | PathLike, controller: str = "consensus", out: PathLike | None = None,
             *, force: bool = False, progress: ProgressCallback | None = None) -> Run:
    """Run one experiment with the named controller ("joint": eq. 13-15, "consensus": eq. 16-18).

    With `out`, the run directory is written as `rvz simulate --out` writes it (run.tlog, the CSVs,
    experiment.toml); an existing non-empty directory only with `force`. Without it the run stays
    in memory (no tlog). `progress(t_s, duration_s)` is called about once per simulated second."""
    exp = _experiment(experiment)
    choice = _controller(controller)
    directory = None if out is None else claim_directory(Path(out), force)
    return Run.from_result(_run_engine(exp, choice, directory, progress), directory)


def _run_engine(exp: Experiment, choice: str, directory: Path | None,
                progress: ProgressCallback | None) -> loop.RunResult:
    """The API's one call into the engine: into a run directory (tlog and CSVs) or in memory."""
    if directory is not None:
        return execute_run(exp, choice, directory, progress)
    from rvzcli.engine import loop  # numba: imported when a run is wanted

    return loop.simulate(exp, choice, progress=progress)


# ------------------------------------------------------------------------------ compare and sweep


def compare(scenario: int | str = "all", out: PathLike | None = None, *, force: bool = False) -> pd.DataFrame:
    """The paper's Tables I/II beside rvz (`rvz compare`): both controllers on scenario 1, 2 or
    "all". Columns scenario, metric, controller, rvz, paper, rel_diff = (rvz - paper) / paper;
    NaN where the paper gives no value. With `out`, compare.csv and the four run directories are
    kept there (as `rvz compare --out`); without, they are written to a temporary directory."""
    scenarios = _scenarios(scenario)
    if out is not None:
        return comparison_frame(run_comparison(scenarios, claim_directory(Path(out), force)).rows)
    with tempfile.TemporaryDirectory(prefix="rvz-compare-") as tmp:
        return comparison_frame(run_comparison(scenarios, Path(tmp)).rows)


def _scenarios(scenario: int | str) -> tuple[int, ...]:
    if scenario == "all":
        return SCENARIOS
    if str(scenario) in {str(s) for s in SCENARIOS}:
        return (int(scenario),)
    raise ApiError(f"unknown scenario {scenario!r}; choose 1, 2 or 'all'")


SweepValues = str | Sequence[Any] | float | int | bool
"""Values of one swept key: a `rvz sweep --set` text ("0.02:0.04:3", "paper,radius", "0.01:0.05"
uniform for sampling) or a sequence of values ([0.02, 0.03], [[5, 4, 5], [5, 4, 3]])."""


def sweep(experiment: Experiment | PathLike, parameters: Mapping[str, SweepValues], *,
          sample: int | None = None, seed: int = 0, controllers: str | Sequence[str] = "consensus",
          jobs: int | None = 1, cluster: str | None = None, out: PathLike | None = None,
          force: bool = False, keep_tlogs: bool = False) -> pd.DataFrame:
    """Many runs of one experiment (`rvz sweep`): every combination of `parameters` (dotted keys as
    `--set` takes them, e.g. {"consensus.k1": [0.02, 0.03]}), or `sample` points drawn with `seed`,
    each under every controller. Returns sweep.csv as a DataFrame: run, controller, the parameters,
    every metric of metrics.csv (landing_time_s [s], effort_* ...).

    `jobs` worker processes (1: in this process; None: one per core; a script using a pool needs
    the `if __name__ == "__main__":` guard), or a Dask scheduler `cluster="tcp://HOST:8786"`.
    With `out` the sweep directory is kept (resume it with `rvz sweep --resume`); without, it is
    written to a temporary directory and removed."""
    specs = [_set_spec(key, values) for key, values in parameters.items()]
    points = grid_points(specs) if sample is None else sample_points(specs, sample, seed)
    names = [controllers] if isinstance(controllers, str) else list(controllers)
    choices = [_sweep_controller(name) for name in names]
    if isinstance(experiment, Experiment):
        plan = plan_runs(to_toml(experiment), experiment.source, points, choices, keep_tlogs, "rvzcli.sweep")
    else:
        plan = build_plan(Path(experiment), points, choices, keep_tlogs, "rvzcli.sweep")
    if keep_tlogs and (cluster is not None or out is None):
        raise ApiError("keep_tlogs needs out= and no cluster (the runs' directories are kept under out/runs)")
    backend = choose_backend(None if cluster is not None else jobs, cluster)
    if out is not None:
        return read_sweep_frame(Sweep.start(plan, Path(out), force).run(backend).table)
    with tempfile.TemporaryDirectory(prefix="rvz-sweep-") as tmp:
        return read_sweep_frame(Sweep.start(plan, Path(tmp) / "sweep").run(backend).table)


def _set_spec(key: str, values: SweepValues) -> SetSpec:
    if isinstance(values, str):
        return parse_set(f"{key}={values}")
    items = tuple(values) if isinstance(values, Sequence) else (values,)
    if not items:
        raise ApiError(f"sweep parameter {key}: no values")
    return SetSpec(key, ",".join(override_text(v) for v in items), items)


# ------------------------------------------------------------------------------------------ tlogs

TLOG_COLUMNS = ("time_s", "unix_time_s", "src_system", "src_component")
"""The columns `read_tlog` puts before a message's fields."""


def read_tlog(path: PathLike, types: Iterable[str] | None = None) -> dict[str, pd.DataFrame]:
    """Every message of a tlog (or of a run directory's run.tlog), decoded by pymavlink (dialect
    "all"), as one DataFrame per message type. Columns: `time_s` [s since the log's first record,
    to the microsecond of the tlog's stamps; simulated time for an rvz run], `unix_time_s` [s, the
    record's stamp], `src_system`, `src_component`, then every field of the message in its MAVLink
    units and frames (LOCAL_POSITION_NED in NED: see `ned_to_paper`). `types` keeps only those
    message types (each gets a DataFrame, empty if the log has none). What could not be read is
    reported with `warnings.warn`, as `rvz inspect` reports it; a file with nothing usable raises
    TlogError."""
    wanted = None if types is None else {t.upper() for t in types}
    if wanted is not None:
        _check_types(wanted)
    reader = TlogReader(tlog_of(Path(path)))
    records: dict[str, list[tuple[Any, ...]]] = {}
    fields: dict[str, list[str]] = {}
    start: float | None = None
    for msg in reader.messages():
        stamp = msg._timestamp
        start = stamp if start is None else start
        kind = msg.get_type()
        if wanted is not None and kind not in wanted:
            continue
        names = fields.setdefault(kind, list(msg.get_fieldnames()))
        since_start_s = round((stamp - start) * 1e6) / 1e6
        records.setdefault(kind, []).append((since_start_s, stamp, msg.get_srcSystem(), msg.get_srcComponent(),
                                             *(getattr(msg, f) for f in names)))
    require_usable(reader.account)
    for problem in reader.account.problems():
        warnings.warn(f"{reader.path}: {problem}", stacklevel=2)
    for kind in wanted or ():
        fields.setdefault(kind, _dialect_fields(kind))
    return {kind: pd.DataFrame.from_records(records.get(kind, []), columns=[*TLOG_COLUMNS, *fields[kind]])
            for kind in sorted(fields)}


def _dialect() -> Any:
    from pymavlink.dialects.v20 import all as dialect  # DIALECT, the one TlogReader reads with

    return dialect


def _check_types(types: Iterable[str]) -> None:
    dialect = _dialect()
    for kind in sorted(types):
        if not hasattr(dialect, f"MAVLINK_MSG_ID_{kind}"):
            raise ApiError(f"unknown MAVLink message type {kind!r} (not in the '{DIALECT}' dialect)")


def _dialect_fields(kind: str) -> list[str]:
    dialect = _dialect()
    return list(dialect.mavlink_map[getattr(dialect, f"MAVLINK_MSG_ID_{kind}")].fieldnames)


NED_VECTORS = (("x", "y", "z"), ("vx", "vy", "vz"), ("afx", "afy", "afz"))
"""Field triples of the local NED frame (LOCAL_POSITION_NED, SET_POSITION_TARGET_LOCAL_NED, ...)."""


def ned_to_paper(frame: pd.DataFrame) -> pd.DataFrame:
    """A copy of a `read_tlog` DataFrame with every NED vector triple present (x y z, vx vy vz,
    afx afy afz) expressed in the paper frame instead: x east, y north, z up (same units; the
    conversion of `rvzcli.core.frames`). Other columns (yaw, attitude, lat/lon) are unchanged."""
    out = frame.copy()
    for triple in NED_VECTORS:
        if all(c in frame.columns for c in triple):
            east, north, up = frames.ned_to_enu(tuple(frame[c] for c in triple))  # type: ignore[arg-type]
            out[triple[0]], out[triple[1]], out[triple[2]] = east, north, up
    return out


def scenario_file(n: int) -> Path:
    """The paper's scenario `n` (1: two obstacles, Table I; 2: three, Table II) as an experiment file."""
    if n not in SCENARIOS:
        raise ApiError(f"unknown scenario {n!r}; choose 1 or 2")
    return scenario_path(n)

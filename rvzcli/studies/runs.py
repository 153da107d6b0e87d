"""Run directories: where a run's tlog, CSVs and resolved experiment go, and how a run that did not
finish is marked.

A run directory holds `run.tlog`, `metrics.csv`, `timeseries.csv` and `experiment.toml`. While a
run is in progress (and forever, if it fails or is interrupted) it also holds `INCOMPLETE`, whose
text says why; `metrics.csv` and `timeseries.csv` are written only when the run has finished.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

from rvzcli.config.experiment import Experiment, to_toml
from rvzcli.core.errors import RvzError
from rvzcli.engine.interfaces import ProgressCallback, Transport
from rvzcli.engine.results import RunResult
from rvzcli.link.tlog import TlogWriter
from rvzcli.studies.run_tables import MetricRow, read_metric_texts, write_run_tables

DEFAULT_ROOT = Path("telemetry_logs")
INCOMPLETE = "INCOMPLETE"
RUN_FILES = ("run.tlog", "metrics.csv", "timeseries.csv", "experiment.toml", INCOMPLETE)


class RunDirectoryError(RvzError):
    pass


def fresh_directory(root: Path, name: str) -> Path:
    """`root/name`, or `root/name-2`, `-3`, ... : the first that does not exist yet."""
    candidate, n = root / name, 1
    while candidate.exists():
        n += 1
        candidate = root / f"{name}-{n}"
    return candidate


def claim_directory(path: Path, force: bool) -> Path:
    """Use `path` as a run directory; an existing non-empty one only with `force`."""
    if path.exists() and not path.is_dir():
        raise RunDirectoryError(f"{path}: exists and is not a directory")
    if path.exists() and any(path.iterdir()):
        if not force:
            raise RunDirectoryError(f"{path}: already holds a run; choose another --out or pass --force")
        shutil.rmtree(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirectoryError(f"{path}: cannot create the run directory: {exc.strerror}") from None
    return path


def _fmt(value: object) -> object:
    return repr(value) if isinstance(value, float) else value


class ReportingTransport(Transport, Protocol):
    def metric_rows(self) -> list[MetricRow]:
        """Rows about the external link, appended to metrics.csv."""
        ...


def execute_run(
    exp: Experiment, choice: str, run_dir: Path,
    progress: ProgressCallback | None = None, transport: ReportingTransport | None = None,
) -> RunResult:
    """Simulate into `run_dir` (already claimed): tlog while running, CSVs when done."""
    marker = run_dir / INCOMPLETE
    marker.write_text("incomplete: the run started and has not finished\n", encoding="utf-8")
    (run_dir / "experiment.toml").write_text(to_toml(exp), encoding="utf-8")
    try:
        with TlogWriter(run_dir / "run.tlog") as tlog:
            from rvzcli.engine.loop import simulate  # numba: loaded when a run is wanted

            result = simulate(exp, choice, tlog, progress, transport)
    except BaseException as exc:  # interrupted or crashed: keep the tlog, say why in the marker
        reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"failed: {exc!r}"
        marker.write_text(f"incomplete: {reason}\n", encoding="utf-8")
        raise
    write_results(result, run_dir, transport.metric_rows() if transport is not None else ())
    marker.unlink()
    return result


def write_results(result: RunResult, run_dir: Path, extra_rows: Sequence[MetricRow] = ()) -> None:
    """timeseries.csv and metrics.csv (`extra_rows` appended to the metrics), through pandas."""
    write_run_tables(result, run_dir, extra_rows)


def read_metrics(run_dir: Path) -> dict[str, str]:
    """metrics.csv as {metric: value-as-text}."""
    return read_metric_texts(run_dir)

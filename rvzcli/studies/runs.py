"""Run directories: where a run's tlog, CSVs and resolved experiment go, and how a run that did not
finish is marked.

A run directory holds `run.tlog`, `metrics.csv`, `timeseries.csv` and `experiment.toml`. While a
run is in progress (and forever, if it fails or is interrupted) it also holds `INCOMPLETE`, whose
text says why; `metrics.csv` and `timeseries.csv` are written only when the run has finished.
"""

from __future__ import annotations

import csv
import os
import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Protocol

from rvzcli.config.experiment import Experiment, to_toml
from rvzcli.core.errors import RvzError
from rvzcli.engine.loop import (
    ProgressCallback,
    RunResult,
    Transport,
    simulate,
)
from rvzcli.link.tlog import TlogWriter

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


def _atomic_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> None:
    tmp = path.with_suffix(path.suffix + ".part")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
    os.replace(tmp, path)


def _fmt(value: object) -> object:
    return repr(value) if isinstance(value, float) else value


MetricRow = tuple[str, object, str, str]
"""(metric, value, unit, description): one extra row of metrics.csv."""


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
            result = simulate(exp, choice, tlog, progress, transport)
    except BaseException as exc:  # interrupted or crashed: keep the tlog, say why in the marker
        reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"failed: {exc!r}"
        marker.write_text(f"incomplete: {reason}\n", encoding="utf-8")
        raise
    write_results(result, run_dir, transport.metric_rows() if transport is not None else ())
    marker.unlink()
    return result


def write_results(result: RunResult, run_dir: Path, extra_rows: Sequence[MetricRow] = ()) -> None:
    _atomic_csv(run_dir / "timeseries.csv", result.columns,
                ([_fmt(v) for v in row] for row in result.timeseries))
    header_rows = [
        ("experiment", result.experiment.name, "", "experiment name"),
        ("controller", result.controller, "", "rendezvous controller"),
    ]
    metric_rows = [(m.name, _fmt(m.value), m.unit, m.description) for m in result.metrics.rows()]
    link_rows = [
        ("packets", result.packets, "", "MAVLink packets that crossed the link (all in run.tlog)"),
        ("setpoints_accepted", result.setpoints_accepted, "", "setpoints the vehicles obeyed"),
        ("setpoints_rejected", result.setpoints_rejected, "", "setpoints the vehicles refused"),
    ]
    _atomic_csv(run_dir / "metrics.csv", ("metric", "value", "unit", "description"),
                [*header_rows, *metric_rows, *link_rows, *((m, _fmt(v), u, d) for m, v, u, d in extra_rows)])


def read_metrics(run_dir: Path) -> dict[str, str]:
    """metrics.csv as {metric: value-as-text}."""
    with (run_dir / "metrics.csv").open(newline="", encoding="utf-8") as f:
        return {row["metric"]: row["value"] for row in csv.DictReader(f)}

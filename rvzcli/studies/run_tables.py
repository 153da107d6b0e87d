"""A run's two tables, metrics.csv and timeseries.csv, as pandas DataFrames: built from a finished
run, written, and read back. The Python API (`rvzcli.api.Run`) and the CLI use these same functions,
so a DataFrame in a notebook equals the CSV file on disk.

- timeseries: one row per link tick, index `time_s` [s of simulated time], the columns of
  `TIMESERIES_COLUMNS` (positions in the paper frame: x east, y north, z up, metres). Built in
  `timeseries_frame` only, so a change of layout (e.g. one row per vehicle) is made in one place.
- metrics: index `metric`, columns `value` (str, int or float), `unit`, `description`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from rvzcli.core.csvfiles import read_csv, read_csv_text, write_rows
from rvzcli.engine.results import TIMESERIES_COLUMNS, RunResult

if TYPE_CHECKING:
    import pandas as pd

METRICS_FILE = "metrics.csv"
TIMESERIES_FILE = "timeseries.csv"
METRICS_COLUMNS = ("metric", "value", "unit", "description")
# metrics whose values are text even when they look like numbers (link_peer_systems "100")
TEXT_METRICS = frozenset({"experiment", "controller", "termination", "link", "link_pacing", "link_peer_systems",
                          "termination_detail"})

MetricRow = tuple[str, object, str, str]
"""(metric, value, unit, description): one row of metrics.csv."""

_INTEGER = re.compile(r"^[-+]?\d+$")


def timeseries_frame(rows: Sequence[tuple[float, ...]], columns: Sequence[str] = TIMESERIES_COLUMNS
                     ) -> pd.DataFrame:
    """The run's per-tick rows (`RunResult.timeseries`, `RunResult.columns`: with several pairs a
    `pair` column follows time_s) as a float64 DataFrame indexed by `time_s`."""
    import numpy as np
    import pandas as pd

    data = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(columns))
    frame = pd.DataFrame(data, columns=list(columns))
    return frame.set_index("time_s")


def metric_rows(result: RunResult, extra_rows: Sequence[MetricRow] = ()) -> list[MetricRow]:
    """Every row of metrics.csv, in order: the run's names, its metrics, the link's counters, then
    `extra_rows` (an external link's report)."""
    return [
        ("experiment", result.experiment.name, "", "experiment name"),
        ("controller", result.controller, "", "rendezvous controller"),
        *((m.name, m.value, m.unit, m.description) for m in result.metrics.rows()),
        ("packets", result.packets, "", "MAVLink packets that crossed the link (all in run.tlog)"),
        ("setpoints_accepted", result.setpoints_accepted, "", "setpoints the vehicles obeyed"),
        ("setpoints_rejected", result.setpoints_rejected, "", "setpoints the vehicles refused"),
        *(result.link.rows(result.vehicles) if result.link is not None else ()),
        *((("termination_detail", result.metrics.detail or "", "",
            "why the run ended as it did, where the termination alone does not say"),)
          if result.link is not None else ()),
        *extra_rows,
    ]


def metrics_frame(rows: Sequence[MetricRow]) -> pd.DataFrame:
    """Metric rows as a DataFrame indexed by `metric`, columns value (object), unit, description."""
    import pandas as pd

    frame = pd.DataFrame({
        "metric": pd.Series([r[0] for r in rows], dtype=str),
        "value": pd.Series([r[1] for r in rows], dtype=object),
        "unit": pd.Series([r[2] for r in rows], dtype=str),
        "description": pd.Series([r[3] for r in rows], dtype=str),
    })
    return frame.set_index("metric")


def write_run_tables(result: RunResult, run_dir: Path, extra_rows: Sequence[MetricRow] = ()) -> None:
    """timeseries.csv and metrics.csv of a finished run: the bytes `write_csv` gives for
    `timeseries_frame` and `metrics_frame` (index first), written from the rows with the csv module,
    so a run does not import pandas (a test compares the two)."""
    import numpy as np

    columns = list(result.columns)
    order = [columns.index("time_s"), *(i for i, c in enumerate(columns) if c != "time_s")]  # the index first
    values = np.asarray(result.timeseries, dtype=np.float64).reshape(len(result.timeseries), len(columns))
    write_rows([columns[i] for i in order], values[:, order].tolist(), run_dir / TIMESERIES_FILE, floats=True)
    write_rows(METRICS_COLUMNS, metric_rows(result, extra_rows), run_dir / METRICS_FILE)


def read_timeseries(run_dir: Path) -> pd.DataFrame:
    """timeseries.csv as written by `write_run_tables` (float64, index `time_s`)."""
    return read_csv(run_dir / TIMESERIES_FILE, index_col="time_s").astype("float64")


def read_metric_texts(run_dir: Path) -> dict[str, str]:
    """metrics.csv as {metric: value as written}."""
    frame = read_csv_text(run_dir / METRICS_FILE)
    return dict(zip(frame["metric"], frame["value"], strict=True))


def read_metrics_frame(run_dir: Path) -> pd.DataFrame:
    """metrics.csv as `metrics_frame` builds it: each value back to the int, float or text it was."""
    frame = read_csv_text(run_dir / METRICS_FILE)
    rows = [(m, _value(m, v), u, d) for m, v, u, d in
            zip(frame["metric"], frame["value"], frame["unit"], frame["description"], strict=True)]
    return metrics_frame(rows)


def _value(metric: str, text: str) -> object:
    if metric in TEXT_METRICS:
        return text
    if _INTEGER.match(text):
        return int(text)
    try:
        value = float(text)
    except ValueError:
        return text
    return math.nan if math.isnan(value) else value

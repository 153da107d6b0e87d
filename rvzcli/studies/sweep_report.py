"""Rich tables for sweeps and for the time-effort trade-off."""

from __future__ import annotations

import math
import statistics
from collections import Counter
from collections.abc import Mapping, Sequence

from rich import box
from rich.markup import escape
from rich.table import Table

from rvzcli.studies.tradeoff import ControllerTradeoff, EffortKind, TradeoffPoint

ROWS_SHOWN = 20  # a sweep with more runs is summarised, not listed


def _number(text: str, digits: int) -> str:
    value = float(text)
    return "-" if math.isnan(value) else f"{value:.{digits}f}"


def sweep_summary(rows: Sequence[Mapping[str, str]], parameter_keys: Sequence[str]) -> Table:
    """Every run when there are few, otherwise outcomes and landing-time statistics."""
    if len(rows) <= ROWS_SHOWN:
        table = Table(title="Sweep", box=box.SIMPLE_HEAD, header_style="bold")
        for column in ("run", "controller", *parameter_keys, "outcome", "landing time [s]",
                       "effort UGV u+oa", "effort UAV u+oa"):
            text = column in ("controller", "outcome")
            table.add_column(escape(column), justify="left" if text else "right", no_wrap=text)
        for row in rows:
            table.add_row(row["run"], row["controller"], *(escape(row[k]) for k in parameter_keys),
                          row["termination"], _number(row["landing_time_s"], 2),
                          _number(row["effort_ugv_total"], 4), _number(row["effort_uav_total"], 4))
        return table
    table = Table(title=f"Sweep: {len(rows)} runs", box=box.SIMPLE_HEAD, header_style="bold")
    table.add_column("controller")
    table.add_column("runs", justify="right")
    table.add_column("outcomes")
    table.add_column(escape("landing time min / median / max [s]"), justify="right")
    for controller in sorted({r["controller"] for r in rows}):
        mine = [r for r in rows if r["controller"] == controller]
        outcomes = Counter(r["termination"] for r in mine)
        times = [float(r["landing_time_s"]) for r in mine if r["termination"] == "landed"]
        spread = (f"{min(times):.2f} / {statistics.median(times):.2f} / {max(times):.2f}" if times else "-")
        table.add_row(controller, str(len(mine)), ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())),
                      spread)
    return table


def _point_cells(p: TradeoffPoint) -> list[str]:
    return [str(p.run), escape(p.design), escape(p.poles), escape(p.gains), f"{p.landing_time_s:.2f}",
            f"{p.effort:.4f}"]


def tradeoff_tables(analysis: Sequence[ControllerTradeoff], effort: EffortKind) -> list[Table]:
    tables = []
    for t in analysis:
        table = Table(title=f"{t.controller}: Pareto front, landing time against effort ({effort.value}), "
                            f"{t.landed} of {len(t.points)} runs landed",
                      box=box.SIMPLE_HEAD, header_style="bold")
        for column in ("run", "design", "poles [1/s]", "gains", "landing [s]", "effort"):
            table.add_column(escape(column), justify="right" if column in ("run", "landing [s]", "effort") else "left")
        table.add_column("")
        base = t.base.base if t.base is not None else None
        rows = list(t.front)
        if base is not None and base not in rows:
            rows.insert(0, base)
        for p in rows:
            note = ("base, on the front" if t.base is not None and t.base.on_front else "base") if p is base else ""
            table.add_row(*_point_cells(p), note, style="bold" if p is base else "")
        tables.append(table)
    return tables


def tradeoff_findings(analysis: Sequence[ControllerTradeoff]) -> list[str]:
    lines = []
    for t in analysis:
        base = t.base
        if base is None:
            lines.append(f"{t.controller}: the base gains did not land, so they cannot be placed against the front.")
            continue
        b = base.base
        where = "on the Pareto front" if base.on_front else f"dominated by {base.dominated_by} designs"
        line = (f"{t.controller}: the base gains (run {b.run}) land at {b.landing_time_s:.2f} s with effort "
                f"{b.effort:.4f}: {where}.")
        if base.faster_at_no_more_effort is not None:
            p = base.faster_at_no_more_effort
            line += (f" At no more effort, run {p.run} lands {base.time_saving_s:.2f} s sooner "
                     f"({p.landing_time_s:.2f} s, effort {p.effort:.4f}, "
                     f"{base.time_saving_s / b.landing_time_s:.1%}).")
        if base.cheaper_at_no_more_time is not None:
            p = base.cheaper_at_no_more_time
            line += (f" Landing no later, run {p.run} needs {base.effort_saving:.4f} less effort "
                     f"({base.effort_saving / b.effort:.1%}).")
        lines.append(line)
    return lines

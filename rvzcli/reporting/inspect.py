"""`rvz inspect`: what a tlog holds, for any MAVLink tlog (not only rvz's).

The systems present (system and component id, MAV_TYPE and autopilot from their HEARTBEAT), per
component the message types with counts and mean rates, the time span, an account of the bytes that
were not read, and, for an rvz run directory (metrics.csv or INCOMPLETE beside the tlog), the run's
outcome. All of it comes from pymavlink's reader (`logread.TlogReader`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2
from rich import box
from rich.console import Group
from rich.markup import escape
from rich.table import Table

from rvzcli.reporting.logread import ReadAccount, TlogReader, plausible_time, require_usable, tlog_of
from rvzcli.studies.runs import INCOMPLETE, read_metrics


@dataclass(slots=True)
class MessageStats:
    count: int
    first_s: float | None = None  # the first and last plausible stamps [Unix s]; None: none was
    last_s: float | None = None
    timed: int = 0  # records with a plausible stamp

    @property
    def mean_rate_hz(self) -> float | None:
        """(timed - 1) messages over the time from the first to the last plausible stamp: the mean
        rate while sent."""
        if self.timed < 2 or self.first_s is None or self.last_s is None or self.last_s <= self.first_s:
            return None
        return (self.timed - 1) / (self.last_s - self.first_s)


@dataclass(slots=True)
class ComponentSummary:
    system_id: int
    component_id: int
    mav_type: int | None = None  # from the last HEARTBEAT; None: sent none
    autopilot: int | None = None
    messages: dict[str, MessageStats] = field(default_factory=dict)

    def add(self, kind: str, stamp: float | None) -> None:
        """Count one `kind` message; `stamp` [Unix s] None if its timestamp is not plausible."""
        stats = self.messages.get(kind)
        if stats is None:
            stats = self.messages[kind] = MessageStats(0)
        stats.count += 1
        if stamp is not None:
            stats.timed += 1
            stats.first_s = stamp if stats.first_s is None else stats.first_s
            stats.last_s = stamp


@dataclass(frozen=True, slots=True)
class RunOutcome:
    """The outcome of an rvz run, from the files beside its tlog."""

    complete: bool
    text: str  # the termination message, or why the run is incomplete
    experiment: str | None = None
    controller: str | None = None
    landing_time_s: float | None = None
    end_time_s: float | None = None


@dataclass(slots=True)
class LogSummary:
    account: ReadAccount
    components: list[ComponentSummary]
    start_unix_s: float | None
    end_unix_s: float | None
    outcome: RunOutcome | None

    @property
    def duration_s(self) -> float | None:
        if self.start_unix_s is None or self.end_unix_s is None:
            return None
        return self.end_unix_s - self.start_unix_s


def summarize_tlog(path: Path) -> LogSummary:
    """Read the whole log (or a run directory's run.tlog); TlogError if nothing usable was found."""
    path = tlog_of(path)
    reader = TlogReader(path)
    components: dict[tuple[int, int], ComponentSummary] = {}
    start = end = None
    for msg in reader.messages():
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        component = components.get(key)
        if component is None:
            component = components[key] = ComponentSummary(*key)
        stamp = msg._timestamp if plausible_time(msg) else None
        kind = msg.get_type()
        component.add(kind, stamp)
        if kind == "HEARTBEAT":
            component.mav_type, component.autopilot = msg.type, msg.autopilot
        if stamp is not None:
            start = stamp if start is None else min(start, stamp)
            end = stamp if end is None else max(end, stamp)
    require_usable(reader.account)
    return LogSummary(reader.account, sorted(components.values(), key=lambda c: (c.system_id, c.component_id)),
                      start, end, run_outcome(path.parent))


def run_outcome(run_dir: Path) -> RunOutcome | None:
    """The outcome of the rvz run in `run_dir`, or None if it is not an rvz run directory."""
    marker = run_dir / INCOMPLETE
    if marker.is_file():
        try:
            text = marker.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError):
            text = "incomplete (the INCOMPLETE marker cannot be read)"
        return RunOutcome(False, text)
    if not (run_dir / "metrics.csv").is_file():
        return None
    try:
        metrics = read_metrics(run_dir)
        termination = metrics["termination"]
    except (OSError, UnicodeDecodeError, KeyError, ValueError):  # ValueError: pandas cannot parse it
        return RunOutcome(True, "finished, but metrics.csv cannot be read")
    return RunOutcome(True, termination, metrics.get("experiment"), metrics.get("controller"),
                      _float(metrics.get("landing_time_s")), _float(metrics.get("end_time_s")))


def _float(text: str | None) -> float | None:
    try:
        value = float(text) if text is not None else None
    except ValueError:
        return None
    return None if value is None or value != value else value  # NaN: did not happen


def enum_name(enum: str, value: int | None) -> str | None:
    if value is None:
        return None
    entry = mavlink2.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else None


def _iso(stamp: float | None) -> str | None:
    if stamp is None:
        return None
    try:
        return datetime.fromtimestamp(stamp, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    except (ValueError, OverflowError, OSError):  # outside what a date can hold
        return None


def summary_to_json(summary: LogSummary) -> dict[str, Any]:
    a = summary.account
    o = summary.outcome
    return {
        "file": str(a.path),
        "read": {
            "size_bytes": a.size_bytes, "records": a.messages, "record_bytes": a.message_bytes,
            "skipped": [{"offset": s.offset, "length": s.length} for s in a.skipped],
            "truncated_bytes": a.truncated_bytes,
            "unknown_message_ids": {str(k): v for k, v in sorted(a.unknown_ids.items())},
            "implausible_timestamps": [{"offset": i.offset, "stamp_s": i.stamp_s, "reason": i.reason}
                                       for i in a.implausible[:1000]],
            "problems": a.problems(),
        },
        "time_span": {"start_unix_s": summary.start_unix_s, "end_unix_s": summary.end_unix_s,
                      "start_utc": _iso(summary.start_unix_s), "end_utc": _iso(summary.end_unix_s),
                      "duration_s": summary.duration_s},
        "systems": [
            {
                "system_id": c.system_id, "component_id": c.component_id,
                "component_name": enum_name("MAV_COMPONENT", c.component_id),
                "mav_type": c.mav_type, "mav_type_name": enum_name("MAV_TYPE", c.mav_type),
                "autopilot": c.autopilot, "autopilot_name": enum_name("MAV_AUTOPILOT", c.autopilot),
                "messages": [{"type": k, "count": s.count, "mean_rate_hz": s.mean_rate_hz}
                             for k, s in sorted(c.messages.items())],
            }
            for c in summary.components
        ],
        "run": None if o is None else {
            "complete": o.complete, "outcome": o.text, "experiment": o.experiment,
            "controller": o.controller, "landing_time_s": o.landing_time_s, "end_time_s": o.end_time_s,
        },
    }


def _short(name: str | None, prefix: str) -> str:
    return name.removeprefix(prefix) if name else "?"


def outcome_text(o: RunOutcome) -> str:
    if not o.complete:
        return o.text
    text = f"finished: {o.text}"
    if o.landing_time_s is not None:
        text += f" at {o.landing_time_s:.2f} s"
    elif o.end_time_s is not None:
        text += f", ended at {o.end_time_s:.2f} s"
    if o.experiment or o.controller:
        text += f" ({o.experiment}, {o.controller} controller)"
    return text


def _span_line(summary: LogSummary) -> str:
    if summary.duration_s is None:
        return "time span: unknown (no record carries a plausible timestamp)"
    return f"time span: {_iso(summary.start_unix_s)} .. {_iso(summary.end_unix_s)} ({summary.duration_s:.2f} s)"


def summary_renderable(summary: LogSummary) -> Group:
    """Rich output: the file, what was read, the time span, the run; then a table per component."""
    a = summary.account
    lines = [f"[bold]{escape(str(a.path))}[/]", f"read:      {escape(a.summary())}",
             _span_line(summary)]
    if summary.outcome is not None:
        lines.append(f"rvz run:   {escape(outcome_text(summary.outcome))}")
    parts: list[Any] = ["\n".join(lines)]
    for c in summary.components:
        kind = (f"{_short(enum_name('MAV_TYPE', c.mav_type), 'MAV_TYPE_')} (MAV_TYPE {c.mav_type}), autopilot "
                f"{_short(enum_name('MAV_AUTOPILOT', c.autopilot), 'MAV_AUTOPILOT_')}"
                if c.mav_type is not None else "no HEARTBEAT")
        comp = _short(enum_name("MAV_COMPONENT", c.component_id), "MAV_COMP_ID_")
        parts.append(f"\n[bold]system {c.system_id}[/], component {c.component_id} ({comp}): {kind}")
        table = Table(box=box.SIMPLE_HEAD, pad_edge=False)
        table.add_column("message")
        table.add_column("count", justify="right")
        table.add_column("mean rate [Hz]", justify="right")
        for name, stats in sorted(c.messages.items()):
            rate = stats.mean_rate_hz
            table.add_row(name, str(stats.count), "-" if rate is None else f"{rate:.2f}")
        parts.append(table)
    return Group(*parts)

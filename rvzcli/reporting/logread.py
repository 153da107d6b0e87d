"""Reading a tlog with pymavlink's own reader, `mavutil.mavlogfile`, and accounting for every byte.

mavutil skips what it cannot decode (robust parsing) and says little about it; rvz needs to tell a
user exactly what was read and what was not. So each decoded record's place in the file is worked
out from the reader's file position: whatever lies between two records was skipped, and whatever
follows the last one is an unfinished record (a truncated file).

mavutil keeps its protocol version and dialect in process-wide state: reading a MAVLink 2 log sets
the environment variable MAVLINK20 and swaps `mavutil.mavlink`. `mavutil_reading_state()` sets both
for the read (MAVLink 2, whose parser also reads MAVLink 1 packets) and restores them afterwards, so
nothing else in the process notices. (rvz's own link imports the v2 dialect module directly.)
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from rvzcli.core.errors import RvzError

DIALECT = "all"  # every message definition pymavlink ships, so any vehicle's log decodes
TIMESTAMP_BYTES = 8
# A tlog stamps records with microseconds since the Unix epoch; outside these years a "timestamp"
# is more likely 8 bytes of something else.
PLAUSIBLE_UNIX_S = (315_532_800.0, 4_102_444_800.0)  # 1980-01-01 .. 2100-01-01


class TlogError(RvzError):
    """A tlog that cannot be opened, or in which nothing usable was found."""


@dataclass(frozen=True, slots=True)
class SkippedBytes:
    offset: int
    length: int


@dataclass(slots=True)
class ReadAccount:
    """What reading a file found: decoded records, and every byte that was not one."""

    path: Path
    size_bytes: int
    messages: int = 0  # records that decoded to a known message with a valid CRC
    message_bytes: int = 0  # their bytes, timestamps included
    skipped: list[SkippedBytes] = field(default_factory=list)  # stretches between records
    truncated_bytes: int = 0  # after the last whole record: an unfinished one
    unknown_ids: Counter[int] = field(default_factory=Counter)  # ids the dialect lacks (no CRC check)
    implausible_timestamps: int = 0
    out_of_order_timestamps: int = 0
    finished: bool = False  # the whole file was read

    @property
    def usable(self) -> bool:
        return self.messages > 0

    @property
    def skipped_bytes(self) -> int:
        return sum(s.length for s in self.skipped)

    def problems(self) -> list[str]:
        """One line per thing that was not read cleanly (empty for a clean log)."""
        out = []
        if self.size_bytes == 0:
            return ["the file is empty (0 bytes)"]
        if not self.usable:
            out.append(f"no MAVLink record found in {self.size_bytes} bytes: this is not a tlog "
                       "(8-byte big-endian microsecond timestamp + MAVLink packet, repeated)")
        if self.skipped and self.usable:
            first = self.skipped[0]
            out.append(f"{self.skipped_bytes} bytes in {len(self.skipped)} stretch(es) between records "
                       f"did not decode and were skipped (first at byte {first.offset}, "
                       f"{first.length} bytes)")
        if self.truncated_bytes and self.usable:
            out.append(f"the file ends inside a record: its last {self.truncated_bytes} bytes are an "
                       "unfinished record (truncated file?) and were not read")
        if self.unknown_ids:
            ids = ", ".join(str(i) for i in sorted(self.unknown_ids)[:5])
            out.append(f"{sum(self.unknown_ids.values())} packet(s) with message ids the '{DIALECT}' "
                       f"dialect does not define ({ids}) were not counted: their CRC cannot be checked "
                       "(bytes that look like a packet, or a private dialect)")
        if self.implausible_timestamps:
            out.append(f"{self.implausible_timestamps} record(s) carry timestamps outside 1980-2100")
        if self.out_of_order_timestamps:
            out.append(f"{self.out_of_order_timestamps} record(s) are stamped earlier than the record before")
        return out

    def summary(self) -> str:
        return (f"{self.size_bytes} bytes: {self.messages} MAVLink records read ({self.message_bytes} bytes), "
                f"{self.skipped_bytes + self.truncated_bytes} bytes not read")


@contextmanager
def mavutil_reading_state() -> Iterator[None]:
    """Set mavutil's process-wide protocol and dialect for reading any tlog; restore them after."""
    with mavutil_state(mavlink2=True, dialect=DIALECT):
        yield


@contextmanager
def mavutil_state(mavlink2: bool, dialect: str) -> Iterator[None]:
    """mavutil's process-wide protocol (env MAVLINK20) and dialect set as given, restored afterwards."""
    saved_env = os.environ.get("MAVLINK20")
    saved_module, saved_dialect = mavutil.mavlink, mavutil.current_dialect
    if mavlink2:
        os.environ["MAVLINK20"] = "1"
    else:
        os.environ.pop("MAVLINK20", None)
    mavutil.set_dialect(dialect)
    try:
        yield
    finally:
        if saved_env is None:
            os.environ.pop("MAVLINK20", None)
        else:
            os.environ["MAVLINK20"] = saved_env
        mavutil.mavlink, mavutil.current_dialect = saved_module, saved_dialect


def _check_readable(path: Path) -> int:
    try:
        if path.is_dir():
            raise TlogError(f"{path}: is a directory, not a tlog")
        size = path.stat().st_size
        with path.open("rb"):
            pass
    except FileNotFoundError:
        raise TlogError(f"{path}: no such file") from None
    except OSError as exc:
        raise TlogError(f"{path}: cannot read: {exc.strerror}") from None
    return size


class TlogReader:
    """Iterate a tlog's decoded messages (pymavlink objects, `_timestamp` in Unix seconds); the
    account of what was and was not read is complete once the iteration has ended."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.account = ReadAccount(path, _check_readable(path))

    def messages(self) -> Iterator[Any]:
        account = self.account
        with mavutil_reading_state():
            log = mavutil.mavlogfile(str(self.path), robust_parsing=True)
            try:
                yield from self._records(log, account)
            finally:
                log.close()

    @staticmethod
    def _records(log: Any, account: ReadAccount) -> Iterator[Any]:
        previous_end = 0
        last_stamp = None
        while True:
            msg = log.recv_msg()
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            if kind.startswith("UNKNOWN_"):
                account.unknown_ids[int(kind.removeprefix("UNKNOWN_"))] += 1
                continue
            end = log.f.tell() - log.mav.buf_len()
            length = len(msg.get_msgbuf()) + TIMESTAMP_BYTES
            start = end - length
            if start > previous_end:
                account.skipped.append(SkippedBytes(previous_end, start - previous_end))
            previous_end = end
            account.messages += 1
            account.message_bytes += length
            stamp = msg._timestamp
            if not PLAUSIBLE_UNIX_S[0] <= stamp <= PLAUSIBLE_UNIX_S[1]:
                account.implausible_timestamps += 1
            if last_stamp is not None and stamp < last_stamp:
                account.out_of_order_timestamps += 1
            last_stamp = stamp
            yield msg
        account.truncated_bytes = account.size_bytes - previous_end
        account.finished = True


def tlog_of(source: Path) -> Path:
    """A run directory's run.tlog, or the path itself."""
    if source.is_dir() and (source / "run.tlog").is_file():
        return source / "run.tlog"
    return source


def raw_packet_count(path: Path, limit: int = 1000) -> int:
    """How many MAVLink packets (up to `limit`) the file holds when read as a raw stream, without
    tlog timestamps: tells a capture of a serial or UDP link apart from a file that is no MAVLink."""
    count = 0
    with mavutil_reading_state():
        log = mavutil.mavlogfile(str(path), robust_parsing=True, notimestamps=True)
        try:
            while count < limit and (msg := log.recv_msg()) is not None:
                kind = msg.get_type()
                count += kind != "BAD_DATA" and not kind.startswith("UNKNOWN_")
        finally:
            log.close()
    return count


def require_usable(account: ReadAccount) -> None:
    """Raise TlogError (one line: what was read, what was not) if the file held nothing usable."""
    if account.usable:
        return
    if account.size_bytes == 0:
        raise TlogError(f"{account.path}: the file is empty (0 bytes): nothing to read")
    message = f"{account.path}: {account.problems()[0]}; {account.summary()}"
    raw = raw_packet_count(account.path)
    if raw:
        message += (f"; read without timestamps it holds {raw}{'+' if raw >= 1000 else ''} MAVLink packets: a raw "
                    "capture of a link, not a tlog (record it with mavutil's logfile or MAVProxy --master ... "
                    "--logfile to get one)")
    raise TlogError(message)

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

import mmap
import os
import stat
import struct
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fastcrc.crc16 import mcrf4xx
from pymavlink import mavutil

from rvzcli.core.errors import RvzError

DIALECT = "all"  # every message definition pymavlink ships, so any vehicle's log decodes
TIMESTAMP_BYTES = 8
# A tlog stamps records with microseconds since the Unix epoch; outside these years a "timestamp"
# is more likely 8 bytes of something else.
PLAUSIBLE_UNIX_S = (946_684_800.0, 4_102_444_800.0)  # 2000-01-01 .. 2100-01-01
MAX_STEP_S = 86_400.0  # a record stamped more than a day from its neighbour is not timing
REANCHOR_RECORDS = 3  # this many consecutive records agreeing with each other start a new time line
_SIGNED = 0x01


class TlogError(RvzError):
    """A tlog that cannot be opened, or in which nothing usable was found."""


@dataclass(frozen=True, slots=True)
class SkippedBytes:
    offset: int
    length: int


@dataclass(frozen=True, slots=True)
class ImplausibleStamp:
    offset: int  # the record's first byte
    stamp_s: float  # what its 8 bytes say, in Unix seconds
    reason: str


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
    implausible: list[ImplausibleStamp] = field(default_factory=list)  # skipped for timing
    timed: int = 0  # records whose timestamp is plausible (`StampJudge`)
    finished: bool = False  # the whole file was read

    @property
    def usable(self) -> bool:
        """At least one record decoded and carries a plausible timestamp (random bytes before a
        packet, as in a raw capture, are not a tlog's timestamp)."""
        return self.timed > 0

    @property
    def skipped_bytes(self) -> int:
        return sum(s.length for s in self.skipped)

    def problems(self) -> list[str]:
        """One line per thing that was not read cleanly (empty for a clean log)."""
        out = []
        if self.size_bytes == 0:
            return ["the file is empty (0 bytes)"]
        if not self.usable:
            which = " with a plausible timestamp" if self.messages else ""
            out.append(f"no MAVLink record found{which} in {self.size_bytes} bytes: this is not a tlog "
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
        if self.implausible:
            first = self.implausible[0]
            out.append(f"{len(self.implausible)} record(s) carry implausible timestamps, not used for timing "
                       f"(first at byte {first.offset}: {first.reason})")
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


def check_readable(path: Path) -> int:
    """The size of `path` if it is a regular file that can be opened; TlogError otherwise (a FIFO or
    a device is refused before it is opened, so reading never blocks)."""
    try:
        info = path.stat()
        if stat.S_ISDIR(info.st_mode):
            raise TlogError(f"{path}: is a directory, not a tlog")
        if not stat.S_ISREG(info.st_mode):
            raise TlogError(f"{path}: not a regular file (a pipe, socket or device); rvz reads tlogs from files")
        with path.open("rb"):
            pass
    except FileNotFoundError:
        raise TlogError(f"{path}: no such file") from None
    except OSError as exc:
        raise TlogError(f"{path}: cannot read: {exc.strerror}") from None
    return info.st_size


class StampJudge:
    """Which record timestamps are timing: from 2000 to 2100, and at most a day after the previous
    timing record (never earlier). Before any is known, a stamp is timing if the next record's is
    0 to 1 day after it. REANCHOR_RECORDS consecutive non-timing stamps that agree with each other
    start a new time line (a log that really jumps)."""

    def __init__(self) -> None:
        self.last: float | None = None
        self._run: list[float] = []

    def judge(self, stamp: float, next_stamp: float | None) -> str | None:
        """None if `stamp` is timing, else why not."""
        reason = self._reason(stamp, next_stamp)
        if reason is None:
            self.last, self._run = stamp, []
            return None
        if PLAUSIBLE_UNIX_S[0] <= stamp <= PLAUSIBLE_UNIX_S[1]:
            agrees = bool(self._run) and 0.0 <= stamp - self._run[-1] <= MAX_STEP_S
            self._run = [*self._run, stamp] if agrees else [stamp]
            if len(self._run) >= REANCHOR_RECORDS:
                self.last, self._run = stamp, []
        return reason

    def _reason(self, stamp: float, next_stamp: float | None) -> str | None:
        if not PLAUSIBLE_UNIX_S[0] <= stamp <= PLAUSIBLE_UNIX_S[1]:
            return f"{_stamp_text(stamp)} is outside 2000-2100"
        if self.last is None:
            if next_stamp is None or 0.0 <= next_stamp - stamp <= MAX_STEP_S:
                return None
            return f"{_stamp_text(stamp)} is more than a day from the next record's"
        if stamp < self.last:
            return f"{_stamp_text(stamp)} goes back {self.last - stamp:.6g} s"
        if stamp - self.last > MAX_STEP_S:
            return f"{_stamp_text(stamp)} jumps {stamp - self.last:.6g} s ahead"
        return None


def _stamp_text(stamp: float) -> str:
    return f"stamp {stamp:.6g} s"


def plausible_time(msg: Any) -> bool:
    """Whether a message from `TlogReader.messages` carries a timing stamp (see `StampJudge`)."""
    return bool(getattr(msg, "_rvz_time_ok", True))


class _Resync:
    """After garbage, where the next record may start: the next place whose byte 8 is a MAVLink
    magic byte and whose header (flags, a known message id, a length it allows) and CRC make a whole
    packet. The headers are screened with numpy over a memory map, a growing window at a time, and
    only the survivors get a CRC check in Python: garbage costs about what records cost."""

    FIRST_WINDOW = 4096
    LAST_WINDOW = 1 << 20

    def __init__(self, path: Path, size: int, dialect: Any) -> None:
        self.size = size
        self.dialect = dialect
        self._file = path.open("rb")
        self.data: mmap.mmap | bytes = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
        self.array = np.frombuffer(self.data, dtype=np.uint8)
        ids = sorted(dialect.mavlink_map)
        self._ids = np.array(ids, dtype=np.int64)
        self._max_length = np.array([dialect.mavlink_map[i].unpacker.size for i in ids], dtype=np.int64)
        self._max_length_v1 = np.full(256, -1, dtype=np.int64)
        small = self._ids < 256
        self._max_length_v1[self._ids[small]] = self._max_length[small]

    def close(self) -> None:
        del self.array  # the memory map cannot close while numpy holds a view of it
        if isinstance(self.data, mmap.mmap):
            self.data.close()
        self._file.close()

    def next_record(self, start: int) -> int:
        """The first record start >= `start` that holds a whole, CRC-valid packet; the file size if none."""
        position, window = start + TIMESTAMP_BYTES, self.FIRST_WINDOW
        while position < self.size:
            stop = min(position + window, self.size)
            for magic_at in self._screened(position, stop):
                if self._valid_packet(int(magic_at)):
                    return int(magic_at) - TIMESTAMP_BYTES
            position, window = stop, min(2 * window, self.LAST_WINDOW)
        return self.size

    def _screened(self, lo: int, hi: int) -> np.ndarray:
        """Positions in [lo, hi) where a packet header of a known message can start."""
        segment = np.concatenate((self.array[lo:min(hi + 10, self.size)], np.zeros(10, dtype=np.uint8)))
        head = segment[:hi - lo]
        at = np.flatnonzero((head == 0xFD) | (head == 0xFE))
        if at.size == 0:
            return at
        length = segment[at + 1].astype(np.int64)
        v2 = segment[at] == 0xFD
        msg_id = np.where(v2, segment[at + 7].astype(np.int64) | segment[at + 8].astype(np.int64) << 8
                          | segment[at + 9].astype(np.int64) << 16, segment[at + 5].astype(np.int64))
        index = np.clip(np.searchsorted(self._ids, msg_id), 0, len(self._ids) - 1)
        max_v2 = np.where(self._ids[index] == msg_id, self._max_length[index], -1)
        max_v1 = self._max_length_v1[np.clip(msg_id, 0, 255)]
        ok = np.where(v2, ((segment[at + 2] & ~np.uint8(_SIGNED)) == 0) & (length <= max_v2), length <= max_v1)
        return at[ok] + lo

    def _valid_packet(self, i: int) -> bool:
        data, mav = self.data, self.dialect
        if data[i] == 0xFD:
            if i + 10 > self.size or data[i + 2] & ~_SIGNED:
                return False
            length, msg_id, header = data[i + 1], int.from_bytes(data[i + 7:i + 10], "little"), 10
            total = header + length + 2 + (13 if data[i + 2] & _SIGNED else 0)
        else:
            if i + 6 > self.size:
                return False
            length, msg_id, header = data[i + 1], data[i + 5], 6
            total = header + length + 2
        kind = mav.mavlink_map.get(msg_id)
        if kind is None or i + total > self.size or length > kind.unpacker.size:
            return False
        crc = mcrf4xx(bytes(data[i + 1:i + header + length]) + bytes((kind.crc_extra,)))
        return crc == int.from_bytes(data[i + header + length:i + header + length + 2], "little")


class TlogReader:
    """Iterate a tlog's decoded messages (pymavlink objects, `_timestamp` in Unix seconds); the
    account of what was and was not read is complete once the iteration has ended."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.account = ReadAccount(path, check_readable(path))

    def messages(self) -> Iterator[Any]:
        account = self.account
        with mavutil_reading_state():
            log = mavutil.mavlogfile(str(self.path), robust_parsing=True)
            log.scan_timestamp = lambda tbuf: struct.unpack(">Q", tbuf)[0] * 1.0e-6  # resync is ours
            resync = _Resync(self.path, account.size_bytes, mavutil.mavlink)
            try:
                yield from self._judged(self._records(log, account, resync), account)
            finally:
                resync.close()
                log.close()

    @staticmethod
    def _judged(records: Iterator[tuple[Any, int]], account: ReadAccount) -> Iterator[Any]:
        """Each message with `_rvz_time_ok` set (one record of look-ahead), implausible stamps noted."""
        judge = StampJudge()
        held: tuple[Any, int] | None = None
        for record in records:
            if held is not None:
                yield _settle(judge, held, record[0]._timestamp, account)
            held = record
        if held is not None:
            yield _settle(judge, held, None, account)

    @staticmethod
    def _records(log: Any, account: ReadAccount, resync: _Resync) -> Iterator[tuple[Any, int]]:
        previous_end = 0
        while True:
            attempt = log.f.tell() - log.mav.buf_len()
            msg = log.recv_msg()
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
                if kind.startswith("UNKNOWN_"):
                    account.unknown_ids[int(kind.removeprefix("UNKNOWN_"))] += 1
                _restart(log, resync.next_record(attempt + 1))
                continue
            end = log.f.tell() - log.mav.buf_len()
            length = len(msg.get_msgbuf()) + TIMESTAMP_BYTES
            start = end - length
            if start > previous_end:
                account.skipped.append(SkippedBytes(previous_end, start - previous_end))
            previous_end = end
            account.messages += 1
            account.message_bytes += length
            yield msg, start
        account.truncated_bytes = account.size_bytes - previous_end
        account.finished = True


def _settle(judge: StampJudge, record: tuple[Any, int], next_stamp: float | None, account: ReadAccount) -> Any:
    msg, offset = record
    reason = judge.judge(msg._timestamp, next_stamp)
    msg._rvz_time_ok = reason is None
    account.timed += reason is None
    if reason is not None:
        account.implausible.append(ImplausibleStamp(offset, msg._timestamp, reason))
    return msg


def _restart(log: Any, position: int) -> None:
    """Point mavutil's reader at `position` with an empty parser (the start of a record)."""
    log.f.seek(position)
    log.mav.buf = bytearray()
    log.mav.buf_index = 0
    log.mav.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2
    log.mav.have_prefix_error = False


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

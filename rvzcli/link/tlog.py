"""The .tlog format: each record is an 8-byte big-endian timestamp in microseconds since the Unix
epoch followed by one raw MAVLink packet. mavutil reads the two lowest timestamp bits as a link id,
so they are always written as 0."""

from __future__ import annotations

import struct
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

_STAMP = struct.Struct(">Q")


def tlog_timestamp_us(epoch_us: int, time_s: float) -> int:
    """Timestamp for simulated time `time_s`, rounded down to a multiple of 4 us (link id 0)."""
    return (epoch_us + round(time_s * 1e6)) & ~0b11


class TlogWriter:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: BinaryIO = path.open("wb")
        self.records = 0

    def write(self, timestamp_us: int, packet: bytes) -> None:
        self._file.write(_STAMP.pack(timestamp_us) + packet)
        self.records += 1

    def write_records(self, records: bytes | memoryview, count: int) -> None:
        """Append `count` records already laid out as above (stamp, packet), as one write."""
        self._file.write(records)
        self.records += count

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

"""STUB (the lead's placeholder until the wire helper's codec lands): table-driven MAVLink 2 codec
derived from pymavlink's message classes. Same API as the real one."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mavlink2

TYPES = ("uint8_t", "int8_t", "uint16_t", "int16_t", "uint32_t", "int32_t", "uint64_t", "int64_t", "float",
         "double", "char")
SIZES = (1, 1, 2, 2, 4, 4, 8, 8, 4, 8, 1)
U8, I8, U16, I16, U32, I32, U64, I64, F32, F64, CHAR = range(11)


@dataclass(frozen=True)
class MessageLayout:
    name: str
    msgid: int
    crc_extra: int
    payload_length: int
    n_values: int
    header: np.ndarray
    table: np.ndarray
    names: tuple[str, ...]
    starts: tuple[int, ...]

    def index(self, name: str) -> int:
        return self.starts[self.names.index(name)]


@functools.cache
def layout(cls: type) -> MessageLayout:
    names, types, lengths = cls.fieldnames, cls.fieldtypes, cls.array_lengths
    starts, k = [], 0
    for n in lengths:
        starts.append(k)
        k += max(1, n)
    wire_offsets, off = {}, 0
    for wname in cls.ordered_fieldnames:
        i = names.index(wname)
        wire_offsets[wname] = off
        off += SIZES[TYPES.index(types[i])] * max(1, lengths[i])
    rows = []
    for wname in cls.ordered_fieldnames:
        i = names.index(wname)
        rows.append((starts[i], wire_offsets[wname], TYPES.index(types[i]), max(1, lengths[i])))
    header = np.array([cls.id, cls.crc_extra, off, k], np.int64)
    return MessageLayout(cls.msgname if hasattr(cls, "msgname") else cls.name, cls.id, cls.crc_extra, off, k,
                         header, np.array(rows, np.int64).reshape(len(rows), 4), tuple(names), tuple(starts))


def layout_by_name(name: str) -> MessageLayout:
    return layout(mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")])


def _crc_table() -> np.ndarray:
    table = np.zeros(256, np.int64)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table[byte] = crc
    return table


CRC_TABLE = _crc_table()
LIMITS = np.array([[0, 255], [-128, 127], [0, 65535], [-32768, 32767], [0, 4294967295], [-2147483648, 2147483647],
                   [0, 2 ** 53], [-(2 ** 53), 2 ** 53], [0, 0], [0, 0], [0, 255]], np.float64)


@njit(cache=True)
def _crc(pkt, end, crc_extra):  # type: ignore[no-untyped-def]
    crc = 0xFFFF
    for i in range(1, end):
        crc = (crc >> 8) ^ CRC_TABLE[(crc ^ int(pkt[i])) & 0xFF]
    return (crc >> 8) ^ CRC_TABLE[(crc ^ crc_extra) & 0xFF]


@njit(cache=True)
def encode(header, table, values, sysid, compid, seq, out):  # type: ignore[no-untyped-def]
    plen_full = header[2]
    for i in range(plen_full):
        out[10 + i] = 0
    f = np.empty(1, np.float32)
    fb = f.view(np.uint32)
    d = np.empty(1, np.float64)
    db = d.view(np.int64)
    for r in range(table.shape[0]):
        vi, off, code, count = table[r, 0], table[r, 1], table[r, 2], table[r, 3]
        size = 1
        if code == 2 or code == 3:
            size = 2
        elif code == 4 or code == 5 or code == 8:
            size = 4
        elif code == 6 or code == 7 or code == 9:
            size = 8
        for j in range(count):
            v = values[vi + j]
            o = 10 + off + j * size
            if code == 8:
                f[0] = v
                if math.isinf(f[0]) and not math.isinf(v):
                    return -1
                bits = int(fb[0])
            elif code == 9:
                d[0] = v
                bits = int(db[0])
            else:
                if not math.isfinite(v) or v != math.floor(v) or v < LIMITS[code, 0] or v > LIMITS[code, 1]:
                    return -1
                bits = int(v)
                if bits < 0:
                    bits += 1 << (8 * size)
            for b in range(size):
                out[o + b] = (bits >> (8 * b)) & 0xFF
    plen = plen_full
    while plen > 1 and out[10 + plen - 1] == 0:
        plen -= 1
    msgid = header[0]
    out[0] = 0xFD
    out[1] = plen
    out[2] = 0
    out[3] = 0
    out[4] = seq
    out[5] = sysid
    out[6] = compid
    out[7] = msgid & 0xFF
    out[8] = (msgid >> 8) & 0xFF
    out[9] = (msgid >> 16) & 0xFF
    end = 10 + plen
    crc = _crc(out, end, header[1])
    out[end] = crc & 0xFF
    out[end + 1] = crc >> 8
    return end + 2


@njit(cache=True)
def decode(header, table, pkt, n, values):  # type: ignore[no-untyped-def]
    if n < 13 or pkt[0] != 0xFD:
        return -1
    flags = int(pkt[2])
    if flags & ~1:
        return -2
    plen = int(pkt[1])
    expect = 10 + plen + 2 + (13 if flags & 1 else 0)
    if n != expect:
        return -3
    msgid = int(pkt[7]) | int(pkt[8]) << 8 | int(pkt[9]) << 16
    if msgid != header[0]:
        return -4
    if plen > header[2]:
        return -5
    crc = _crc(pkt, 10 + plen, header[1])
    if (int(pkt[10 + plen]) | int(pkt[11 + plen]) << 8) != crc:
        return -6
    buf = np.zeros(header[2], np.uint8)
    for i in range(plen):
        buf[i] = pkt[10 + i]
    f = np.empty(1, np.float32)
    fb = f.view(np.uint32)
    d = np.empty(1, np.float64)
    db = d.view(np.int64)
    for r in range(table.shape[0]):
        vi, off, code, count = table[r, 0], table[r, 1], table[r, 2], table[r, 3]
        size = 1
        if code == 2 or code == 3:
            size = 2
        elif code == 4 or code == 5 or code == 8:
            size = 4
        elif code == 6 or code == 7 or code == 9:
            size = 8
        for j in range(count):
            o = off + j * size
            bits = 0
            for b in range(size):
                bits |= int(buf[o + b]) << (8 * b)
            if code == 8:
                fb[0] = bits
                values[vi + j] = float(f[0])
            elif code == 9:
                db[0] = bits
                values[vi + j] = d[0]
            else:
                if (code == 1 or code == 3 or code == 5 or code == 7) and bits >= (1 << (8 * size - 1)):
                    bits -= 1 << (8 * size)
                values[vi + j] = float(bits)
    return 1 if flags & 1 else 0


@njit(cache=True)
def message_id(pkt, n):  # type: ignore[no-untyped-def]
    if n >= 10 and pkt[0] == 0xFD:
        return int(pkt[7]) | int(pkt[8]) << 8 | int(pkt[9]) << 16
    if n >= 6 and pkt[0] == 0xFE:
        return int(pkt[5])
    return -1

"""One table-driven MAVLink 2 codec, compiled with numba, for every message of pymavlink's common dialect.

Derived from pymavlink at import (`pymavlink.dialects.v20.common`), nothing copied by hand: each
message's id (`C.id`), CRC_EXTRA (`C.crc_extra`), full payload length (`C.unpacker.size`), its fields
in wire order (`C.ordered_fieldnames`, `C.array_lengths`), their types (`C.fieldtypes`, given in
argument order) and the argument order of `*_encode` (`C.fieldnames`). `layout()` checks what it
derives against pymavlink's own struct format (`C.unpacker.format`: the same type letters, array
counts and order) and its size, and refuses a message whose layout it cannot reproduce.

A layout is two int64 arrays that compiled code takes: `header` = [msgid, crc_extra, payload_length,
n_values] and `table`, one row per field in wire order: [value_index, wire_offset (bytes from the
payload's start), type_code, count (1 for a scalar)]. A message's values are one float64 array in
pymavlink's ARGUMENT order, `count` consecutive entries for an array field: LOCAL_POSITION_NED is
[time_boot_ms, x, y, z, vx, vy, vz]. Char arrays hold byte codes 0..255 (a 50-char STATUSTEXT text
is 50 values). 64-bit integers travel through float64, so they are exact up to 2**53 (beyond that,
any integral float64 below the type's limit is encoded exactly, and decoding rounds to nearest).

`encode` gives the bytes pymavlink's `message.pack(mav)` gives (MAVLink 2, flags 0, no signature,
trailing zero payload bytes dropped keeping one, CRC-16/MCRF4XX over header and payload then
CRC_EXTRA, the sender's sequence number), or REFUSED (-1) where pymavlink raises: a finite value
that overflows float32, an integer field given a non-finite, non-integral or out-of-range value,
or a sysid, compid or seq outside 0..255. `decode` checks magic, incompat flags, length, message
id, payload length and CRC (not the signature: rvzcli.link.signing does that) and widens each field
to float64 exactly, a truncated payload zero-extended as pymavlink does. It is stricter than
pymavlink, which ignores unknown incompat flags and cuts a payload longer than the message.
Both run in numba's nopython mode without bounds checks: `encode` trusts `out` to hold 280 bytes
and `values` to match the layout (a check cost a third of its time, see its docstring); `decode`
checks n and `values` (BAD_BUFFERS).

The float bit casts use LLVM bitcasts (numba intrinsics) when compiled and `struct` when numba's
JIT is disabled (NUMBA_DISABLE_JIT=1), chosen once at import; both give the same bytes.
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numba
import numpy as np
from llvmlite import ir
from numba import njit
from numba import types as nt
from numba.extending import intrinsic
from pymavlink.dialects.v20 import common as mavlink2

import rvzcli.core.numba_start  # noqa: F401  (before anything compiles: numba without scipy)
from rvzcli.core.errors import RvzError


class WireType(IntEnum):
    """A field's type code (the table's third column); the name is pymavlink's C type upper-cased
    without `_t`."""

    UINT8 = 0
    INT8 = 1
    UINT16 = 2
    INT16 = 3
    UINT32 = 4
    INT32 = 5
    UINT64 = 6
    INT64 = 7
    FLOAT = 8
    DOUBLE = 9
    CHAR = 10


STRUCT_CODES = "BbHhIiQqfdc"  # struct's letter for each WireType, indexed by the code
STRUCT_SIZES = tuple(struct.calcsize("<" + code) for code in STRUCT_CODES)  # bytes (Python side only)

UINT8, INT8, UINT16, INT16 = int(WireType.UINT8), int(WireType.INT8), int(WireType.UINT16), int(WireType.INT16)
UINT32, INT32, UINT64, INT64 = int(WireType.UINT32), int(WireType.INT32), int(WireType.UINT64), int(WireType.INT64)
FLOAT, DOUBLE, CHAR = int(WireType.FLOAT), int(WireType.DOUBLE), int(WireType.CHAR)

# header columns, table columns
H_MSGID, H_CRC_EXTRA, H_PAYLOAD_LENGTH, H_N_VALUES = 0, 1, 2, 3
T_VALUE_INDEX, T_WIRE_OFFSET, T_TYPE, T_COUNT = 0, 1, 2, 3

MAGIC_V2, MAGIC_V1 = mavlink2.PROTOCOL_MARKER_V2, mavlink2.PROTOCOL_MARKER_V1  # 0xFD, 0xFE
HEADER_LEN, HEADER_LEN_V1, CRC_LEN = 10, 6, 2
SIGNATURE_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN  # 13
IFLAG_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED  # 0x01
MAX_PAYLOAD_LEN = 255
MAX_PACKET_LEN = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN + SIGNATURE_LEN  # 280: `out` must hold this

# encode's refusal; decode's results (0 and 1 are valid packets)
REFUSED = -1
UNSIGNED, SIGNED = 0, 1
TOO_SHORT = -1  # fewer bytes than a header and a checksum
NOT_MAVLINK2 = -2  # first byte is not 0xFD
UNKNOWN_FLAGS = -3  # an incompat flag other than "signed"
LENGTH_MISMATCH = -4  # n is not header + payload length (byte 1) + checksum (+ signature)
WRONG_MESSAGE = -5  # another message id than the layout's
PAYLOAD_TOO_LONG = -6  # payload longer than the message (pymavlink would cut it and accept)
BAD_CRC = -7
BAD_BUFFERS = -8  # decode's n beyond len(pkt), or values shorter than the message's
DECODE_REASONS = {TOO_SHORT: "too short", NOT_MAVLINK2: "not MAVLink 2", UNKNOWN_FLAGS: "unknown incompat flags",
                  LENGTH_MISMATCH: "length mismatch", WRONG_MESSAGE: "wrong message id",
                  PAYLOAD_TOO_LONG: "payload longer than the message", BAD_CRC: "bad CRC",
                  BAD_BUFFERS: "buffers too short"}

# float32's overflow threshold: CPython's struct raises when (float)x is inf but x is finite, that is
# when |x| >= FLT_MAX + half an ulp (2**128 - 2**103; the tie rounds to even, up to inf)
FLOAT32_OVERFLOW = float(2**128 - 2**103)
TWO_32 = 4294967296.0


class WireLayoutError(RvzError):
    pass


# ============================================================================ layouts (Python side)

@dataclass(frozen=True, eq=False)  # compared and hashed by identity (one cached layout per message)
class MessageLayout:
    """Where each field of one MAVLink message sits, for `encode` and `decode`."""

    name: str
    msgid: int
    crc_extra: int
    payload_length: int  # bytes, untruncated
    n_values: int
    header: np.ndarray  # int64 [msgid, crc_extra, payload_length, n_values]
    table: np.ndarray  # int64 (n_fields, 4): [value_index, wire_offset, type_code, count], wire order
    field_names: tuple[str, ...]  # argument order (pymavlink's fieldnames)
    first_values: tuple[int, ...]  # each field's first value index, in the same order

    def index(self, name: str) -> int:
        """The first value index of field `name` (array fields take `count` values from there)."""
        try:
            return self.first_values[self.field_names.index(name)]
        except ValueError:
            raise WireLayoutError(f"{self.name} has no field {name!r}") from None


def _wire_type(c_type: str) -> WireType:
    return WireType[c_type.removesuffix("_t").upper()]


def _struct_item(code: WireType, count: int, array_length: int) -> str:
    """pymavlink's struct format for one field: '4f', '20B', '50s', 'f'."""
    if code == WireType.CHAR:
        return f"{array_length}s" if array_length else "c"
    return f"{array_length}{STRUCT_CODES[code]}" if array_length else STRUCT_CODES[code]


@functools.cache
def layout(message_class: type[mavlink2.MAVLink_message]) -> MessageLayout:
    """The layout of a pymavlink message class, derived from its class attributes and checked
    against its struct format and size (WireLayoutError when they disagree)."""
    names, wire_names = list(message_class.fieldnames), list(message_class.ordered_fieldnames)
    if sorted(names) != sorted(wire_names) or len(message_class.array_lengths) != len(wire_names):
        raise WireLayoutError(f"{message_class.msgname}: fieldnames and ordered_fieldnames differ")
    types = {name: _wire_type(c_type) for name, c_type in zip(names, message_class.fieldtypes, strict=True)}
    lengths = dict(zip(wire_names, message_class.array_lengths, strict=True))
    counts = {name: max(1, lengths[name]) for name in names}
    first_value = dict(zip(names, np.cumsum([0] + [counts[n] for n in names])[:-1].tolist(), strict=True))
    rows, offset, items = [], 0, []
    for name in wire_names:
        rows.append([first_value[name], offset, int(types[name]), counts[name]])
        offset += STRUCT_SIZES[types[name]] * counts[name]
        items.append(_struct_item(types[name], counts[name], lengths[name]))
    if "<" + "".join(items) != message_class.unpacker.format or offset != message_class.unpacker.size:
        raise WireLayoutError(f"{message_class.msgname}: derived layout {''.join(items)!r} ({offset} bytes) is not "
                              f"pymavlink's {message_class.unpacker.format!r} ({message_class.unpacker.size} bytes)")
    n_values = sum(counts.values())
    header = np.array([message_class.id, message_class.crc_extra, offset, n_values], np.int64)
    return MessageLayout(name=message_class.msgname, msgid=int(message_class.id),
                         crc_extra=int(message_class.crc_extra), payload_length=offset,
                         n_values=n_values, header=header,
                         table=np.array(rows, np.int64).reshape(-1, 4), field_names=tuple(names),
                         first_values=tuple(first_value[name] for name in names))


_CLASS_BY_NAME = {cls.msgname: cls for cls in mavlink2.mavlink_map.values()}


def layout_by_name(name: str) -> MessageLayout:
    """The layout of the common dialect's message `name` (e.g. "LOCAL_POSITION_NED")."""
    try:
        return layout(_CLASS_BY_NAME[name])
    except KeyError:
        raise WireLayoutError(f"no MAVLink message {name!r} in pymavlink's common dialect") from None


# ============================================================================ float bits (two paths)

@intrinsic
def _float32_bits_llvm(typingctx, x):
    """float64 -> float32 (round to nearest even, as a C cast) -> its 32 bits, zero-extended."""
    def codegen(context, builder, signature, args):
        single = builder.fptrunc(args[0], ir.FloatType())
        return builder.zext(builder.bitcast(single, ir.IntType(32)), ir.IntType(64))
    return nt.int64(nt.float64), codegen


@intrinsic
def _float32_from_bits_llvm(typingctx, bits):
    """The float32 whose bits are the low 32 of `bits`, widened exactly to float64."""
    def codegen(context, builder, signature, args):
        single = builder.bitcast(builder.trunc(args[0], ir.IntType(32)), ir.FloatType())
        return builder.fpext(single, ir.DoubleType())
    return nt.float64(nt.int64), codegen


@intrinsic
def _float64_bits_llvm(typingctx, x):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return nt.int64(nt.float64), codegen


@intrinsic
def _float64_from_bits_llvm(typingctx, bits):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return nt.float64(nt.int64), codegen


def _float32_bits_struct(x: float) -> int:
    try:
        return struct.unpack("<I", struct.pack("<f", x))[0]
    except OverflowError:  # a C cast gives the infinity (encode refuses the value anyway)
        return 0xFF800000 if x < 0 else 0x7F800000


def _float32_from_bits_struct(bits: int) -> float:
    return struct.unpack("<f", struct.pack("<I", bits & 0xFFFFFFFF))[0]


def _float64_bits_struct(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def _float64_from_bits_struct(bits: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", bits & 0xFFFFFFFFFFFFFFFF))[0]


if numba.config.DISABLE_JIT:
    float32_bits, float32_from_bits = _float32_bits_struct, _float32_from_bits_struct
    float64_bits, float64_from_bits = _float64_bits_struct, _float64_from_bits_struct
else:
    float32_bits, float32_from_bits = _float32_bits_llvm, _float32_from_bits_llvm
    float64_bits, float64_from_bits = _float64_bits_llvm, _float64_from_bits_llvm


# ============================================================================ compiled codec

U8, F8, I8, I8_2 = nt.uint8[::1], nt.float64[::1], nt.int64[::1], nt.int64[:, ::1]
i8, f8, b1, void = nt.int64, nt.float64, nt.boolean, nt.void


def _crc_tables() -> tuple[np.ndarray, ...]:
    """CRC-16/MCRF4XX (X.25, reflected polynomial 0x8408) tables for "slicing by four": CRC_TABLE
    (one byte at a time) and CRC_TABLE2/3/4, the effect of a byte followed by one, two, three zero
    bytes: four bytes b0..b3 fed to register c give, with v = c ^ (b0 | b1 << 8),
    CRC_TABLE4[v & 0xFF] ^ CRC_TABLE3[v >> 8] ^ CRC_TABLE2[b2] ^ CRC_TABLE[b3] (four independent
    look-ups instead of four dependent ones; pymavlink's byte loop in tests/test_wire.py is the reference)."""
    table = np.zeros(256, np.int64)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table[byte] = crc
    tables = [table]
    for _ in range(3):
        last = tables[-1]
        tables.append(np.array([(int(last[x]) >> 8) ^ int(table[int(last[x]) & 0xFF]) for x in range(256)], np.int64))
    return tuple(tables)


CRC_TABLE, CRC_TABLE2, CRC_TABLE3, CRC_TABLE4 = _crc_tables()


@njit(cache=True)
def packet_crc(pkt: np.ndarray, end: int, crc_extra: int) -> int:
    """MAVLink's checksum of pkt[1:end] (the header after the magic byte, then the payload), then CRC_EXTRA."""
    crc = (0xFFFF >> 8) ^ CRC_TABLE[(0xFFFF ^ int(pkt[1])) & 0xFF]
    i = 2
    while i + 3 < end:  # four bytes at a time
        v = crc ^ (int(pkt[i]) | int(pkt[i + 1]) << 8)
        crc = CRC_TABLE4[v & 0xFF] ^ CRC_TABLE3[(v >> 8) & 0xFF] ^ CRC_TABLE2[int(pkt[i + 2])] \
            ^ CRC_TABLE[int(pkt[i + 3])]
        i += 4
    while i < end:
        crc = (crc >> 8) ^ CRC_TABLE[(crc ^ int(pkt[i])) & 0xFF]
        i += 1
    return (crc >> 8) ^ CRC_TABLE[(crc ^ crc_extra) & 0xFF]


# Speed notes (the engine encodes and decodes some 80,000 packets a run; scripts/bench_wire.py).
# The helpers below take and return scalars only: an array passed to a call, an early return or a
# run-time index into a global tuple each made numba keep atomic reference counting of the array
# arguments in every call. Table entries are masked to 16 bits, so LLVM knows the indices are not
# negative and drops numba's wrap-around of negative indices, which otherwise split each 4-byte
# store into four. Scalar fields (most) take straight-line code, float fields first.

@njit(cache=True)
def type_size(code: int) -> int:
    """Bytes of a WireType. The integer codes come in size order, unsigned then signed, so that
    code >> 1 is log2 of the size and code & 1 the sign (checked against struct at import)."""
    if code == FLOAT:
        return 4
    if code == DOUBLE:
        return 8
    if code == CHAR:
        return 1
    return 1 << (code >> 1)


_type_size_py = getattr(type_size, "py_func", type_size)  # uncompiled: no cache load at import
if [_type_size_py(code) for code in WireType] != list(STRUCT_SIZES) or STRUCT_CODES[:8] != "BbHhIiQq":
    raise WireLayoutError("wire.WireType's integer codes are no longer in size order, unsigned then signed")


@njit(cache=True)
def float32_overflows(x: float) -> bool:
    """struct.pack('<f', x) raises OverflowError: x finite, float32(x) infinite."""
    magnitude = abs(x)
    return (magnitude >= FLOAT32_OVERFLOW) & (magnitude != math.inf)


@njit(cache=True)
def wire_bits(code: int, x: float) -> tuple[bool, int]:
    """(True, the little-endian bits struct.pack writes for x as type `code`) or (False, 0) where
    struct raises: a finite x that overflows float32, an integer type given a non-finite,
    non-integral or out-of-range x. 64-bit results may wrap to negative int64 (same bytes)."""
    if code == FLOAT:
        return not float32_overflows(x), float32_bits(x)
    if code == DOUBLE:
        return True, float64_bits(x)
    size = type_size(code)
    half_range = float(1 << (8 * size - 2)) * 2.0  # 2**(bits - 1), the shift kept inside int64
    signed = code != CHAR and code & 1 == 1
    low, limit = (-half_range, half_range) if signed else (0.0, 2.0 * half_range)
    if not (x >= low and x < limit) or x != np.floor(x):  # NaN fails both
        return False, 0
    if size == 8:  # two exact 32-bit halves: no float-to-int64 overflow
        high = np.floor(x / TWO_32)
        return True, int(x - high * TWO_32) | (int(high) & 0xFFFFFFFF) << 32
    return True, int(x)


@njit(cache=True)
def wire_value(code: int, bits: int) -> float:
    """The float64 of the little-endian `bits` (zero-extended bytes) of a field of type `code`:
    exact, but for 64-bit integers beyond 2**53, rounded to nearest."""
    if code == FLOAT:
        return float32_from_bits(bits & 0xFFFFFFFF)
    if code == DOUBLE:
        return float64_from_bits(bits)
    if code == UINT64 or code == INT64:
        low, high = bits & 0xFFFFFFFF, (bits >> 32) & 0xFFFFFFFF
        if code == INT64 and high >= 2**31:
            high -= 2**32
        return high * TWO_32 + low  # an exact product, one rounding
    if code != CHAR and code & 1:
        sign_bit = 1 << (8 * type_size(code) - 1)
        if bits >= sign_bit:
            bits -= 2 * sign_bit
    return float(bits)


@njit(cache=True)
def encode(header: np.ndarray, table: np.ndarray, values: np.ndarray, sysid: int, compid: int, seq: int,
           out: np.ndarray) -> int:
    """The MAVLink 2 packet of `values` (layout order, see the module docstring) into out[:length];
    returns the length, or REFUSED (-1) where pymavlink's pack raises (out then holds garbage).
    `out` must hold MAX_PACKET_LEN (280) bytes and `values` header[3] entries: unchecked, as numba's
    indexing (NUMBA_BOUNDSCHECK=1 checks it); a check here kept numba's reference counting of all
    four arrays in every call, a third of the encoding's time."""
    refused = not (0 <= sysid <= 255 and 0 <= compid <= 255 and 0 <= seq <= 255)
    for row in range(table.shape[0]):
        first, at = table[row, 0] & 0xFFFF, HEADER_LEN + (table[row, 1] & 0xFFFF)
        code, count = table[row, 2], table[row, 3] & 0xFFFF
        if code == FLOAT and count == 1:  # most fields: no inner loop (LLVM's loop preamble costs more)
            x = values[first]
            refused |= float32_overflows(x)
            bits = float32_bits(x)
            out[at], out[at + 1], out[at + 2], out[at + 3] = bits & 0xFF, (bits >> 8) & 0xFF, \
                (bits >> 16) & 0xFF, (bits >> 24) & 0xFF
            continue
        size = type_size(code)
        if count == 1 and size <= 4:
            ok, bits = wire_bits(code, values[first])
            refused |= not ok
            out[at] = bits & 0xFF
            if size >= 2:
                out[at + 1] = (bits >> 8) & 0xFF
            if size == 4:
                out[at + 2], out[at + 3] = (bits >> 16) & 0xFF, (bits >> 24) & 0xFF
            continue
        for j in range(count):
            ok, bits = wire_bits(code, values[first + j])
            refused |= not ok
            for k in range(size):
                out[at + k] = (bits >> (8 * k)) & 0xFF
            at += size
    plen = header[H_PAYLOAD_LENGTH] & 0xFFFF  # pymavlink's _pack: drop trailing zero bytes, keep one
    while plen > 1 and out[HEADER_LEN + plen - 1] == 0:
        plen -= 1
    msgid = header[H_MSGID]
    out[0], out[1], out[2], out[3], out[4] = MAGIC_V2, plen, 0, 0, seq & 0xFF
    out[5], out[6], out[7], out[8], out[9] = sysid & 0xFF, compid & 0xFF, msgid & 0xFF, (msgid >> 8) & 0xFF, \
        (msgid >> 16) & 0xFF
    end = HEADER_LEN + plen
    crc = packet_crc(out, end, header[H_CRC_EXTRA])
    out[end], out[end + 1] = crc & 0xFF, crc >> 8
    return REFUSED if refused else end + CRC_LEN


@njit(cache=True)
def check_packet(header: np.ndarray, pkt: np.ndarray, n: int) -> int:
    """UNSIGNED, SIGNED or the negative reason pkt[:n] is not a packet of header's message (n <= len(pkt))."""
    status = UNSIGNED  # an if-elif chain with one return: early returns cost reference counting
    if n < 1:
        status = TOO_SHORT
    elif pkt[0] != MAGIC_V2:
        status = NOT_MAVLINK2
    elif n < HEADER_LEN + CRC_LEN:
        status = TOO_SHORT
    elif int(pkt[2]) & ~IFLAG_SIGNED:
        status = UNKNOWN_FLAGS
    elif n != HEADER_LEN + int(pkt[1]) + CRC_LEN + (SIGNATURE_LEN if pkt[2] & IFLAG_SIGNED else 0):
        status = LENGTH_MISMATCH
    elif (int(pkt[7]) | int(pkt[8]) << 8 | int(pkt[9]) << 16) != header[H_MSGID]:
        status = WRONG_MESSAGE
    elif pkt[1] > header[H_PAYLOAD_LENGTH]:
        status = PAYLOAD_TOO_LONG
    else:
        end = HEADER_LEN + int(pkt[1])
        if (int(pkt[end]) | int(pkt[end + 1]) << 8) != packet_crc(pkt, end, header[H_CRC_EXTRA]):
            status = BAD_CRC
        elif pkt[2] & IFLAG_SIGNED:
            status = SIGNED
    return status


@njit(cache=True)
def decode(header: np.ndarray, table: np.ndarray, pkt: np.ndarray, n: int, values: np.ndarray) -> int:
    """Check pkt[:n] as a packet of header's message and, when valid, fill `values` (layout order).
    Returns UNSIGNED (0), SIGNED (1: flag 0x01 and a 13-byte signature, not verified here) or a
    negative reason (DECODE_REASONS, BAD_BUFFERS when n > len(pkt) or `values` holds fewer than
    header[3]); `values` is left alone then."""
    # one return at the end: each early one made numba keep the arrays' reference counting
    buffers_fit = n <= pkt.shape[0] and values.shape[0] >= header[H_N_VALUES]
    status = check_packet(header, pkt, n) if buffers_fit else BAD_BUFFERS
    if status >= 0:
        end = HEADER_LEN + int(pkt[1])  # bytes past the (truncated) payload read as zeros
        for row in range(table.shape[0]):
            first, at = table[row, 0] & 0xFFFF, HEADER_LEN + (table[row, 1] & 0xFFFF)
            code, count = table[row, 2], table[row, 3] & 0xFFFF
            if count == 1 and at + 4 <= end and code == FLOAT:  # most fields, whole: straight-line code
                values[first] = float32_from_bits(int(pkt[at]) | int(pkt[at + 1]) << 8 | int(pkt[at + 2]) << 16
                                                  | int(pkt[at + 3]) << 24)
                continue
            size = type_size(code)
            if count == 1 and at + size <= end and size <= 4:
                bits = int(pkt[at])
                if size >= 2:
                    bits |= int(pkt[at + 1]) << 8
                if size == 4:
                    bits |= int(pkt[at + 2]) << 16 | int(pkt[at + 3]) << 24
                values[first] = wire_value(code, bits)
                continue
            for j in range(count):
                bits = 0
                if at + size <= end:
                    for k in range(size):
                        bits |= int(pkt[at + k]) << (8 * k)
                else:
                    for k in range(max(0, end - at)):
                        bits |= int(pkt[at + k]) << (8 * k)
                values[first + j] = wire_value(code, bits)
                at += size
    return status


@njit(cache=True)
def message_id(pkt: np.ndarray, n: int) -> int:
    """The message id in the header of pkt[:n] (MAVLink 2 or 1), -1 if it starts with neither header."""
    if n >= HEADER_LEN and pkt[0] == MAGIC_V2:
        return int(pkt[7]) | int(pkt[8]) << 8 | int(pkt[9]) << 16
    if n >= HEADER_LEN_V1 and pkt[0] == MAGIC_V1:
        return int(pkt[5])
    return -1


@njit(cache=True)
def packet_length(pkt: np.ndarray, start: int, n: int) -> int:
    """Bytes of the packet starting at pkt[start] (header, payload, checksum, a MAVLink 2 signature
    when flagged), read from its header: for splitting a stream pkt[:n]. 0 when pkt[start:n] is too
    short to tell, -1 when pkt[start] is no MAVLink start byte."""
    if start >= n:
        return 0
    if pkt[start] == MAGIC_V2:
        if n - start < 3:
            return 0
        signed = int(pkt[start + 2]) & IFLAG_SIGNED
        return HEADER_LEN + int(pkt[start + 1]) + CRC_LEN + (SIGNATURE_LEN if signed else 0)
    if pkt[start] == MAGIC_V1:
        if n - start < 2:
            return 0
        return HEADER_LEN_V1 + int(pkt[start + 1]) + CRC_LEN
    return -1

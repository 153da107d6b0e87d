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
to float64 exactly, a truncated payload zero-extended as pymavlink does.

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
TYPE_SIZES = np.array([struct.calcsize("<" + code) for code in STRUCT_CODES], np.int64)  # bytes
_SIGNED = [code in "bhiq" for code in STRUCT_CODES]
# the integer types' range as floats, [low, limit) (exact: powers of two); unused for float and double
TYPE_LOW = np.array([-(2.0 ** (8 * size - 1)) if signed else 0.0
                     for size, signed in zip(TYPE_SIZES.tolist(), _SIGNED, strict=True)])
TYPE_LIMIT = np.array([2.0 ** (8 * size - 1) if signed else 2.0 ** (8 * size)
                       for size, signed in zip(TYPE_SIZES.tolist(), _SIGNED, strict=True)])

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
DECODE_REASONS = {TOO_SHORT: "too short", NOT_MAVLINK2: "not MAVLink 2", UNKNOWN_FLAGS: "unknown incompat flags",
                  LENGTH_MISMATCH: "length mismatch", WRONG_MESSAGE: "wrong message id",
                  PAYLOAD_TOO_LONG: "payload longer than the message", BAD_CRC: "bad CRC"}

# float32's overflow threshold: CPython's struct raises when (float)x is inf but x is finite, that is
# when |x| >= FLT_MAX + half an ulp (2**128 - 2**103; the tie rounds to even, up to inf)
FLOAT32_OVERFLOW = float(2**128 - 2**103)
TWO_32 = 4294967296.0


class WireLayoutError(RvzError):
    pass


# ============================================================================ layouts (Python side)

@dataclass(frozen=True)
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
        offset += int(TYPE_SIZES[types[name]]) * counts[name]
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
    return struct.unpack("<I", struct.pack("<f", x))[0]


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


def _crc_table() -> np.ndarray:
    """CRC-16/MCRF4XX (X.25, reflected polynomial 0x8408) one byte at a time, as a table."""
    table = np.zeros(256, np.int64)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table[byte] = crc
    return table


CRC_TABLE = _crc_table()


@njit(i8(U8, i8, i8), cache=True)
def packet_crc(pkt: np.ndarray, end: int, crc_extra: int) -> int:
    """MAVLink's checksum of pkt[1:end] (the header after the magic byte, then the payload), then CRC_EXTRA."""
    crc = 0xFFFF
    for i in range(1, end):
        crc = (crc >> 8) ^ CRC_TABLE[(crc ^ int(pkt[i])) & 0xFF]
    return (crc >> 8) ^ CRC_TABLE[(crc ^ crc_extra) & 0xFF]


@njit(void(U8, i8, i8, i8), cache=True)
def put_bytes(out: np.ndarray, at: int, bits: int, size: int) -> None:
    """The low `size` bytes of `bits` (two's complement), little-endian, at out[at:]."""
    for k in range(size):
        out[at + k] = (bits >> (8 * k)) & 0xFF


@njit(b1(U8, i8, i8, f8), cache=True)
def put_value(out: np.ndarray, at: int, code: int, x: float) -> bool:
    """One scalar of type `code` at out[at:], as struct.pack would; False where struct raises."""
    if code == FLOAT:
        if abs(x) >= FLOAT32_OVERFLOW and not math.isinf(x):
            return False
        put_bytes(out, at, float32_bits(x), 4)
        return True
    if code == DOUBLE:
        put_bytes(out, at, float64_bits(x), 8)
        return True
    if not (x >= TYPE_LOW[code] and x < TYPE_LIMIT[code]) or x != math.floor(x):  # NaN fails both
        return False
    if code == UINT64 or code == INT64:  # two exact 32-bit halves: float64 holds no 64-bit integer overflow
        high = math.floor(x / TWO_32)
        put_bytes(out, at, int(x - high * TWO_32), 4)
        put_bytes(out, at + 4, int(high), 4)
    else:
        put_bytes(out, at, int(x), TYPE_SIZES[code])
    return True


@njit(i8(U8, i8, i8, i8, i8, i8, i8), cache=True)
def finish_packet(out: np.ndarray, payload_length: int, sysid: int, compid: int, seq: int, msgid: int,
                  crc_extra: int) -> int:
    """Header and checksum around the payload at out[10:10 + payload_length], as pymavlink's _pack:
    trailing zero bytes dropped (one kept), flags 0, no signature. Returns the packet's length."""
    plen = payload_length
    while plen > 1 and out[HEADER_LEN + plen - 1] == 0:
        plen -= 1
    out[0] = MAGIC_V2
    out[1] = plen
    out[2] = 0
    out[3] = 0
    out[4] = seq
    out[5] = sysid
    out[6] = compid
    put_bytes(out, 7, msgid, 3)
    end = HEADER_LEN + plen
    crc = packet_crc(out, end, crc_extra)
    out[end] = crc & 0xFF
    out[end + 1] = crc >> 8
    return end + CRC_LEN


@njit(i8(I8, I8_2, F8, i8, i8, i8, U8), cache=True)
def encode(header: np.ndarray, table: np.ndarray, values: np.ndarray, sysid: int, compid: int, seq: int,
           out: np.ndarray) -> int:
    """The MAVLink 2 packet of `values` (layout order, see the module docstring) into out[:length];
    returns the length, or REFUSED (-1) where pymavlink's pack raises (then out holds garbage).
    `out` must hold MAX_PACKET_LEN (280) bytes and `values` header[3]; ValueError otherwise."""
    if out.shape[0] < MAX_PACKET_LEN or values.shape[0] < header[H_N_VALUES]:
        raise ValueError("wire.encode: out needs 280 bytes and values one entry per field value")
    if not (0 <= sysid <= 255 and 0 <= compid <= 255 and 0 <= seq <= 255):
        return REFUSED
    for row in range(table.shape[0]):
        first, at, code, count = table[row, 0], HEADER_LEN + table[row, 1], table[row, 2], table[row, 3]
        size = TYPE_SIZES[code]
        for j in range(count):
            if not put_value(out, at + j * size, code, values[first + j]):
                return REFUSED
    return finish_packet(out, header[H_PAYLOAD_LENGTH], sysid, compid, seq, header[H_MSGID], header[H_CRC_EXTRA])


@njit(i8(U8, i8, i8, i8), cache=True)
def read_bytes(pkt: np.ndarray, plen: int, offset: int, size: int) -> int:
    """Unsigned little-endian integer of payload bytes [offset, offset + size) (size <= 4), the bytes
    past the (truncated) payload length `plen` read as zeros."""
    at = HEADER_LEN + offset
    if offset + size <= plen:
        bits = 0
        for k in range(size):
            bits |= np.int64(pkt[at + k]) << (8 * k)
        return bits
    bits = 0
    for k in range(size):
        if offset + k < plen:
            bits |= np.int64(pkt[at + k]) << (8 * k)
    return bits


@njit(f8(U8, i8, i8, i8), cache=True)
def get_value(pkt: np.ndarray, plen: int, offset: int, code: int) -> float:
    """One scalar of type `code` at payload byte `offset`, widened to float64 (exact but for 64-bit
    integers beyond 2**53, rounded to nearest)."""
    if code == FLOAT:
        return float32_from_bits(read_bytes(pkt, plen, offset, 4))
    if code == UINT64 or code == INT64 or code == DOUBLE:
        low, high = read_bytes(pkt, plen, offset, 4), read_bytes(pkt, plen, offset + 4, 4)
        if code == DOUBLE:
            return float64_from_bits(low | (high << 32))
        if code == INT64 and high >= 2**31:
            high -= 2**32
        return high * TWO_32 + low  # exact product, one rounding
    size = TYPE_SIZES[code]
    bits = read_bytes(pkt, plen, offset, size)
    if bits >= TYPE_LIMIT[code]:  # signed types only
        bits -= 2 * int(TYPE_LIMIT[code])
    return float(bits)


@njit(i8(I8, U8, i8), cache=True)
def check_packet(header: np.ndarray, pkt: np.ndarray, n: int) -> int:
    """UNSIGNED, SIGNED or the negative reason pkt[:n] is not a packet of header's message."""
    if n < 1:
        return TOO_SHORT
    if pkt[0] != MAGIC_V2:
        return NOT_MAVLINK2
    if n < HEADER_LEN + CRC_LEN:
        return TOO_SHORT
    flags = int(pkt[2])
    if flags & ~IFLAG_SIGNED:
        return UNKNOWN_FLAGS
    signed = flags & IFLAG_SIGNED
    plen = int(pkt[1])
    if n != HEADER_LEN + plen + CRC_LEN + (SIGNATURE_LEN if signed else 0):
        return LENGTH_MISMATCH
    if (int(pkt[7]) | int(pkt[8]) << 8 | int(pkt[9]) << 16) != header[H_MSGID]:
        return WRONG_MESSAGE
    if plen > header[H_PAYLOAD_LENGTH]:
        return PAYLOAD_TOO_LONG
    end = HEADER_LEN + plen
    if (int(pkt[end]) | int(pkt[end + 1]) << 8) != packet_crc(pkt, end, header[H_CRC_EXTRA]):
        return BAD_CRC
    return SIGNED if signed else UNSIGNED


@njit(i8(I8, I8_2, U8, i8, F8), cache=True)
def decode(header: np.ndarray, table: np.ndarray, pkt: np.ndarray, n: int, values: np.ndarray) -> int:
    """Check pkt[:n] as a packet of header's message and, when valid, fill `values` (layout order).
    Returns UNSIGNED (0), SIGNED (1: flag 0x01 and a 13-byte signature, not verified here) or a
    negative reason (DECODE_REASONS); `values` is left alone then. ValueError when n > len(pkt) or
    `values` is shorter than header[3]."""
    if n > pkt.shape[0] or values.shape[0] < header[H_N_VALUES]:
        raise ValueError("wire.decode: n beyond the buffer, or values shorter than the message")
    status = check_packet(header, pkt, n)
    if status < 0:
        return status
    plen = int(pkt[1])
    for row in range(table.shape[0]):
        first, offset, code, count = table[row, 0], table[row, 1], table[row, 2], table[row, 3]
        size = TYPE_SIZES[code]
        for j in range(count):
            values[first + j] = get_value(pkt, plen, offset + j * size, code)
    return status


@njit(i8(U8, i8), cache=True)
def message_id(pkt: np.ndarray, n: int) -> int:
    """The message id in the header of pkt[:n] (MAVLink 2 or 1), -1 if it starts with neither header."""
    if n >= HEADER_LEN and pkt[0] == MAGIC_V2:
        return int(pkt[7]) | int(pkt[8]) << 8 | int(pkt[9]) << 16
    if n >= HEADER_LEN_V1 and pkt[0] == MAGIC_V1:
        return int(pkt[5])
    return -1


@njit(i8(U8, i8, i8), cache=True)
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

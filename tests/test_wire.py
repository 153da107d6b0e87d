"""rvzcli.link.wire against pymavlink itself: the same bytes, the same decoded fields, the same refusals.

Values are drawn with a seeded numpy generator: zeros (payload truncation), each integer type's
extremes and one past them, non-integral and non-finite values for integer fields, float32's
boundary values (largest, smallest subnormal, the overflow threshold and its neighbours), NaN, inf.
"""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.link import wire

ENGINE_MESSAGES = ("HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT",
                   "SET_POSITION_TARGET_LOCAL_NED", "STATUSTEXT", "SYS_STATUS", "COMMAND_LONG", "COMMAND_ACK",
                   "HOME_POSITION", "EXTENDED_SYS_STATE", "POSITION_TARGET_LOCAL_NED")
INSTANCES_PER_MESSAGE = 300
CLASSES = {cls.msgname: cls for cls in mavlink2.mavlink_map.values()}

FLT_MAX = float(np.finfo(np.float32).max)
OVERFLOW = wire.FLOAT32_OVERFLOW  # 2**128 - 2**103
FLOAT_SPECIALS = (0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, FLT_MAX, -FLT_MAX,
                  math.nextafter(OVERFLOW, 0.0), -math.nextafter(OVERFLOW, 0.0), 1.4e-45, 7e-46, 7.1e-46, -1e-45,
                  1.1754943508222875e-38, 1e-300, 0.1, 1.0 / 3.0, 16777217.0)
FLOAT32_OVERFLOWING = (OVERFLOW, -OVERFLOW, 1e39, -1e300, math.nextafter(OVERFLOW, math.inf), 1.7976931348623157e308)
INTEGER_INVALID = (0.5, -0.5, math.nan, math.inf, -math.inf, 1e300, 2.0**64, -(2.0**63) - 4096.0)


def integer_range(code: int) -> tuple[float, float]:
    """[low, high] of an integer WireType (CHAR as uint8), from struct's sizes: the float64s nearest
    inside (2**64 - 1 is no float64: its nearest inside is 2**64 - 2048)."""
    letter = "B" if code == wire.CHAR else wire.STRUCT_CODES[code]
    bits = 8 * struct.calcsize("<" + letter)
    low, high = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if letter.islower() else (0, 2**bits - 1)
    return float(low), float(high) if float(high) <= high else math.nextafter(float(high), 0.0)


def field_rows(layout: wire.MessageLayout) -> list[tuple[str, int, int, int]]:
    """(name, first value index, type code, count) in argument order."""
    by_first = {int(row[0]): row for row in layout.table}
    return [(name, first, int(by_first[first][2]), int(by_first[first][3]))
            for name, first in zip(layout.field_names, layout.first_values, strict=True)]


def pick(rng: np.random.Generator, options: tuple[float, ...] | list[float]) -> float:
    return float(options[int(rng.integers(len(options)))])


def random_value(code: int, rng: np.random.Generator, invalid: bool) -> float:
    kind = rng.random()
    if code == wire.CHAR:
        return 0.0 if kind < 0.3 else float(rng.integers(0, 256))
    if kind < 0.3:
        return 0.0
    if code in (wire.FLOAT, wire.DOUBLE):
        if invalid and code == wire.FLOAT and kind < 0.5:
            return pick(rng, FLOAT32_OVERFLOWING)
        if kind < 0.55:
            return pick(rng, FLOAT_SPECIALS)
        return float(rng.normal() * 10.0 ** rng.integers(-8, 9))
    low, high = integer_range(code)
    if invalid and kind < 0.5:
        return pick(rng, (*INTEGER_INVALID, math.nextafter(low, -math.inf), math.nextafter(high, math.inf)))
    if kind < 0.55:
        extremes = [low, high, low + 1, high - 1] + ([2**53, 2**53 - 1, max(low, -(2**53))] if high > 2**53 else [])
        return pick(rng, extremes)
    return min(high, float(math.floor(low + rng.random() * (high - low + 1.0))))


def random_values(layout: wire.MessageLayout, rng: np.random.Generator, invalid_share: float) -> np.ndarray:
    """One message's values; with probability `invalid_share` some slots may be refused by pymavlink."""
    invalid = rng.random() < invalid_share
    values = np.zeros(layout.n_values)
    for _, first, code, count in field_rows(layout):
        for j in range(count):
            values[first + j] = random_value(code, rng, invalid and rng.random() < 0.2)
    return values


def as_argument(x: float, code: int) -> object:
    """What a pymavlink caller passes for a value: ints stay ints only when integral."""
    if code in (wire.FLOAT, wire.DOUBLE):
        return x
    return int(x) if math.isfinite(x) and x == math.floor(x) else x


def pymavlink_arguments(layout: wire.MessageLayout, values: np.ndarray) -> list[object]:
    cls = CLASSES[layout.name]
    arguments: list[object] = []
    for name, first, code, count in field_rows(layout):
        is_array = cls.array_lengths[cls.ordered_fieldnames.index(name)] > 0
        items = [as_argument(float(x), code) for x in values[first:first + count]]
        if code == wire.CHAR:
            arguments.append(bytes(int(x) for x in items) if is_array else bytes([int(items[0])]))
        else:
            arguments.append(items if is_array else items[0])
    return arguments


def pymavlink_pack(layout: wire.MessageLayout, values: np.ndarray, sysid: int, compid: int, seq: int,
                   **signing: object) -> bytes | None:
    """pymavlink's packet of these values, or None where it raises."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    for key, value in signing.items():
        setattr(mav.signing, key, value)
    try:
        return CLASSES[layout.name](*pymavlink_arguments(layout, values)).pack(mav)
    except (struct.error, OverflowError):
        return None


def pymavlink_fields(layout: wire.MessageLayout, message: mavlink2.MAVLink_message) -> np.ndarray:
    """pymavlink's decoded fields as wire's values (char arrays: the raw bytes, zero-padded)."""
    values = np.zeros(layout.n_values)
    for name, first, code, count in field_rows(layout):
        if code == wire.CHAR:
            raw = getattr(message, f"_{name}_raw")
            values[first:first + count] = list(raw.ljust(count, b"\0"))
        else:
            field = getattr(message, name)
            values[first:first + count] = [float(x) for x in field] if isinstance(field, list) else float(field)
    return values


def our_encode(layout: wire.MessageLayout, values: np.ndarray, sysid: int = 1, compid: int = 1,
               seq: int = 0) -> bytes | None:
    out = np.zeros(wire.MAX_PACKET_LEN, np.uint8)
    n = wire.encode(layout.header, layout.table, values, sysid, compid, seq, out)
    return None if n == wire.REFUSED else bytes(out[:n])


def our_decode(layout: wire.MessageLayout, packet: bytes) -> tuple[int, np.ndarray]:
    values = np.full(layout.n_values, -7.0)
    status = wire.decode(layout.header, layout.table, np.frombuffer(packet, np.uint8).copy(), len(packet), values)
    return status, values


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal float64 arrays, NaN payloads and signed zeros included."""
    return a.shape == b.shape and bool(np.all(a.view(np.uint64) == b.view(np.uint64)))


def parse(packet: bytes) -> mavlink2.MAVLink_message:
    return mavlink2.MAVLink(None).decode(bytearray(packet))


# ---------------------------------------------------------------- layouts


def test_layout_values_follow_pymavlinks_argument_order() -> None:
    lpn = wire.layout_by_name("LOCAL_POSITION_NED")
    assert [lpn.index(name) for name in ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz")] == list(range(7))
    home = wire.layout_by_name("HOME_POSITION")  # q is float[4]: the four values after z
    assert home.index("q") == home.index("z") + 1 and home.index("approach_x") == home.index("q") + 4
    status = wire.layout_by_name("STATUSTEXT")
    assert status.n_values == 1 + 50 + 1 + 1 and status.payload_length == 54


def test_layout_rejects_unknown_names() -> None:
    with pytest.raises(wire.WireLayoutError, match="NO_SUCH_MESSAGE"):
        wire.layout_by_name("NO_SUCH_MESSAGE")
    with pytest.raises(wire.WireLayoutError, match="altitude"):
        wire.layout_by_name("LOCAL_POSITION_NED").index("altitude")


def test_layout_refuses_a_class_its_struct_format_contradicts() -> None:
    # one field's type changed, not its struct format
    broken = type("Broken", (CLASSES["ATTITUDE"],),
                  {"fieldtypes": ["uint32_t", "double", "float", "float", "float", "float", "float"]})
    with pytest.raises(wire.WireLayoutError, match="not pymavlink's"):
        wire.layout(broken)


# ---------------------------------------------------------------- the engine's messages, many values


@pytest.mark.parametrize("name", ENGINE_MESSAGES)
def test_engine_message_against_pymavlink(name: str) -> None:
    layout = wire.layout_by_name(name)
    rng = np.random.default_rng(ENGINE_MESSAGES.index(name) + 1)
    refused = truncated = 0
    for i in range(INSTANCES_PER_MESSAGE):
        values = random_values(layout, rng, invalid_share=0.25)
        sysid, compid, seq = int(rng.integers(0, 256)), int(rng.integers(0, 256)), i % 256
        expected = pymavlink_pack(layout, values, sysid, compid, seq)
        ours = our_encode(layout, values, sysid, compid, seq)
        assert ours == expected, (name, values)
        if expected is None:
            refused += 1
            continue
        truncated += expected[1] < layout.payload_length
        theirs = parse(expected)
        status, decoded = our_decode(layout, expected)
        assert status == wire.UNSIGNED
        assert same_bits(decoded, pymavlink_fields(layout, theirs)), name
        assert our_encode(layout, decoded, sysid, compid, seq) == expected  # decoding loses nothing
    assert 0 < refused < INSTANCES_PER_MESSAGE // 2 and truncated > 10  # both paths were exercised


def test_float32_refusals_are_exactly_structs() -> None:
    layout = wire.layout_by_name("ATTITUDE")
    for x in FLOAT_SPECIALS + FLOAT32_OVERFLOWING:
        values = np.array([5.0, x, 0, 0, 0, 0, 0])
        try:
            struct.pack("<f", x)
            packs = True
        except OverflowError:
            packs = False
        assert (our_encode(layout, values) is not None) == packs, x


def test_header_numbers_out_of_range_are_refused_like_pymavlink() -> None:
    layout = wire.layout_by_name("HEARTBEAT")
    values = np.array([0, 2, 3, 4, 5, 3.0])
    for sysid, compid, seq in ((256, 1, 0), (1, -1, 0), (1, 1, 256), (255, 255, 255)):
        assert our_encode(layout, values, sysid, compid, seq) == pymavlink_pack(layout, values, sysid, compid, seq)
    assert our_encode(layout, values, 255, 255, 255) is not None
    char = wire.layout_by_name("STATUSTEXT")
    text = np.zeros(char.n_values)
    text[char.index("text")] = 256.0  # a char is a byte
    assert our_encode(char, text) is None


def test_uint64_is_exact_to_2_53_and_rounds_beyond() -> None:
    layout = wire.layout_by_name("SYSTEM_TIME")  # time_unix_usec uint64, time_boot_ms uint32
    for usec in (2**53, 2**53 - 1, 2**63, 2**64 - 2048):
        values = np.array([float(usec), 7.0])
        packet = our_encode(layout, values)
        assert packet == pymavlink_pack(layout, values, 1, 1, 0)
        assert parse(packet).time_unix_usec == usec
        assert our_decode(layout, packet)[1][0] == float(usec)
    big = 2**64 - 1  # not a float64: pymavlink sends it, wire decodes the nearest float64
    packet = CLASSES["SYSTEM_TIME"](big, 7).pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1))
    assert our_decode(layout, packet)[1][0] == float(big) == 2.0**64
    assert our_encode(layout, np.array([2.0**64, 7.0])) is None


def test_int64_extremes_and_both_halves_signs() -> None:
    layout = wire.layout_by_name("TIMESYNC")  # tc1, ts1: int64
    for tc1 in (-(2.0**63), -(2.0**63) + 2.0**32, -(2.0**32), -1.0, -(2.0**53) - 2.0, 2.0**63 - 1024.0, 2.0**32):
        values = np.array([tc1, -tc1 if abs(tc1) < 2.0**63 else 0.0])
        packet = our_encode(layout, values)
        assert packet == pymavlink_pack(layout, values, 1, 1, 0), tc1
        assert parse(packet).tc1 == int(tc1)
        assert same_bits(our_decode(layout, packet)[1], values)
    assert our_encode(layout, np.array([2.0**63, 0.0])) is None


# ---------------------------------------------------------------- every message of the dialect


def test_every_common_message_against_pymavlink() -> None:
    rng = np.random.default_rng(2024)
    for name in sorted(CLASSES):
        layout = wire.layout_by_name(name)
        values = random_values(layout, rng, invalid_share=0.0)
        expected = pymavlink_pack(layout, values, 7, 8, 9)
        assert expected is not None and our_encode(layout, values, 7, 8, 9) == expected, name
        status, decoded = our_decode(layout, expected)
        assert status == wire.UNSIGNED and same_bits(decoded, pymavlink_fields(layout, parse(expected))), name
        assert wire.message_id(np.frombuffer(expected, np.uint8).copy(), len(expected)) == layout.msgid
    assert len(CLASSES) > 200


# ---------------------------------------------------------------- damaged and unusual packets


def expected_reason(position: int, mask: int) -> int:
    """decode's reason for packet byte `position` xored with `mask`."""
    if position == 0:
        return wire.NOT_MAVLINK2
    if position == 1:
        return wire.LENGTH_MISMATCH
    if position == 2:
        return wire.UNKNOWN_FLAGS if mask & ~wire.IFLAG_SIGNED else wire.LENGTH_MISMATCH
    if 7 <= position <= 9:
        return wire.WRONG_MESSAGE
    return wire.BAD_CRC


@pytest.mark.parametrize("name", ["LOCAL_POSITION_NED", "STATUSTEXT", "COMMAND_LONG"])
def test_each_single_byte_flip_is_rejected_for_its_reason(name: str) -> None:
    layout = wire.layout_by_name(name)
    packet = pymavlink_pack(layout, random_values(layout, np.random.default_rng(5), 0.0), 1, 2, 3)
    for position in range(len(packet)):
        for mask in (0x01, 0x02, 0x80, 0xFF):
            damaged = bytearray(packet)
            damaged[position] ^= mask
            status, _ = our_decode(layout, bytes(damaged))
            assert status == expected_reason(position, mask), (name, position, mask)


def test_truncated_lengthened_and_misaddressed_packets() -> None:
    layout = wire.layout_by_name("ATTITUDE")
    packet = pymavlink_pack(layout, np.array([1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]), 1, 1, 0)
    for cut in range(len(packet)):
        expected = wire.TOO_SHORT if cut < wire.HEADER_LEN + wire.CRC_LEN else wire.LENGTH_MISMATCH
        assert our_decode(layout, packet[:cut])[0] == expected, cut
    assert our_decode(layout, packet + b"\0")[0] == wire.LENGTH_MISMATCH
    assert our_decode(wire.layout_by_name("LOCAL_POSITION_NED"), packet)[0] == wire.WRONG_MESSAGE
    mavlink1 = CLASSES["ATTITUDE"](1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pack(mavlink2.MAVLink(None), force_mavlink1=True)
    assert our_decode(layout, mavlink1)[0] == wire.NOT_MAVLINK2


def test_a_payload_longer_than_the_message_is_rejected() -> None:
    """pymavlink cuts such a payload and accepts it; wire does not."""
    layout = wire.layout_by_name("HEARTBEAT")
    payload = CLASSES["HEARTBEAT"](1, 2, 3, 4, 5, 3).pack(mavlink2.MAVLink(None))[10:-2] + b"\x09"
    body = bytes([0xFD, len(payload), 0, 0, 0, 1, 1, 0, 0, 0]) + payload
    crc = mavlink2.x25crc(body[1:])
    crc.accumulate(bytes([layout.crc_extra]))
    packet = body + struct.pack("<H", crc.crc)
    assert parse(packet).custom_mode == 4  # arguments: type, autopilot, base_mode, custom_mode, ...
    assert our_decode(layout, packet)[0] == wire.PAYLOAD_TOO_LONG


def test_signed_packets_decode_with_their_flag() -> None:
    layout = wire.layout_by_name("SET_POSITION_TARGET_LOCAL_NED")
    values = random_values(layout, np.random.default_rng(9), 0.0)
    packet = pymavlink_pack(layout, values, 1, 1, 0, secret_key=bytes(range(32)), sign_outgoing=True,
                            link_id=3, timestamp=123456)
    assert packet[2] == wire.IFLAG_SIGNED and len(packet) == packet[1] + 12 + wire.SIGNATURE_LEN
    status, decoded = our_decode(layout, packet)
    assert status == wire.SIGNED and same_bits(decoded, pymavlink_fields(layout, parse(packet)))
    assert our_decode(layout, packet[:-1])[0] == wire.LENGTH_MISMATCH


def test_decode_refuses_buffers_that_do_not_fit() -> None:
    layout = wire.layout_by_name("ATTITUDE")
    packet = np.frombuffer(pymavlink_pack(layout, np.arange(7.0), 1, 1, 0), np.uint8).copy()
    short_values = np.zeros(layout.n_values - 1)
    assert wire.decode(layout.header, layout.table, packet, len(packet), short_values) == wire.BAD_BUFFERS
    assert wire.decode(layout.header, layout.table, packet, len(packet) + 1, np.zeros(7)) == wire.BAD_BUFFERS


def test_stream_splitting_with_packet_length_and_message_id() -> None:
    attitude, heartbeat = CLASSES["ATTITUDE"](1, 0.1, 0.2, 0.3, 0, 0, 0), CLASSES["HEARTBEAT"](1, 2, 3, 4, 5, 3)
    signer = mavlink2.MAVLink(None)
    signer.signing.secret_key, signer.signing.sign_outgoing = bytes(32), True
    packets = [attitude.pack(mavlink2.MAVLink(None)), heartbeat.pack(mavlink2.MAVLink(None), force_mavlink1=True),
               heartbeat.pack(signer)]
    stream = np.frombuffer(b"".join(packets), np.uint8).copy()
    start, found = 0, []
    while start < len(stream):
        length = wire.packet_length(stream, start, len(stream))
        found.append((length, wire.message_id(stream[start:start + length].copy(), length)))
        start += length
    assert found == [(len(packets[0]), 30), (len(packets[1]), 0), (len(packets[2]), 0)]
    assert wire.packet_length(stream, 0, 2) == 0 and wire.packet_length(stream, 1, len(stream)) == -1
    assert wire.message_id(stream, 3) == -1


# ---------------------------------------------------------------- compiled and plain Python give the same bytes

PLAIN_PYTHON_RUN = """
import json, sys
import numpy as np
from rvzcli.link import wire
cases = json.load(open(sys.argv[1]))
out, results = np.zeros(wire.MAX_PACKET_LEN, np.uint8), []
for name, value_bits in cases:  # float64 bit patterns: JSON would drop NaN signs and payloads
    layout = wire.layout_by_name(name)
    values = np.array(value_bits, np.uint64).view(np.float64)
    n = wire.encode(layout.header, layout.table, values, 3, 4, 5, out)
    decoded = np.zeros(layout.n_values)
    status = wire.decode(layout.header, layout.table, out, n, decoded) if n > 0 else None
    results.append([bytes(out[:max(n, 0)]).hex(), int(n), status if status is None else int(status),
                    decoded.view(np.uint64).tolist()])
json.dump(results, open(sys.argv[2], "w"))
"""


def test_plain_python_path_gives_the_same_bytes(tmp_path: Path) -> None:
    rng = np.random.default_rng(77)
    cases = [(name, random_values(wire.layout_by_name(name), rng, 0.25)) for name in ENGINE_MESSAGES for _ in range(8)]
    cases += [(name, random_values(wire.layout_by_name(name), rng, 0.0)) for name in sorted(CLASSES)[::4]]
    bit_patterns = [(name, values.view(np.uint64).tolist()) for name, values in cases]
    (tmp_path / "cases.json").write_text(json.dumps(bit_patterns))
    script = tmp_path / "plain.py"
    script.write_text(PLAIN_PYTHON_RUN)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, str(script), str(tmp_path / "cases.json"), str(tmp_path / "plain.json")],
                   env=env, check=True, timeout=120)
    plain = json.loads((tmp_path / "plain.json").read_text())
    out = np.zeros(wire.MAX_PACKET_LEN, np.uint8)
    refused = 0
    for (name, values), (hex_bytes, n_plain, status_plain, decoded_plain) in zip(cases, plain, strict=True):
        layout = wire.layout_by_name(name)
        n = wire.encode(layout.header, layout.table, values, 3, 4, 5, out)
        assert (n, bytes(out[:max(n, 0)]).hex()) == (n_plain, hex_bytes), name
        refused += n == wire.REFUSED
        if n > 0:
            decoded = np.zeros(layout.n_values)
            assert wire.decode(layout.header, layout.table, out, n, decoded) == status_plain == wire.UNSIGNED
            assert decoded.view(np.uint64).tolist() == decoded_plain, name
    assert 0 < refused < len(cases) // 2

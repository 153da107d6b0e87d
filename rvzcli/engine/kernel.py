"""Compiled (numba) twin of one link tick of `rvzcli.engine.loop.simulate`, with its plant substeps.

Every function mirrors a function of the plain path, named in its docstring, and evaluates the same
floating-point expressions in the same order (numba keeps IEEE semantics without fastmath), so the
state, the packets and the metrics come out equal to the reference loop's.

The MAVLink link stays real: each vehicle's telemetry is encoded into MAVLink 2 packets (the bytes
pymavlink would make: payload truncation, CRC-16/MCRF4XX with CRC_EXTRA), the controllers learn
the vehicles only by decoding those bytes (CRC checked, float32 values), and the vehicles obey only
the SET_POSITION_TARGET_LOCAL_NED packets they decode. Packets nobody reads (HEARTBEAT, ATTITUDE,
GLOBAL_POSITION_INT, STATUSTEXT)
are encoded and logged but not decoded, as in `rvzcli.link.bus.Link`.

State lives in flat arrays with the named offsets below, so it survives between calls (one call
per stretch of ticks: the driver reports progress and writes the tlog in between).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit
from numba import types as nt
from numba.extending import intrinsic

# ---------------------------------------------------------------- float parameters (array P)
P_DT, P_TICK = 0, 1
P_MASS, P_IX, P_IY, P_IZ, P_ARM, P_G = 2, 3, 4, 5, 6, 7
P_KP, P_KD, P_YKP, P_YKD, P_YAW_SP, P_COS_MAX_TILT, P_MAX_TILT = 8, 9, 10, 11, 12, 13, 14
P_XICR, P_X0 = 15, 16
P_RX, P_RY, P_LAND_Z, P_Z_TOL, P_XY_TOL, P_BOUND = 17, 18, 19, 20, 21, 22
P_FCR, P_Q = 23, 24
P_K1, P_K2, P_K3, P_K4 = 25, 26, 27, 28
P_K11, P_K12, P_K21, P_K22, P_KR = 29, 30, 31, 32, 33
P_DKP, P_DKD, P_TRIGGER, P_DLAND = 34, 35, 36, 37
# frames._tangent_plane(home): ECEF x0 y0 z0, then the east, north and up unit vectors (3 each)
P_HOME_ECEF, P_HOME_E, P_HOME_N, P_HOME_U = 38, 41, 44, 47
P_HOME_ALT = 50  # the home's altitude [m]
P_TWO = 51  # 2.0, read at run time so that `s ** P[P_TWO]` stays a libm pow call (CPython's s ** 2)
P_SIZE = 52

# ---------------------------------------------------------------- integer parameters (array IP)
I_SUBSTEPS, I_HB_EVERY, I_N_TICKS = 0, 1, 2
I_UAV_ID, I_UGV_ID, I_VEH_COMP, I_CTRL_COMP = 3, 4, 5, 6
I_UAV_MAVTYPE, I_UGV_MAVTYPE, I_CTRL_MAVTYPE = 7, 8, 9
I_VEH_AUTOPILOT, I_CTRL_AUTOPILOT, I_VEH_BASE_MODE, I_STATE_ACTIVE, I_MAVLINK_VERSION = 10, 11, 12, 13, 14
I_FRAME, I_MASK_ACCEL, I_MASK_VEL, I_CLEARANCE_PAPER = 15, 16, 17, 18
I_EPOCH_US, I_WRITE_TLOG = 19, 20
I_CRC_HB, I_CRC_LPN, I_CRC_ATT, I_CRC_SPT = 21, 22, 23, 24
I_CRC_GPI, I_CRC_STATUSTEXT, I_HOME, I_SEVERITY_NOTICE = 25, 26, 27, 28
I_TEXT_LEN, I_TEXT = 29, 30  # endpoints.DESCENT_STARTED_TEXT: its length, then its bytes (50 at most)
IP_SIZE = 80

# Controller kinds (array CT: one row [kind, system id] per controller endpoint, in link order).
CTRL_JOINT, CTRL_CONSENSUS_UGV, CTRL_CONSENSUS_UAV = 0, 1, 2

# ---------------------------------------------------------------- float state (array S)
S_UAV = 0  # 12 quadrotor states, rvzcli.models.quadrotor order
S_UGV = 12  # x, y, psi
S_UGV_LASTV = 15  # the UGV's velocity report (x, y), from the derivative after its last step
S_UAV_SP = 17  # held acceleration setpoint (paper frame)
S_UGV_SP = 20  # held velocity setpoint (paper frame)
S_HELD_UGV_FB, S_HELD_UGV_OA, S_HELD_UAV_FB, S_HELD_UAV_OA = 23, 26, 29, 32  # held commands, 3 each
S_CRUISE, S_STARTED_S = 35, 36  # descent: cruise altitude, time the descent started
S_EFF_UGV_C, S_EFF_UGV_T, S_EFF_UAV_C, S_EFF_UAV_T = 37, 38, 39, 40
S_DIST_UGV, S_DIST_UAV = 41, 42
S_T, S_LANDING_T = 43, 44
S_SIZE = 45

# ---------------------------------------------------------------- integer state (array IS)
IS_TERM, IS_PACKETS, IS_ACCEPTED = 0, 1, 2
IS_REJ_SOURCE, IS_REJ_FRAME, IS_REJ_MASK = 3, 4, 5
IS_HELD_UGV, IS_HELD_UAV, IS_CRUISE_SET, IS_STARTED = 6, 7, 8, 9
IS_COLL_WHO, IS_COLL_OBS, IS_DECODE_ERRORS = 10, 11, 12
IS_TLOG_BYTES, IS_TLOG_RECORDS = 13, 14
IS_ANNOUNCED = 15  # the descent's STATUSTEXT was sent (ControllerEndpoint.descent_announced)
# each sender's next MAVLink sequence number (its MAVLink instance's seq): UAV, UGV, then controllers
IS_SEQ, MAX_CONTROLLERS = 16, 2
IS_SIZE = IS_SEQ + 2 + MAX_CONTROLLERS

TERM_RUNNING, TERM_LANDED, TERM_COLLISION, TERM_DIVERGED = 0, 1, 2, 3

# MAVLink message ids and sizes
MSG_HEARTBEAT, MSG_ATTITUDE, MSG_LOCAL_POSITION_NED, MSG_SET_POSITION_TARGET = 0, 30, 32, 84
LEN_HEARTBEAT, LEN_ATTITUDE, LEN_LOCAL_POSITION_NED, LEN_SET_POSITION_TARGET = 9, 28, 28, 53
MSG_GLOBAL_POSITION_INT, MSG_STATUSTEXT = 33, 253
LEN_GLOBAL_POSITION_INT, LEN_STATUSTEXT = 28, 54
HEADER_LEN = 10
MAX_TICK_BYTES = 1024  # tlog bytes one tick can produce at most (2 vehicles, 2 controllers)

ROW_SIZE = 21  # rvzcli.engine.loop.TIMESERIES_COLUMNS
PAYLOAD_AT = 320  # where run_ticks' packet scratch keeps a decoded payload


def scratch() -> tuple[np.ndarray, ...]:
    """The scratch arrays run_ticks takes after `tbuf`: pkt, f32, u32, targets, CMD."""
    f32 = np.zeros(1, np.float32)
    return (np.zeros(PAYLOAD_AT + 64, np.uint8), f32, f32.view(np.uint32), np.zeros(2, np.int64),
            np.zeros((2, 6)))

TAU = 2.0 * math.pi


# Explicit signatures: each function is compiled once (at import, or loaded from numba's cache) and
# never specialised again. Without them numba compiles one version per constant argument at every
# call site (literal typing), which multiplied the compile time.
U8, F4, U4 = nt.uint8[::1], nt.float32[::1], nt.uint32[::1]
F8, F8_2, F8_3 = nt.float64[::1], nt.float64[:, ::1], nt.float64[:, :, ::1]
I8, I8_2 = nt.int64[::1], nt.int64[:, ::1]
i8, f8, b1, void = nt.int64, nt.float64, nt.boolean, nt.void


# ============================================================================ helpers

@njit(f8(f8, f8), cache=True)
def ieee_remainder(x: float, y: float) -> float:
    """math.remainder for y > 0 (CPython's m_remainder, exact); x itself when |x| < pi <= y / 2."""
    if abs(x) < math.pi:
        return x
    if not math.isfinite(x):
        return math.nan
    absx, absy = abs(x), abs(y)
    m = np.fmod(absx, absy)
    c = absy - m
    if m < c:
        r = m
    elif m > c:
        r = -c
    else:
        r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
    return math.copysign(1.0, x) * r


@njit(i8(f8), cache=True)
def round_half_even(x: float) -> int:
    """Python's round(x) for a float: nearest integer, ties to even (time_boot_ms, tlog stamps)."""
    return int(np.rint(x))


# ============================================================================ local ENU -> WGS-84

# frames' constants, and math.degrees' factor (CPython multiplies by 180 / pi)
WGS84_A_M, WGS84_E2 = 6378137.0, (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)
RAD_TO_DEG = 180.0 / math.pi


@intrinsic
def fused_multiply_add(typingctx, x, y, z):
    """x * y + z with one rounding (LLVM's fma: the CPU's instruction, or libm's fma without one)."""
    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fma = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fma, args)
    return nt.float64(nt.float64, nt.float64, nt.float64), codegen


@intrinsic
def _float_bits(typingctx, x):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return nt.int64(nt.float64), codegen


@intrinsic
def _bits_float(typingctx, bits):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return nt.float64(nt.int64), codegen


@njit(nt.UniTuple(f8, 2)(f8, f8), cache=True)
def exact_product(x: float, y: float) -> tuple[float, float]:
    """x * y and its rounding error, exactly (CPython's dl_mul; the same numbers as Dekker's product)."""
    z = x * y
    return z, fused_multiply_add(x, y, -z)


@njit(f8(f8), cache=True)
def frexp_scale(big: float) -> float:
    """ldexp(1.0, -e) for e = frexp(big)[1] (big > 0 finite): from the exponent bits where that is
    a normal number, else by frexp and ldexp."""
    biased = (_float_bits(big) >> 52) & 0x7FF
    if 1 <= biased <= 2044:  # big = 0.1f * 2**(biased - 1022): the scale's biased exponent is 2045 - biased
        return _bits_float((2045 - biased) << 52)
    _, max_e = math.frexp(big)
    return math.ldexp(1.0, -max_e)


DBL_MIN = 2.2250738585072014e-308  # the least normal double


@njit(f8(f8, f8, f8, f8), cache=True)
def _scaled_norm(a: float, b: float, c: float, big: float) -> float:
    """CPython's vector_norm for finite a, b, c >= 0 whose largest, big, is normal and non-zero."""
    scale = frexp_scale(big)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (a, b, c):
        hi, lo = exact_product(v * scale, v * scale)  # lossless scaling and squaring
        total = csum + hi  # lossless addition (CPython's dl_fast_sum)
        frac2 += (csum - total) + hi
        csum = total
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = exact_product(-h, h)
    total = csum + hi
    frac2 += (csum - total) + hi
    csum = total
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)  # differential correction
    return h / scale


@njit(f8(f8, f8, f8), cache=True)
def python_norm(x: float, y: float, z: float) -> float:
    """CPython 3.10+'s math.hypot(x, y, z), which is also math.dist's (its vector_norm, not libm's
    hypot nor a plain square root, which differ in the last bit now and then): lossless scaled
    squares summed with their error terms, then one differential correction. A zero z adds nothing,
    so python_norm(x, y, 0.0) is math.hypot(x, y)."""
    a, b, c = abs(x), abs(y), abs(z)
    if math.isinf(a) or math.isinf(b) or math.isinf(c):
        return math.inf
    if math.isnan(a) or math.isnan(b) or math.isnan(c):
        return math.nan
    big = max(a, max(b, c))
    if big == 0.0:
        return big
    if big < 2.0 ** -1024:  # CPython's frexp exponent below -1023: scale into the normal range first
        return DBL_MIN * _scaled_norm(a / DBL_MIN, b / DBL_MIN, c / DBL_MIN, big / DBL_MIN)
    return _scaled_norm(a, b, c, big)


@njit(f8(f8, f8), cache=True)
def python_hypot(x: float, y: float) -> float:
    """CPython's math.hypot(x, y)."""
    return python_norm(x, y, 0.0)


@njit(nt.UniTuple(f8, 3)(f8, f8, f8, F8), cache=True)
def enu_to_geodetic(de: float, dn: float, du: float, P: np.ndarray) -> tuple[float, float, float]:
    """frames.enu_to_geodetic: latitude, longitude [deg] and altitude [m] of the paper-frame point
    (de, dn, du) [m], through ECEF (frames._ecef_to_geodetic: the same 6 rounds, in the same order;
    `sin(lat) ** 2` is libm's pow, as in CPython, not a product)."""
    o, e, n, u = P_HOME_ECEF, P_HOME_E, P_HOME_N, P_HOME_U
    x = P[o] + de * P[e] + dn * P[n] + du * P[u]
    y = P[o + 1] + de * P[e + 1] + dn * P[n + 1] + du * P[u + 1]
    z = P[o + 2] + de * P[e + 2] + dn * P[n + 2] + du * P[u + 2]
    two = P[P_TWO]
    p = python_hypot(x, y)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    h = 0.0
    for _ in range(6):
        nr = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** two)
        h = p / math.cos(lat) - nr
        lat = math.atan2(z, p * (1.0 - WGS84_E2 * nr / (nr + h)))
    return lat * RAD_TO_DEG, math.atan2(y, x) * RAD_TO_DEG, h


@njit(i8(f8), cache=True)
def heading_cdeg(yaw_ned_rad: float) -> int:
    """GLOBAL_POSITION_INT's hdg: round(math.degrees(yaw) * 100) % 36000 (Python's modulo: >= 0)."""
    hdg = round_half_even(yaw_ned_rad * RAD_TO_DEG * 100.0) % 36000
    return hdg + 36000 if hdg < 0 else hdg


@njit(i8(f8), cache=True)
def int16_clamped(value: float) -> int:
    """endpoints._int16: round half to even, then clamp to int16."""
    return max(-32768, min(32767, round_half_even(value)))


# ============================================================================ MAVLink 2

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
    """MAVLink's checksum of pkt[1:end] (header after the magic byte, payload), then CRC_EXTRA."""
    crc = 0xFFFF
    for i in range(1, end):
        crc = (crc >> 8) ^ CRC_TABLE[(crc ^ int(pkt[i])) & 0xFF]
    return (crc >> 8) ^ CRC_TABLE[(crc ^ crc_extra) & 0xFF]


@njit(void(U8, i8, i8), cache=True)
def put_u32(buf: np.ndarray, off: int, v: int) -> None:
    buf[off] = v & 0xFF
    buf[off + 1] = (v >> 8) & 0xFF
    buf[off + 2] = (v >> 16) & 0xFF
    buf[off + 3] = (v >> 24) & 0xFF


@njit(void(U8, i8, f8, F4, U4), cache=True)
def put_f32(buf: np.ndarray, off: int, x: float, f32: np.ndarray, u32: np.ndarray) -> None:
    """Little-endian float32, rounded to nearest (struct '<f')."""
    f32[0] = x
    put_u32(buf, off, int(u32[0]))


@njit(f8(U8, i8, F4, U4), cache=True)
def get_f32(buf: np.ndarray, off: int, f32: np.ndarray, u32: np.ndarray) -> float:
    u32[0] = int(buf[off]) | int(buf[off + 1]) << 8 | int(buf[off + 2]) << 16 | int(buf[off + 3]) << 24
    return float(f32[0])


@njit(i8(U8, i8, i8, i8, i8, i8, i8), cache=True)
def finish_packet(pkt: np.ndarray, payload_len: int, sysid: int, compid: int, seq: int, msgid: int,
                  crc_extra: int) -> int:
    """Header and checksum around the payload already at pkt[10:], as pymavlink's _pack: MAVLink 2
    drops trailing zero payload bytes (keeping one); no signing; the sender's sequence number `seq`
    (endpoints.pack). Returns the length."""
    plen = payload_len
    while plen > 1 and pkt[HEADER_LEN + plen - 1] == 0:
        plen -= 1
    pkt[0] = 0xFD
    pkt[1] = plen
    pkt[2] = 0
    pkt[3] = 0
    pkt[4] = seq
    pkt[5] = sysid
    pkt[6] = compid
    pkt[7] = msgid & 0xFF
    pkt[8] = (msgid >> 8) & 0xFF
    pkt[9] = (msgid >> 16) & 0xFF
    end = HEADER_LEN + plen
    crc = packet_crc(pkt, end, crc_extra)
    pkt[end] = crc & 0xFF
    pkt[end + 1] = crc >> 8
    return end + 2


@njit(i8(U8, i8, i8, i8, i8, i8, i8, i8, i8, i8, i8), cache=True)
def encode_heartbeat(pkt: np.ndarray, sysid: int, compid: int, seq: int, mav_type: int, autopilot: int,
                     base_mode: int, custom_mode: int, system_status: int, mavlink_version: int,
                     crc_extra: int) -> int:
    """HEARTBEAT (id 0), payload '<IBBBBB'."""
    p = HEADER_LEN
    put_u32(pkt, p, custom_mode)
    pkt[p + 4] = mav_type
    pkt[p + 5] = autopilot
    pkt[p + 6] = base_mode
    pkt[p + 7] = system_status
    pkt[p + 8] = mavlink_version
    return finish_packet(pkt, LEN_HEARTBEAT, sysid, compid, seq, MSG_HEARTBEAT, crc_extra)


@njit(i8(U8, i8, i8, i8, i8, i8, f8, f8, f8, f8, f8, f8, i8, F4, U4), cache=True)
def encode_six_floats(pkt: np.ndarray, msgid: int, sysid: int, compid: int, seq: int, ms: int, a: float, b: float,
                      c: float, d: float, e: float, f: float, crc_extra: int, f32: np.ndarray,
                      u32: np.ndarray) -> int:
    """LOCAL_POSITION_NED (id 32: x y z vx vy vz) or ATTITUDE (id 30: roll pitch yaw and their rates),
    both payload '<Iffffff'."""
    p = HEADER_LEN
    put_u32(pkt, p, ms)
    put_f32(pkt, p + 4, a, f32, u32)
    put_f32(pkt, p + 8, b, f32, u32)
    put_f32(pkt, p + 12, c, f32, u32)
    put_f32(pkt, p + 16, d, f32, u32)
    put_f32(pkt, p + 20, e, f32, u32)
    put_f32(pkt, p + 24, f, f32, u32)
    return finish_packet(pkt, LEN_LOCAL_POSITION_NED, sysid, compid, seq, msgid, crc_extra)


@njit(i8(U8, i8, i8, i8, i8, i8, i8, i8, i8, f8, f8, f8, f8, f8, f8, i8, F4, U4), cache=True)
def encode_set_position_target(pkt: np.ndarray, sysid: int, compid: int, seq: int, ms: int, target_system: int,
                               target_component: int, frame: int, type_mask: int, vx: float, vy: float,
                               vz: float, afx: float, afy: float, afz: float, crc_extra: int, f32: np.ndarray,
                               u32: np.ndarray) -> int:
    """SET_POSITION_TARGET_LOCAL_NED (id 84), payload '<IfffffffffffHBBB'; position, yaw and yaw rate
    zero (the type masks rvz uses ignore them)."""
    p = HEADER_LEN
    put_u32(pkt, p, ms)
    for i in range(3):
        put_f32(pkt, p + 4 + 4 * i, 0.0, f32, u32)
    put_f32(pkt, p + 16, vx, f32, u32)
    put_f32(pkt, p + 20, vy, f32, u32)
    put_f32(pkt, p + 24, vz, f32, u32)
    put_f32(pkt, p + 28, afx, f32, u32)
    put_f32(pkt, p + 32, afy, f32, u32)
    put_f32(pkt, p + 36, afz, f32, u32)
    put_f32(pkt, p + 40, 0.0, f32, u32)
    put_f32(pkt, p + 44, 0.0, f32, u32)
    pkt[p + 48] = type_mask & 0xFF
    pkt[p + 49] = (type_mask >> 8) & 0xFF
    pkt[p + 50] = target_system
    pkt[p + 51] = target_component
    pkt[p + 52] = frame
    return finish_packet(pkt, LEN_SET_POSITION_TARGET, sysid, compid, seq, MSG_SET_POSITION_TARGET, crc_extra)


@njit(void(U8, i8, i8), cache=True)
def put_u16(buf: np.ndarray, off: int, v: int) -> None:
    buf[off] = v & 0xFF
    buf[off + 1] = (v >> 8) & 0xFF


@njit(i8(U8, i8, i8, i8, i8, i8, i8, i8, i8, i8, i8, i8, i8, i8), cache=True)
def encode_global_position_int(pkt: np.ndarray, sysid: int, compid: int, seq: int, ms: int, lat: int, lon: int,
                               alt: int, relative_alt: int, vx: int, vy: int, vz: int, hdg: int,
                               crc_extra: int) -> int:
    """GLOBAL_POSITION_INT (id 33), payload '<IiiiihhhH' (two's complement, little-endian)."""
    p = HEADER_LEN
    put_u32(pkt, p, ms)
    put_u32(pkt, p + 4, lat & 0xFFFFFFFF)
    put_u32(pkt, p + 8, lon & 0xFFFFFFFF)
    put_u32(pkt, p + 12, alt & 0xFFFFFFFF)
    put_u32(pkt, p + 16, relative_alt & 0xFFFFFFFF)
    put_u16(pkt, p + 20, vx & 0xFFFF)
    put_u16(pkt, p + 22, vy & 0xFFFF)
    put_u16(pkt, p + 24, vz & 0xFFFF)
    put_u16(pkt, p + 26, hdg & 0xFFFF)
    return finish_packet(pkt, LEN_GLOBAL_POSITION_INT, sysid, compid, seq, MSG_GLOBAL_POSITION_INT, crc_extra)


@njit(i8(U8, i8, i8, i8, i8, I8, i8, i8), cache=True)
def encode_statustext(pkt: np.ndarray, sysid: int, compid: int, seq: int, severity: int, text: np.ndarray,
                      text_len: int, crc_extra: int) -> int:
    """STATUSTEXT (id 253), payload '<B50sHB': severity, text[:text_len] zero-padded to 50 bytes,
    id 0 and chunk_seq 0 (pymavlink's statustext_encode defaults)."""
    p = HEADER_LEN
    pkt[p] = severity
    for i in range(50):
        pkt[p + 1 + i] = text[i] if i < text_len else 0
    pkt[p + 51] = 0
    pkt[p + 52] = 0
    pkt[p + 53] = 0
    return finish_packet(pkt, LEN_STATUSTEXT, sysid, compid, seq, MSG_STATUSTEXT, crc_extra)


@njit(b1(U8, i8, i8, i8, U8), cache=True)
def checked_payload(pkt: np.ndarray, n: int, crc_extra: int, full_len: int, payload: np.ndarray) -> bool:
    """Verify a MAVLink 2 packet (magic, flags, length, CRC) and copy its payload into `payload`,
    zero-padded to the message's full length (MAVLink 2 truncation), as pymavlink's decode."""
    if n < HEADER_LEN + 3 or pkt[0] != 0xFD or pkt[2] != 0:
        return False
    plen = int(pkt[1])
    if HEADER_LEN + plen + 2 != n or plen > full_len:
        return False
    crc = packet_crc(pkt, HEADER_LEN + plen, crc_extra)
    if (int(pkt[HEADER_LEN + plen]) | int(pkt[HEADER_LEN + plen + 1]) << 8) != crc:
        return False
    for i in range(full_len):
        payload[i] = pkt[HEADER_LEN + i] if i < plen else 0
    return True


# ============================================================================ plants and autopilots

T12, T3 = nt.UniTuple(f8, 12), nt.UniTuple(f8, 3)


@njit(T12(T12, F8, F8), cache=True)
def uav_rates(s: tuple, P: np.ndarray, sp: np.ndarray) -> tuple:
    """QuadrotorVehicle.closed_loop: uav_autopilot.autopilot_inputs, then quadrotor.derivative
    (each cosine and sine computed once and used by both: the same values)."""
    mass, g = P[P_MASS], P[P_G]
    max_tilt = P[P_MAX_TILT]
    phi, theta, psi = s[6], s[8], s[10]
    cphi, cth = math.cos(phi), math.cos(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    # autopilot_inputs
    tilt = max(cphi * cth, P[P_COS_MAX_TILT])
    u1 = max(mass * (sp[2] + g) / tilt, 0.0)
    scale = mass / max(u1, 1e-3 * mass * g)
    theta_d = min(max(scale * (cpsi * sp[0] + spsi * sp[1]), -max_tilt), max_tilt)
    phi_d = min(max(scale * (spsi * sp[0] - cpsi * sp[1]), -max_tilt), max_tilt)
    arm = P[P_ARM]
    kp, kd = P[P_KP], P[P_KD]
    ix, iy, iz = P[P_IX], P[P_IY], P[P_IZ]
    u2 = ix / arm * (kp * (phi_d - phi) - kd * s[7])
    u3 = iy / arm * (kp * (theta_d - theta) - kd * s[9])
    yaw_error = ieee_remainder(P[P_YAW_SP] - psi, TAU)
    u4 = iz / arm * (P[P_YKP] * yaw_error - P[P_YKD] * s[11])
    # derivative, eq. (2)-(3)
    phid, thetad, psid = s[7], s[9], s[11]
    sphi, sth = math.sin(phi), math.sin(theta)
    thrust_acc = u1 / mass
    ux = cphi * sth * cpsi + sphi * spsi
    uy = cphi * sth * spsi - sphi * cpsi
    return (s[1], ux * thrust_acc, s[3], uy * thrust_acc, s[5], cphi * cth * thrust_acc - g,
            phid, thetad * psid * (iy - iz) / ix + arm / ix * u2,
            thetad, phid * psid * (iz - ix) / iy + arm / iy * u3,
            psid, thetad * phid * (ix - iy) / iz + arm / iz * u4)


@njit(T3(T3, F8, F8), cache=True)
def ugv_rates(s: tuple, P: np.ndarray, sp: np.ndarray) -> tuple:
    """SkidSteerVehicle.closed_loop: ugv_autopilot.autopilot_inputs (eq. 9), skid_steer.derivative (eq. 8)."""
    c, sn = math.cos(s[2]), math.sin(s[2])
    v_x = c * sp[0] + sn * sp[1]
    w = (sn * sp[0] - c * sp[1]) / P[P_X0]
    x_icr = P[P_XICR]
    return (c * v_x + x_icr * sn * w, sn * v_x - x_icr * c * w, w)


@njit(T12(T12, f8, T12), cache=True)
def _step12(s: tuple, h: float, k: tuple) -> tuple:
    """s + h k, element-wise (RK4's stage state)."""
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4],
            s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7], s[8] + h * k[8], s[9] + h * k[9],
            s[10] + h * k[10], s[11] + h * k[11])


@njit(void(F8, f8, F8, F8), cache=True)
def rk4_uav(s: np.ndarray, dt: float, P: np.ndarray, sp: np.ndarray) -> None:
    """integrate.rk4_step on the UAV, in place (stages held in registers, not arrays)."""
    x = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11])
    k1 = uav_rates(x, P, sp)
    k2 = uav_rates(_step12(x, 0.5 * dt, k1), P, sp)
    k3 = uav_rates(_step12(x, 0.5 * dt, k2), P, sp)
    k4 = uav_rates(_step12(x, dt, k3), P, sp)
    sixth = dt / 6.0
    for i in range(12):
        s[i] = x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(void(F8, f8, F8, F8), cache=True)
def rk4_ugv(s: np.ndarray, dt: float, P: np.ndarray, sp: np.ndarray) -> None:
    """integrate.rk4_step on the UGV, in place."""
    x = (s[0], s[1], s[2])
    k1 = ugv_rates(x, P, sp)
    h = 0.5 * dt
    k2 = ugv_rates((x[0] + h * k1[0], x[1] + h * k1[1], x[2] + h * k1[2]), P, sp)
    k3 = ugv_rates((x[0] + h * k2[0], x[1] + h * k2[1], x[2] + h * k2[2]), P, sp)
    k4 = ugv_rates((x[0] + dt * k3[0], x[1] + dt * k3[1], x[2] + dt * k3[2]), P, sp)
    sixth = dt / 6.0
    for i in range(3):
        s[i] = x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


# ============================================================================ controllers

@njit(nt.UniTuple(f8, 3)(f8, f8, f8, F8_2, F8, b1), cache=True)
def virtual_force(x: float, y: float, z: float, OBS: np.ndarray, P: np.ndarray,
                  paper_clearance: bool) -> tuple[float, float, float]:
    """avoidance.virtual_force (eq. 11-12) at (x, y, z)."""
    fx = fy = fz = 0.0
    q = P[P_Q]
    for i in range(OBS.shape[0]):
        ox, oy, oz, r = OBS[i, 0], OBS[i, 1], OBS[i, 2], OBS[i, 3]
        dx = x - ox
        dy = y - oy
        dz = z - oz
        centre = math.sqrt(dx * dx + dy * dy + dz * dz)
        d = centre - (r * r if paper_clearance else r)
        if not 0.0 < d < q:
            continue
        gain = P[P_FCR] / (d * d) * (1.0 / d - 1.0 / q) / d
        fx += gain * (x - ox)
        fy += gain * (y - oy)
        fz += gain * (z - oz)
    return fx, fy, fz


@njit(void(f8, f8, f8, f8, F8_2, F8, b1, F8_2, i8), cache=True)
def ugv_command(x: float, y: float, fbx: float, fby: float, OBS: np.ndarray, P: np.ndarray, paper: bool,
                CMD: np.ndarray, c: int) -> None:
    """control.base.UgvChannel.command: feedback plus the planar virtual force (UGV at z = 0), into
    command slot c: CMD[c] = feedback x y z, avoidance x y z."""
    fx, fy, _ = virtual_force(x, y, 0.0, OBS, P, paper)
    CMD[c, 0] = fbx
    CMD[c, 1] = fby
    CMD[c, 2] = 0.0
    CMD[c, 3] = fx
    CMD[c, 4] = fy
    CMD[c, 5] = 0.0


@njit(void(f8, F8_3, i8, f8, f8, F8_2, F8, b1, F8, I8, F8_2, i8), cache=True)
def uav_command(t: float, KN: np.ndarray, ci: int, fbx: float, fby: float, OBS: np.ndarray, P: np.ndarray,
                paper: bool, S: np.ndarray, IS: np.ndarray, CMD: np.ndarray, c: int) -> None:
    """control.base.UavChannel.command, with control.descent.Descent.vertical_acceleration, from
    what controller ci knows (KN[ci, 0] the UAV, KN[ci, 1] the UGV), into command slot c."""
    ax, ay, az, zdot = KN[ci, 0, 0], KN[ci, 0, 1], KN[ci, 0, 2], KN[ci, 0, 5]
    separation = python_hypot(ax - KN[ci, 1, 0], ay - KN[ci, 1, 1])  # control.base's math.hypot
    if IS[IS_CRUISE_SET] == 0:
        S[S_CRUISE] = az
        IS[IS_CRUISE_SET] = 1
    if IS[IS_STARTED] == 0 and separation < P[P_TRIGGER]:
        S[S_STARTED_S] = t
        IS[IS_STARTED] = 1
    target = P[P_DLAND] if IS[IS_STARTED] != 0 else S[S_CRUISE]
    vertical = P[P_DKP] * (target - az) - P[P_DKD] * zdot
    fx, fy, fz = virtual_force(ax, ay, az, OBS, P, paper)
    CMD[c, 0] = fbx
    CMD[c, 1] = fby
    CMD[c, 2] = vertical
    CMD[c, 3] = fx
    CMD[c, 4] = fy
    CMD[c, 5] = fz


@njit(i8(i8, i8, f8, F8_3, I8_2, F8_2, F8, I8, F8, I8, I8, F8_2), cache=True)
def controller_update(kind: int, ci: int, t: float, KN: np.ndarray, KF: np.ndarray, OBS: np.ndarray,
                      P: np.ndarray, IP: np.ndarray, S: np.ndarray, IS: np.ndarray, targets: np.ndarray,
                      CMD: np.ndarray) -> int:
    """Controller.update of the joint controller (eq. 13-15) or one consensus controller (eq. 16-18),
    endpoint ci: its commands' target systems into targets, their parts into CMD; returns how many
    (none while it lacks telemetry). KN[ci, 0] is its decoded report of the UAV, KN[ci, 1] of the
    UGV: x y z vx vy vz."""
    if KF[ci, 0] == 0 or KF[ci, 1] == 0:
        return 0
    paper = IP[I_CLEARANCE_PAPER] != 0
    gx, gy = KN[ci, 1, 0], KN[ci, 1, 1]
    if kind == CTRL_JOINT:
        vg0 = vg1 = va0 = va1 = 0.0
        for axis in range(2):
            e = KN[ci, 0, axis] - KN[ci, 1, axis]
            xdot_a = KN[ci, 0, 3 + axis]
            r_axis = P[P_RX] if axis == 0 else P[P_RY]
            rendezvous_pull = P[P_KR] * (r_axis - KN[ci, 1, axis])
            v_g = -(P[P_K11] * e + P[P_K12] * xdot_a) + rendezvous_pull
            v_a = -(P[P_K21] * e + P[P_K22] * xdot_a)
            if axis == 0:
                vg0, va0 = v_g, v_a
            else:
                vg1, va1 = v_g, v_a
        targets[0] = IP[I_UGV_ID]
        ugv_command(gx, gy, vg0, vg1, OBS, P, paper, CMD, 0)
        targets[1] = IP[I_UAV_ID]
        uav_command(t, KN, ci, va0, va1, OBS, P, paper, S, IS, CMD, 1)
        return 2
    ax, ay = KN[ci, 0, 0], KN[ci, 0, 1]
    if kind == CTRL_CONSENSUS_UGV:
        k1, k2 = P[P_K1], P[P_K2]
        u0 = k1 * (ax - gx) + k2 * (P[P_RX] - gx)
        u1 = k1 * (ay - gy) + k2 * (P[P_RY] - gy)
        targets[0] = IP[I_UGV_ID]
        ugv_command(gx, gy, u0, u1, OBS, P, paper, CMD, 0)
        return 1
    k3, k4 = P[P_K3], P[P_K4]
    u0 = k3 * (gx - ax) - k4 * KN[ci, 0, 3]
    u1 = k3 * (gy - ay) - k4 * KN[ci, 0, 4]
    targets[0] = IP[I_UAV_ID]
    uav_command(t, KN, ci, u0, u1, OBS, P, paper, S, IS, CMD, 0)
    return 1


# ============================================================================ the link

@njit(i8(I8, i8), cache=True)
def next_seq(IS: np.ndarray, sender: int) -> int:
    """The sender's sequence number for its next packet, which then advances mod 256 (endpoints.pack)."""
    seq = IS[IS_SEQ + sender]
    IS[IS_SEQ + sender] = (seq + 1) % 256
    return seq


@njit(void(U8, i8, i8, I8, I8, U8), cache=True)
def log_packet(pkt: np.ndarray, n: int, stamp: int, IP: np.ndarray, IS: np.ndarray, tbuf: np.ndarray) -> None:
    """Link.transmit's bookkeeping: count the packet and append its tlog record (stamp, packet)."""
    IS[IS_PACKETS] += 1
    if IP[I_WRITE_TLOG] == 0:
        return
    o = IS[IS_TLOG_BYTES]
    for i in range(8):
        tbuf[o + i] = (stamp >> (56 - 8 * i)) & 0xFF
    for i in range(n):
        tbuf[o + 8 + i] = pkt[i]
    IS[IS_TLOG_BYTES] = o + 8 + n
    IS[IS_TLOG_RECORDS] += 1


@njit(void(U8, i8, I8, I8, F8_3, I8_2, U8, F4, U4), cache=True)
def deliver_local_position(pkt: np.ndarray, n: int, IP: np.ndarray, IS: np.ndarray, KN: np.ndarray,
                           KF: np.ndarray, payload: np.ndarray, f32: np.ndarray, u32: np.ndarray) -> None:
    """The link decoding LOCAL_POSITION_NED once, and every ControllerEndpoint.receive keeping it (ENU)."""
    if not checked_payload(pkt, n, IP[I_CRC_LPN], LEN_LOCAL_POSITION_NED, payload):
        IS[IS_DECODE_ERRORS] += 1
        return
    source = int(pkt[5])
    if source == IP[I_UAV_ID]:
        vi = 0
    elif source == IP[I_UGV_ID]:
        vi = 1
    else:
        return
    x, y, z = get_f32(payload, 4, f32, u32), get_f32(payload, 8, f32, u32), get_f32(payload, 12, f32, u32)
    vx, vy, vz = get_f32(payload, 16, f32, u32), get_f32(payload, 20, f32, u32), get_f32(payload, 24, f32, u32)
    for ci in range(KN.shape[0]):
        KN[ci, vi, 0] = y
        KN[ci, vi, 1] = x
        KN[ci, vi, 2] = -z
        KN[ci, vi, 3] = vy
        KN[ci, vi, 4] = vx
        KN[ci, vi, 5] = -vz
        KF[ci, vi] = 1


@njit(void(U8, i8, I8, I8, I8_2, F8, U8, F4, U4), cache=True)
def deliver_set_position_target(pkt: np.ndarray, n: int, IP: np.ndarray, IS: np.ndarray, CT: np.ndarray,
                                S: np.ndarray, payload: np.ndarray, f32: np.ndarray, u32: np.ndarray) -> None:
    """The link decoding SET_POSITION_TARGET_LOCAL_NED once, and each VehicleEndpoint.receive: addressed
    to it, from one of its controllers, local NED frame, its type_mask; then the vehicle holds it (ENU)."""
    if not checked_payload(pkt, n, IP[I_CRC_SPT], LEN_SET_POSITION_TARGET, payload):
        IS[IS_DECODE_ERRORS] += 1
        return
    source = int(pkt[5])
    target = int(payload[50])
    frame = int(payload[52])
    type_mask = int(payload[48]) | int(payload[49]) << 8
    for vi in range(2):
        if target != (IP[I_UAV_ID] if vi == 0 else IP[I_UGV_ID]):
            continue
        known_source = False
        for ci in range(CT.shape[0]):
            if CT[ci, 1] == source:
                known_source = True
        if not known_source:
            IS[IS_REJ_SOURCE] += 1
            continue
        if frame != IP[I_FRAME]:
            IS[IS_REJ_FRAME] += 1
            continue
        if type_mask != (IP[I_MASK_ACCEL] if vi == 0 else IP[I_MASK_VEL]):
            IS[IS_REJ_MASK] += 1
            continue
        off = 28 if vi == 0 else 16  # afx afy afz for the UAV, vx vy vz for the UGV
        dst = S_UAV_SP if vi == 0 else S_UGV_SP
        north, east, down = get_f32(payload, off, f32, u32), get_f32(payload, off + 4, f32, u32), \
            get_f32(payload, off + 8, f32, u32)
        S[dst] = east
        S[dst + 1] = north
        S[dst + 2] = -down
        IS[IS_ACCEPTED] += 1


@njit(void(i8, f8, b1, i8, F8, I8, F8, I8, F8_3, I8_2, U8, U8, U8, F4, U4), cache=True)
def vehicle_report(vi: int, t: float, heartbeat: bool, stamp: int, P: np.ndarray, IP: np.ndarray, S: np.ndarray,
                   IS: np.ndarray, KN: np.ndarray, KF: np.ndarray, pkt: np.ndarray, tbuf: np.ndarray,
                   payload: np.ndarray, f32: np.ndarray, u32: np.ndarray) -> None:
    """VehicleEndpoint.telemetry_packets and their Link.transmit: HEARTBEAT (when due),
    LOCAL_POSITION_NED, ATTITUDE and (given a home) GLOBAL_POSITION_INT, in NED
    (rvzcli.core.frames: N = y, E = x, D = -z)."""
    ms = round_half_even(t * 1000.0) & 0xFFFFFFFF
    if vi == 0:
        sysid, mav_type = IP[I_UAV_ID], IP[I_UAV_MAVTYPE]
        px, py, pz = S[S_UAV + 0], S[S_UAV + 2], S[S_UAV + 4]
        vx, vy, vz = S[S_UAV + 1], S[S_UAV + 3], S[S_UAV + 5]
        roll, pitch, yaw = S[S_UAV + 6], S[S_UAV + 8], S[S_UAV + 10]
    else:
        sysid, mav_type = IP[I_UGV_ID], IP[I_UGV_MAVTYPE]
        px, py, pz = S[S_UGV], S[S_UGV + 1], 0.0
        vx, vy, vz = S[S_UGV_LASTV], S[S_UGV_LASTV + 1], 0.0
        roll, pitch, yaw = 0.0, 0.0, S[S_UGV + 2]
    comp = IP[I_VEH_COMP]
    if heartbeat:
        n = encode_heartbeat(pkt, sysid, comp, next_seq(IS, vi), mav_type, IP[I_VEH_AUTOPILOT],
                             IP[I_VEH_BASE_MODE], 0, IP[I_STATE_ACTIVE], IP[I_MAVLINK_VERSION], IP[I_CRC_HB])
        log_packet(pkt, n, stamp, IP, IS, tbuf)
    n = encode_six_floats(pkt, MSG_LOCAL_POSITION_NED, sysid, comp, next_seq(IS, vi), ms, py, px, -pz,
                          vy, vx, -vz, IP[I_CRC_LPN], f32, u32)
    log_packet(pkt, n, stamp, IP, IS, tbuf)
    deliver_local_position(pkt, n, IP, IS, KN, KF, payload, f32, u32)
    yaw_ned = ieee_remainder(math.pi / 2.0 - yaw, TAU)  # frames.heading_enu_to_ned
    n = encode_six_floats(pkt, MSG_ATTITUDE, sysid, comp, next_seq(IS, vi), ms, roll, -pitch, yaw_ned,
                          0.0, 0.0, 0.0, IP[I_CRC_ATT], f32, u32)
    log_packet(pkt, n, stamp, IP, IS, tbuf)  # nobody reads ATTITUDE: logged, not decoded
    if IP[I_HOME] != 0:  # endpoints.global_position_int_fields, from the float64 values; not decoded
        lat, lon, alt = enu_to_geodetic(px, py, pz, P)
        n = encode_global_position_int(
            pkt, sysid, comp, next_seq(IS, vi), ms, round_half_even(lat * 1e7), round_half_even(lon * 1e7),
            round_half_even(alt * 1000.0), round_half_even((alt - P[P_HOME_ALT]) * 1000.0),
            int16_clamped(vy * 100.0), int16_clamped(vx * 100.0), int16_clamped(-vz * 100.0),
            heading_cdeg(yaw_ned), IP[I_CRC_GPI])
        log_packet(pkt, n, stamp, IP, IS, tbuf)


@njit(void(i8, f8, b1, i8, F8_2, F8, I8, I8_2, F8, I8, F8_3, I8_2, U8, U8, U8, F4, U4, I8, F8_2), cache=True)
def controller_turn(ci: int, t: float, heartbeat: bool, stamp: int, OBS: np.ndarray, P: np.ndarray,
                    IP: np.ndarray, CT: np.ndarray, S: np.ndarray, IS: np.ndarray, KN: np.ndarray,
                    KF: np.ndarray, pkt: np.ndarray, tbuf: np.ndarray, payload: np.ndarray, f32: np.ndarray,
                    u32: np.ndarray, targets: np.ndarray, CMD: np.ndarray) -> None:
    """One controller endpoint's turn in the tick: update, HEARTBEAT (when due) and
    ControllerEndpoint.command_packets (setpoints, then the descent's STATUSTEXT once) on the link,
    then the loop's `held` commands."""
    kind, sysid = CT[ci, 0], CT[ci, 1]
    count = controller_update(kind, ci, t, KN, KF, OBS, P, IP, S, IS, targets, CMD)
    comp = IP[I_CTRL_COMP]
    if heartbeat:
        n = encode_heartbeat(pkt, sysid, comp, next_seq(IS, 2 + ci), IP[I_CTRL_MAVTYPE], IP[I_CTRL_AUTOPILOT],
                             0, 0, IP[I_STATE_ACTIVE], IP[I_MAVLINK_VERSION], IP[I_CRC_HB])
        log_packet(pkt, n, stamp, IP, IS, tbuf)
    ms = round_half_even(t * 1000.0) & 0xFFFFFFFF
    for c in range(count):
        # Command.total, then frames.enu_to_ned: N = y, E = x, D = -z
        t0, t1, t2 = CMD[c, 0] + CMD[c, 3], CMD[c, 1] + CMD[c, 4], CMD[c, 2] + CMD[c, 5]
        north, east, down = t1, t0, -t2
        if targets[c] == IP[I_UAV_ID]:  # acceleration setpoint
            n = encode_set_position_target(pkt, sysid, comp, next_seq(IS, 2 + ci), ms, targets[c],
                                           IP[I_VEH_COMP], IP[I_FRAME], IP[I_MASK_ACCEL], 0.0, 0.0, 0.0,
                                           north, east, down, IP[I_CRC_SPT], f32, u32)
        else:  # velocity setpoint
            n = encode_set_position_target(pkt, sysid, comp, next_seq(IS, 2 + ci), ms, targets[c],
                                           IP[I_VEH_COMP], IP[I_FRAME], IP[I_MASK_VEL], north, east, down,
                                           0.0, 0.0, 0.0, IP[I_CRC_SPT], f32, u32)
        log_packet(pkt, n, stamp, IP, IS, tbuf)
        deliver_set_position_target(pkt, n, IP, IS, CT, S, payload, f32, u32)
    # the descent's announcement, once, by the controller that runs the descent (not the UGV's)
    if kind != CTRL_CONSENSUS_UGV and IS[IS_STARTED] != 0 and IS[IS_ANNOUNCED] == 0:
        IS[IS_ANNOUNCED] = 1
        n = encode_statustext(pkt, sysid, comp, next_seq(IS, 2 + ci), IP[I_SEVERITY_NOTICE],
                              IP[I_TEXT:I_TEXT + 50], IP[I_TEXT_LEN], IP[I_CRC_STATUSTEXT])
        log_packet(pkt, n, stamp, IP, IS, tbuf)  # nobody reads STATUSTEXT: logged, not decoded
    for c in range(count):
        if targets[c] == IP[I_UGV_ID]:
            base_fb, base_oa, flag = S_HELD_UGV_FB, S_HELD_UGV_OA, IS_HELD_UGV
        else:
            base_fb, base_oa, flag = S_HELD_UAV_FB, S_HELD_UAV_OA, IS_HELD_UAV
        for i in range(3):
            S[base_fb + i] = CMD[c, i]
            S[base_oa + i] = CMD[c, 3 + i]
        IS[flag] = 1


# ============================================================================ metrics

@njit(i8(F8, F8_2, F8_2), cache=True)
def check_clearance(S: np.ndarray, OBS: np.ndarray, MINC: np.ndarray) -> int:
    """MetricsAccumulator.check_clearance: least clearances into MINC (row 0 UAV, 1 UGV); returns
    2 * obstacle + who (0 UAV, 1 UGV) of the first collision, or -1."""
    hit = -1
    ax, ay, az = S[S_UAV + 0], S[S_UAV + 2], S[S_UAV + 4]
    gx, gy = S[S_UGV], S[S_UGV + 1]
    for i in range(OBS.shape[0]):
        ox, oy, oz, r = OBS[i, 0], OBS[i, 1], OBS[i, 2], OBS[i, 3]
        for who in range(2):
            if who == 0:
                dx, dy, dz = ax - ox, ay - oy, az - oz
            else:
                dx, dy, dz = gx - ox, gy - oy, 0.0 - oz
            # math.dist, exactly as CPython; a plain square root (within 3 ulp of it) first rules out the
            # common case, no new least clearance and no collision, without the exact norm's cost
            lower = math.sqrt(dx * dx + dy * dy + dz * dz) * (1.0 - 1e-13) - r
            if lower >= MINC[who, i] and lower >= 0.0:
                continue
            c = python_norm(dx, dy, dz) - r
            if c < MINC[who, i]:
                MINC[who, i] = c
            if c < 0.0 and hit < 0:
                hit = 2 * i + who
    return hit


# ============================================================================ the tick loop

@njit(i8(i8, i8, F8, I8, F8_2, I8_2, F8, I8, F8_3, I8_2, F8_2, F8_2, U8, U8, F4, U4, I8, F8_2), cache=True)
def run_ticks(k_start: int, k_end: int, P: np.ndarray, IP: np.ndarray, OBS: np.ndarray, CT: np.ndarray,
              S: np.ndarray, IS: np.ndarray, KN: np.ndarray, KF: np.ndarray, MINC: np.ndarray,
              rows: np.ndarray, tbuf: np.ndarray, pkt: np.ndarray, f32: np.ndarray, u32: np.ndarray,
              targets: np.ndarray, CMD: np.ndarray) -> int:
    """Ticks k_start..k_end-1 of rvzcli.engine.loop.simulate_plain; stops early when the run ends (IS[IS_TERM]).
    rows[k] gets tick k's timeseries row; tlog records are appended to tbuf from IS[IS_TLOG_BYTES].
    Returns the next tick to run. Scratch (see `scratch()`): pkt (a packet, then a payload from
    PAYLOAD_AT), f32 and its uint32 view u32, targets and CMD (a controller's commands: their target
    systems, and per command its feedback x y z and avoidance x y z)."""
    payload = pkt[PAYLOAD_AT:]
    uav = S[S_UAV:S_UAV + 12]
    ugv = S[S_UGV:S_UGV + 3]
    uav_sp = S[S_UAV_SP:S_UAV_SP + 3]
    ugv_sp = S[S_UGV_SP:S_UGV_SP + 3]
    dt, tick = P[P_DT], P[P_TICK]
    substeps, hb_every = IP[I_SUBSTEPS], IP[I_HB_EVERY]
    landing_z, z_tol, xy_tol, bound = P[P_LAND_Z], P[P_Z_TOL], P[P_XY_TOL], P[P_BOUND]
    for k in range(k_start, k_end):
        t = k * tick
        heartbeat = k % hb_every == 0
        stamp = (IP[I_EPOCH_US] + round_half_even(t * 1e6)) & ~3  # tlog.tlog_timestamp_us
        for vi in range(2):
            vehicle_report(vi, t, heartbeat, stamp, P, IP, S, IS, KN, KF, pkt, tbuf, payload, f32, u32)
        for ci in range(CT.shape[0]):
            controller_turn(ci, t, heartbeat, stamp, OBS, P, IP, CT, S, IS, KN, KF, pkt, tbuf, payload,
                            f32, u32, targets, CMD)
        # the timeseries row (sim._row)
        ax, ay, az, gx, gy = uav[0], uav[2], uav[4], ugv[0], ugv[1]
        row = rows[k]
        row[0] = t
        row[1] = ax
        row[2] = ay
        row[3] = az
        row[4] = gx
        row[5] = gy
        row[6] = ugv[2]
        row[7] = ax - gx
        row[8] = ay - gy
        row[9] = P[P_RX] - gx
        row[10] = P[P_RY] - gy
        row[11] = S[S_HELD_UGV_FB]
        row[12] = S[S_HELD_UGV_FB + 1]
        row[13] = S[S_HELD_UGV_OA]
        row[14] = S[S_HELD_UGV_OA + 1]
        for i in range(3):
            row[15 + i] = S[S_HELD_UAV_FB + i]
            row[18 + i] = S[S_HELD_UAV_OA + i]
        # the efforts integrate the held commands (zero before the first)
        g_fb0, g_fb1 = S[S_HELD_UGV_FB], S[S_HELD_UGV_FB + 1]
        g_t0, g_t1 = g_fb0 + S[S_HELD_UGV_OA], g_fb1 + S[S_HELD_UGV_OA + 1]
        a_fb0, a_fb1 = S[S_HELD_UAV_FB], S[S_HELD_UAV_FB + 1]
        a_t0, a_t1 = a_fb0 + S[S_HELD_UAV_OA], a_fb1 + S[S_HELD_UAV_OA + 1]
        for j in range(substeps):
            pa0x, pa0y, pa0z, pg0x, pg0y = uav[0], uav[2], uav[4], ugv[0], ugv[1]
            rk4_uav(uav, dt, P, uav_sp)
            rk4_ugv(ugv, dt, P, ugv_sp)
            t = k * tick + (j + 1) * dt
            S[S_T] = t
            ax, ay, az, gx, gy = uav[0], uav[2], uav[4], ugv[0], ugv[1]
            # MetricsAccumulator.add_efforts and add_motion
            S[S_EFF_UGV_C] += (g_fb0 * g_fb0 + g_fb1 * g_fb1) * dt
            S[S_EFF_UGV_T] += (g_t0 * g_t0 + g_t1 * g_t1) * dt
            S[S_EFF_UAV_C] += (a_fb0 * a_fb0 + a_fb1 * a_fb1) * dt
            S[S_EFF_UAV_T] += (a_t0 * a_t0 + a_t1 * a_t1) * dt
            S[S_DIST_UAV] += python_norm(ax - pa0x, ay - pa0y, az - pa0z)  # math.dist
            S[S_DIST_UGV] += python_hypot(gx - pg0x, gy - pg0y)
            # termination, in the plain loop's order: divergence, collision, landing
            finite = True
            for i in range(12):
                finite = finite and math.isfinite(uav[i])
            for i in range(3):
                finite = finite and math.isfinite(ugv[i])
            if not finite or abs(ax) > bound or abs(ay) > bound or abs(az) > bound or abs(gx) > bound \
                    or abs(gy) > bound:
                IS[IS_TERM] = TERM_DIVERGED
                return k + 1
            hit = check_clearance(S, OBS, MINC)
            if hit >= 0:
                IS[IS_TERM] = TERM_COLLISION
                IS[IS_COLL_OBS] = hit // 2
                IS[IS_COLL_WHO] = hit % 2
                return k + 1
            if abs(az - landing_z) < z_tol and python_hypot(ax - gx, ay - gy) < xy_tol:  # cheap test first
                IS[IS_TERM] = TERM_LANDED
                S[S_LANDING_T] = t
                return k + 1
        # SkidSteerVehicle.step keeps the derivative after its step for its velocity report
        velocity = ugv_rates((ugv[0], ugv[1], ugv[2]), P, ugv_sp)
        S[S_UGV_LASTV] = velocity[0]
        S[S_UGV_LASTV + 1] = velocity[1]
    return k_end


# ============================================================================ component timings
# For `rvz bench`: the profiler cannot see inside the kernel, so its parts are timed alone.

@njit(cache=True)
def time_plant(n: int, P: np.ndarray, S: np.ndarray) -> float:
    """n RK4 steps of both vehicles with their autopilots, on a copy of the state."""
    s = S.copy()
    uav, ugv = s[S_UAV:S_UAV + 12], s[S_UGV:S_UGV + 3]
    uav_sp, ugv_sp = s[S_UAV_SP:S_UAV_SP + 3], s[S_UGV_SP:S_UGV_SP + 3]
    for _ in range(n):
        rk4_uav(uav, P[P_DT], P, uav_sp)
        rk4_ugv(ugv, P[P_DT], P, ugv_sp)
    return uav[0] + ugv[0]


@njit(cache=True)
def time_controllers(n: int, P: np.ndarray, IP: np.ndarray, OBS: np.ndarray, CT: np.ndarray, S: np.ndarray,
                     IS: np.ndarray, KN: np.ndarray, KF: np.ndarray) -> float:
    """n link ticks of every controller's update (with avoidance and descent), without packets."""
    s, i_s = S.copy(), IS.copy()
    targets, cmd = np.zeros(2, np.int64), np.zeros((2, 6))
    acc = 0.0
    for k in range(n):
        for ci in range(CT.shape[0]):
            controller_update(CT[ci, 0], ci, k * P[P_TICK], KN, KF, OBS, P, IP, s, i_s, targets, cmd)
            acc += cmd[0, 0]
    return acc


@njit(cache=True)
def time_avoidance(n: int, P: np.ndarray, IP: np.ndarray, OBS: np.ndarray, KN: np.ndarray) -> float:
    """n evaluations of the virtual force at the UAV's last known position."""
    acc = 0.0
    for _ in range(n):
        fx, _, _ = virtual_force(KN[0, 0, 0], KN[0, 0, 1], KN[0, 0, 2], OBS, P, IP[I_CLEARANCE_PAPER] != 0)
        acc += fx
    return acc


@njit(cache=True)
def time_mavlink(n_encode: int, n_decode: int, IP: np.ndarray) -> int:
    """n_encode LOCAL_POSITION_NED encodings, then n_decode CRC-checked decodings of one."""
    pkt, payload = np.zeros(300, np.uint8), np.zeros(64, np.uint8)
    f32 = np.zeros(1, np.float32)
    u32 = f32.view(np.uint32)
    n = 0
    for i in range(n_encode):
        n = encode_six_floats(pkt, MSG_LOCAL_POSITION_NED, 1, 1, i % 256, i, 1.0 + i, 2.0, -3.0, 0.1, 0.2, 0.3,
                              IP[I_CRC_LPN], f32, u32)
    ok = 0
    for _ in range(n_decode):
        if checked_payload(pkt, n, IP[I_CRC_LPN], LEN_LOCAL_POSITION_NED, payload):
            ok += int(payload[4])
    return ok

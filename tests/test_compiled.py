"""The compiled engine is the plain loop, faster: same packets (bytes), same rows, same metrics.

The plain loop (`Engine.PLAIN`, every participant a Python object, every packet made by pymavlink)
is the reference; the kernel must reproduce it, and must step aside rather than differ.
"""

from __future__ import annotations

import math
import random
import warnings

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from conftest import scenario, shortened
from rvzcli.core import frames
from rvzcli.core.errors import RvzError
from rvzcli.core.signals import Telemetry
from rvzcli.engine import compiled as engine
from rvzcli.engine.compiled import CompiledEngineWarning, MemoryTlog
from rvzcli.engine.loop import ControllerChoice, Engine, simulate
from rvzcli.link import endpoints

K = engine._kernel()  # the tests of this file need numba; the fallback tests below simulate its absence
RUNS = [(n, c) for n in (1, 2) for c in ControllerChoice]


@pytest.fixture(scope="module")
def both_engines() -> dict[tuple[int, ControllerChoice], tuple]:
    """The four runs of `rvz compare` on each engine, with their tlogs (in memory)."""
    out = {}
    for n, choice in RUNS:
        runs = []
        for which in (Engine.PLAIN, Engine.COMPILED):
            tlog = MemoryTlog()
            runs.append((simulate(scenario(n), choice, tlog, engine=which), tlog.getvalue()))
        out[(n, choice)] = tuple(runs)
    return out


@pytest.mark.parametrize(("n", "choice"), RUNS)
def test_landing_times_and_efforts_stay_within_0_1_percent_of_the_plain_loop(both_engines, n, choice):
    (plain, _), (compiled, _) = both_engines[(n, choice)]
    p, c = plain.metrics, compiled.metrics
    assert p.termination is c.termination
    assert p.landing_time_s is not None and c.landing_time_s is not None
    for name in ("landing_time_s", "effort_ugv_total", "effort_ugv_controller", "effort_uav_total",
                 "effort_uav_controller", "distance_ugv_m", "distance_uav_m", "descent_start_s"):
        assert getattr(c, name) == pytest.approx(getattr(p, name), rel=1e-3), name
    # Stronger than the tolerance: the same expressions in the same order (math.dist and math.hypot
    # as CPython computes them) give the same numbers, every metric to the last bit.
    assert c == p


@pytest.mark.parametrize(("n", "choice"), RUNS)
def test_tlog_and_timeseries_are_identical_to_the_plain_loop(both_engines, n, choice):
    (plain, plain_tlog), (compiled, compiled_tlog) = both_engines[(n, choice)]
    assert len(plain_tlog) > 2_000_000
    assert compiled_tlog == plain_tlog
    assert compiled.timeseries == plain.timeseries
    assert (compiled.packets, compiled.setpoints_accepted, compiled.setpoints_rejected) == \
        (plain.packets, plain.setpoints_accepted, plain.setpoints_rejected)


def _scratch() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f32 = np.zeros(1, np.float32)
    return np.zeros(320, np.uint8), f32, f32.view(np.uint32)


CRC = {m.id: m.crc_extra for m in (mavlink2.MAVLink_heartbeat_message, mavlink2.MAVLink_attitude_message,
                                   mavlink2.MAVLink_local_position_ned_message,
                                   mavlink2.MAVLink_set_position_target_local_ned_message)}


def _values(rng: random.Random, count: int) -> list[float]:
    """Floats of every kind a packet carries: zeros (also negative, which MAVLink 2 does not
    truncate), tiny, ordinary and large values, and ones that round on the way to float32."""
    pool = [0.0, -0.0, 1e-30, -2.5e-8, 3.14159265358979, -1234.5678, 1e20, 0.1]
    return [rng.choice(pool) if rng.random() < 0.4 else rng.uniform(-50.0, 50.0) for _ in range(count)]


def test_kernel_packets_are_byte_identical_to_pymavlink():
    rng = random.Random(6)
    pkt, f32, u32 = _scratch()
    for _ in range(500):
        sysid, compid, ms = rng.randrange(256), rng.randrange(256), rng.randrange(2**32)
        mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.seq = seq = rng.randrange(256)  # pack() numbers the packet with it (and leaves it)
        a, b, c, d, e, f = _values(rng, 6)
        n = K.encode_six_floats(pkt, 32, sysid, compid, seq, ms, a, b, c, d, e, f, CRC[32], f32, u32)
        assert bytes(pkt[:n]) == mav.local_position_ned_encode(ms, a, b, c, d, e, f).pack(mav)
        n = K.encode_six_floats(pkt, 30, sysid, compid, seq, ms, a, b, c, 0.0, 0.0, 0.0, CRC[30], f32, u32)
        assert bytes(pkt[:n]) == mav.attitude_encode(ms, a, b, c, 0.0, 0.0, 0.0).pack(mav)
        hb = [rng.randrange(256) for _ in range(5)]
        custom = rng.choice([0, rng.randrange(2**32)])
        n = K.encode_heartbeat(pkt, sysid, compid, seq, *hb[:3], custom, hb[3], hb[4], CRC[0])
        assert bytes(pkt[:n]) == mav.heartbeat_encode(*hb[:3], custom, hb[3], hb[4]).pack(mav)
        vel, acc = np.array(_values(rng, 3)), np.array(_values(rng, 3))
        target, tcomp, frame, mask = rng.randrange(256), rng.randrange(256), rng.randrange(256), \
            rng.choice([3135, 3527, rng.randrange(2**16)])
        n = K.encode_set_position_target(pkt, sysid, compid, seq, ms, target, tcomp, frame, mask, *vel, *acc,
                                         CRC[84], f32, u32)
        expected = mav.set_position_target_local_ned_encode(ms, target, tcomp, frame, mask, 0.0, 0.0, 0.0,
                                                            *vel, *acc, 0.0, 0.0).pack(mav)
        assert bytes(pkt[:n]) == expected


def test_kernel_global_position_int_and_statustext_are_byte_identical_to_pymavlink():
    rng = random.Random(9)
    pkt, _, _ = _scratch()
    gpi, text_crc = mavlink2.MAVLink_global_position_int_message.crc_extra, \
        mavlink2.MAVLink_statustext_message.crc_extra
    for _ in range(1000):
        sysid, compid, ms = rng.randrange(256), rng.randrange(256), rng.randrange(2**32)
        mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.seq = seq = rng.randrange(256)
        ints = [rng.choice([0, -1, rng.randrange(-2**31, 2**31)]) for _ in range(4)]
        ints += [rng.choice([0, -1, -32768, 32767, rng.randrange(-2**15, 2**15)]) for _ in range(3)]
        ints.append(rng.choice([0, 35999, rng.randrange(36000)]))
        n = K.encode_global_position_int(pkt, sysid, compid, seq, ms, *ints, gpi)
        assert bytes(pkt[:n]) == mav.global_position_int_encode(ms, *ints).pack(mav)
        text = bytes(rng.randrange(32, 127) for _ in range(rng.randrange(1, 51)))
        severity = rng.randrange(8)
        n = K.encode_statustext(pkt, sysid, compid, seq, severity, np.frombuffer(text, np.uint8).astype(np.int64),
                                len(text), text_crc)
        assert bytes(pkt[:n]) == mav.statustext_encode(severity, text).pack(mav)


def _home_parameters(home: frames.Geodetic) -> np.ndarray:
    P = np.zeros(K.P_SIZE)
    (x0, y0, z0), east, north, up = frames._tangent_plane(home)
    P[K.P_HOME_ECEF:K.P_HOME_ECEF + 3] = x0, y0, z0
    P[K.P_HOME_E:K.P_HOME_E + 3], P[K.P_HOME_N:K.P_HOME_N + 3], P[K.P_HOME_U:K.P_HOME_U + 3] = east, north, up
    P[K.P_HOME_ALT], P[K.P_TWO] = home.altitude_m, 2.0
    return P


def test_kernel_norms_geodetic_conversion_and_global_position_int_fields_equal_the_plain_paths():
    """Bit for bit: CPython's hypot and dist, and s ** 2 (libm pow, which differs from s * s about once in a
    thousand) are the kernel's too, so the integers of GLOBAL_POSITION_INT come out the same."""
    rng = random.Random(10)
    for x, y in [(rng.uniform(-7e6, 7e6), rng.uniform(-7e6, 7e6)) for _ in range(20000)] + \
            [(3.0, 4.0), (0.0, 0.0), (-0.0, 5e-3), (1e-300, 1.0), (5e-324, 1e-310), (math.inf, math.nan)]:
        assert K.python_hypot(x, y) == math.hypot(x, y), (x, y)
    for _ in range(20000):  # math.dist of a plant step and of an obstacle: every scale
        v = [rng.uniform(-1.0, 1.0) * 10.0 ** rng.randrange(-12, 4) for _ in range(3)]
        assert K.python_norm(*v) == math.dist(v, (0.0, 0.0, 0.0)) == math.hypot(*v), v
    assert math.isnan(K.python_norm(math.nan, 1.0, 0.0)) and K.python_norm(math.nan, -math.inf, 0.0) == math.inf
    for e in range(-1024, 1023):  # the scale from the exponent bits is frexp's and ldexp's
        for x in (math.ldexp(1.0, e), math.ldexp(1.7, e)):
            assert K.frexp_scale(x) == math.ldexp(1.0, -math.frexp(x)[1]), x
    for _ in range(10):
        home = frames.Geodetic(rng.uniform(-80.0, 80.0), rng.uniform(-180.0, 180.0), rng.uniform(-50.0, 3000.0))
        P = _home_parameters(home)
        for _ in range(2000):
            point = (rng.uniform(-200.0, 200.0), rng.uniform(-200.0, 200.0), rng.uniform(-1.0, 40.0))
            g = frames.enu_to_geodetic(point, home)
            assert K.enu_to_geodetic(*point, P) == (g.latitude_deg, g.longitude_deg, g.altitude_m), point
            velocity, yaw = (rng.uniform(-400.0, 400.0), rng.uniform(-9.0, 9.0), rng.uniform(-3.0, 3.0)), \
                rng.choice([-math.pi, math.pi, 0.0, -1e-9, rng.uniform(-math.pi, math.pi)])
            telemetry = Telemetry(0.0, point, velocity)
            lat, lon, alt = K.enu_to_geodetic(*point, P)
            mine = (K.round_half_even(lat * 1e7), K.round_half_even(lon * 1e7), K.round_half_even(alt * 1000.0),
                    K.round_half_even((alt - home.altitude_m) * 1000.0), K.int16_clamped(velocity[1] * 100.0),
                    K.int16_clamped(velocity[0] * 100.0), K.int16_clamped(-velocity[2] * 100.0),
                    K.heading_cdeg(yaw))
            assert mine == endpoints.global_position_int_fields(telemetry, yaw, home)


def test_kernel_decoding_checks_the_crc_and_reads_what_pymavlink_reads():
    rng = random.Random(7)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink2.MAVLink(None)
    _, f32, u32 = _scratch()
    payload = np.zeros(64, np.uint8)
    for _ in range(200):
        values = _values(rng, 6)
        packet = mav.local_position_ned_encode(rng.randrange(2**32), *values).pack(mav)
        buf = np.frombuffer(packet, np.uint8).copy()
        assert K.checked_payload(buf, len(packet), CRC[32], 28, payload)
        decoded = parser.decode(bytearray(packet))
        mine = [K.get_f32(payload, 4 + 4 * i, f32, u32) for i in range(6)]
        assert mine == [decoded.x, decoded.y, decoded.z, decoded.vx, decoded.vy, decoded.vz]
        corrupt = buf.copy()
        corrupt[12] ^= 0x10
        assert not K.checked_payload(corrupt, len(packet), CRC[32], 28, payload)
        assert not K.checked_payload(buf, len(packet), CRC[30], 28, payload)  # wrong message's CRC_EXTRA


def test_kernel_remainder_is_math_remainder():
    rng = random.Random(8)
    xs = [rng.uniform(-40.0, 40.0) for _ in range(5000)]
    xs += [k * math.pi for k in range(-9, 10)] + [math.pi / 2.0 - k * math.tau for k in range(-4, 5)]
    xs += [0.0, -0.0, 1e-300, math.nextafter(math.pi, 0.0), math.nextafter(math.pi, 4.0)]
    for x in xs:
        mine, reference = K.ieee_remainder(x, math.tau), math.remainder(x, math.tau)
        assert mine == reference and math.copysign(1.0, mine) == math.copysign(1.0, reference), x


def test_an_interrupted_compiled_run_keeps_every_whole_packet_up_to_the_stop():
    exp = shortened(scenario(1), 10.0)
    tlog = MemoryTlog()
    seen: list[float] = []

    def stop(t: float, _total: float) -> None:
        seen.append(t)
        if t > 3.0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(exp, ControllerChoice.JOINT, tlog, stop, engine=Engine.COMPILED)
    reference = MemoryTlog()
    simulate(shortened(exp, seen[-1]), ControllerChoice.JOINT, reference, engine=Engine.PLAIN)
    assert tlog.getvalue() == reference.getvalue()


@pytest.fixture()
def short_run():
    exp = shortened(scenario(1), 3.0)
    tlog = MemoryTlog()
    return exp, simulate(exp, ControllerChoice.CONSENSUS, tlog, engine=Engine.PLAIN), tlog.getvalue()


def test_without_numba_auto_falls_back_to_the_plain_loop_with_a_warning(monkeypatch, short_run):
    exp, reference, reference_tlog = short_run

    def no_numba():
        raise engine.Unsupported("numba cannot be imported (simulated)")

    monkeypatch.setattr(engine, "_kernel", no_numba)
    tlog = MemoryTlog()
    with pytest.warns(CompiledEngineWarning, match="numba cannot be imported"):
        result = simulate(exp, ControllerChoice.CONSENSUS, tlog)
    assert tlog.getvalue() == reference_tlog
    assert result.metrics == reference.metrics
    with pytest.raises(RvzError, match="numba cannot be imported"):
        simulate(exp, ControllerChoice.CONSENSUS, engine=Engine.COMPILED)


def test_a_kernel_that_fails_to_compile_falls_back(monkeypatch, short_run):
    exp, reference, _ = short_run

    def broken(*_args):
        raise RuntimeError("Failed in nopython mode pipeline (simulated)")

    monkeypatch.setattr(engine, "_broken", None)
    monkeypatch.setattr(K, "run_ticks", broken)
    with pytest.warns(CompiledEngineWarning, match="the kernel failed: RuntimeError"):
        result = simulate(exp, ControllerChoice.CONSENSUS)
    assert result.metrics == reference.metrics


def test_the_kernel_steps_aside_when_the_endpoints_send_what_it_does_not_mirror(monkeypatch, short_run):
    """E.g. a new telemetry message: the run keeps the reference's packets, on the plain loop."""
    exp = short_run[0]
    plain_packets = endpoints.VehicleEndpoint.telemetry_packets

    def with_sys_status(self, time_s, heartbeat):
        extra = self.mav.sys_status_encode(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0).pack(self.mav)
        return [*plain_packets(self, time_s, heartbeat), extra]

    monkeypatch.setattr(endpoints.VehicleEndpoint, "telemetry_packets", with_sys_status)
    reference = MemoryTlog()
    simulate(exp, ControllerChoice.CONSENSUS, reference, engine=Engine.PLAIN)
    tlog = MemoryTlog()
    with pytest.warns(CompiledEngineWarning, match="first packets differ"):
        simulate(exp, ControllerChoice.CONSENSUS, tlog)
    assert tlog.getvalue() == reference.getvalue()


def test_rvz_engine_variable_picks_the_engine(monkeypatch, short_run):
    exp, reference, _ = short_run

    def must_not_run(*_args, **_kwargs):
        raise AssertionError("the compiled engine ran")

    monkeypatch.setattr(engine, "simulate_compiled", must_not_run)
    monkeypatch.setenv("RVZ_ENGINE", "plain")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert simulate(exp, ControllerChoice.CONSENSUS).metrics == reference.metrics
    monkeypatch.setenv("RVZ_ENGINE", "fast")
    with pytest.raises(RvzError, match="RVZ_ENGINE='fast'"):
        simulate(exp, ControllerChoice.CONSENSUS)


def test_timeseries_rows_read_like_the_plain_loops(short_run):
    exp, reference, _ = short_run
    rows = simulate(exp, ControllerChoice.CONSENSUS, engine=Engine.COMPILED).timeseries
    assert len(rows) == len(reference.timeseries) == 150
    assert rows[0] == reference.timeseries[0] and rows[-1] == reference.timeseries[-1]
    assert all(type(v) is float for v in rows[10])
    assert np.array_equal(np.asarray(rows), np.array(reference.timeseries))
    assert list(rows) == reference.timeseries

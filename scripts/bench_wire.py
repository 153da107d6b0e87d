"""ns per encode/decode: rvzcli.link.wire against kernel.py's hand-written encoders (tight njit loops).

Run: .venv/bin/python scripts/bench_wire.py (a few seconds, most of it compiling the loops); best of 40
rounds of 20,000 calls each.

Both sides take their inputs at run time (values from an array, packets alternating between two), as
in the engine: with literal arguments LLVM folds the kernel's float32 conversions into constants,
and with one packet it hoists a decode out of the loop."""
import time

import numpy as np
from numba import njit

import rvzcli.engine.kernel as K
import rvzcli.link.wire as W

LPN, SPT = W.layout_by_name("LOCAL_POSITION_NED"), W.layout_by_name("SET_POSITION_TARGET_LOCAL_NED")


@njit(cache=False)
def wire_encode_loop(n, header, table, values, out):
    acc = 0
    for i in range(n):
        values[1] = 1.0 + i
        acc += W.encode(header, table, values, 1, 1, i & 255, out)
    return acc


@njit(cache=False)
def wire_decode_loop(n, header, table, pkts, length, values):
    acc = 0.0
    for i in range(n):
        if W.decode(header, table, pkts[i & 1], length, values) >= 0:
            acc += values[1]
    return acc


@njit(cache=False)
def kernel_lpn_encode_loop(n, pkt, v, crc, f32, u32):
    acc = 0
    for i in range(n):
        v[1] = 1.0 + i
        acc += K.encode_six_floats(pkt, 32, 1, 1, i & 255, int(v[0]), v[1], v[2], v[3], v[4], v[5], v[6], crc, f32,
                                   u32)
    return acc


@njit(cache=False)
def kernel_spt_encode_loop(n, pkt, v, crc, f32, u32):
    """v: ms, target_system, target_component, frame, type_mask, vx, vy, vz, afx, afy, afz."""
    acc = 0
    for i in range(n):
        v[5] = 1.0 + i
        acc += K.encode_set_position_target(pkt, 1, 1, i & 255, int(v[0]), int(v[1]), int(v[2]), int(v[3]),
                                            int(v[4]), v[5], v[6], v[7], v[8], v[9], v[10], crc, f32, u32)
    return acc


@njit(cache=False)
def kernel_decode_loop(n, pkts, length, crc, full_len, payload, f32, u32, n_floats, first):
    acc = 0.0
    for i in range(n):
        if K.checked_payload(pkts[i & 1], length, crc, full_len, payload):
            for k in range(n_floats):  # the float fields the kernel then reads (get_f32)
                acc += K.get_f32(payload, first + 4 * k, f32, u32)
    return acc


def best_ns(fn, *args, n=20_000, repeats=40):
    fn(10, *args)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn(n, *args)
        best = min(best, (time.perf_counter_ns() - t0) / n)
    return best


def two_packets(layout, values, index):
    """Two valid packets of the same length, differing in one float value."""
    out = np.zeros(280, np.uint8)
    pkts = []
    for delta in (0.0, 1.0):
        v = values.copy()
        v[index] += delta
        n = W.encode(layout.header, layout.table, v, 1, 1, 0, out)
        pkts.append(out[:n].copy())
    assert len(pkts[0]) == len(pkts[1])
    return np.stack(pkts), len(pkts[0])


def main():
    out = np.zeros(300, np.uint8)
    f32 = np.zeros(1, np.float32)
    u32 = f32.view(np.uint32)
    payload = np.zeros(64, np.uint8)
    lpn_vals = np.array([1234, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3])
    spt_named = dict(time_boot_ms=1234, target_system=1, target_component=1, coordinate_frame=1, type_mask=3527,
                     vx=1.0, vy=0.2, vz=0.3, afx=0.4, afy=0.5, afz=0.6)
    spt_vals = np.zeros(SPT.n_values)
    for name, value in spt_named.items():
        spt_vals[SPT.index(name)] = value
    spt_args = np.array(list(spt_named.values()), np.float64)
    lpn_pkts, n_lpn = two_packets(LPN, lpn_vals, 1)
    spt_pkts, n_spt = two_packets(SPT, spt_vals, SPT.index("vx"))
    rows = [
        ("encode LOCAL_POSITION_NED", best_ns(wire_encode_loop, LPN.header, LPN.table, lpn_vals, out),
         best_ns(kernel_lpn_encode_loop, out, lpn_vals.copy(), LPN.crc_extra, f32, u32)),
        ("decode LOCAL_POSITION_NED", best_ns(wire_decode_loop, LPN.header, LPN.table, lpn_pkts, n_lpn, np.zeros(7)),
         best_ns(kernel_decode_loop, lpn_pkts, n_lpn, LPN.crc_extra, 28, payload, f32, u32, 6, 4)),
        ("encode SET_POSITION_TARGET_LOCAL_NED", best_ns(wire_encode_loop, SPT.header, SPT.table, spt_vals, out),
         best_ns(kernel_spt_encode_loop, out, spt_args, SPT.crc_extra, f32, u32)),
        ("decode SET_POSITION_TARGET_LOCAL_NED",
         best_ns(wire_decode_loop, SPT.header, SPT.table, spt_pkts, n_spt, np.zeros(SPT.n_values)),
         best_ns(kernel_decode_loop, spt_pkts, n_spt, SPT.crc_extra, 53, payload, f32, u32, 3, 28)),
    ]
    print(f"{'':40s} {'wire ns':>8s} {'kernel ns':>9s} {'ratio':>6s}")
    for name, ours, theirs in rows:
        print(f"{name:40s} {ours:8.1f} {theirs:9.1f} {ours / theirs:6.2f}")


if __name__ == "__main__":
    main()

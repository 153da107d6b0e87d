"""ns per call of rvzcli.link.wire's encode / decode / packet_crc for the messages the engine writes.

Run: .venv/bin/python scripts/bench_wire.py (a few seconds, most of it compiling the loops); best of 60
rounds of 20,000 calls each. The inputs come at run time (values from an array, packets alternating
between two), as in the engine: with literal arguments LLVM would fold the conversions, and with one
packet it would hoist a decode out of the loop. (The hand-written encoders of the old kernel it was
once compared with are gone.)"""
import time

import numpy as np
from numba import njit

import rvzcli.link.wire as W


@njit
def enc_loop(n, header, table, values, out):
    acc = 0
    for i in range(n):
        values[1] = 1.0 + i
        acc += W.encode(header, table, values, 1, 1, i & 255, out)
    return acc

@njit
def dec_loop(n, header, table, pkts, length, values):
    acc = 0.0
    for i in range(n):
        if W.decode(header, table, pkts[i & 1], length, values) >= 0:
            acc += values[1]
    return acc

@njit
def crc_loop(n, pkts, length):
    acc = 0
    for i in range(n):
        acc += W.packet_crc(pkts[i & 1], length - 2, 7)
    return acc

def best_ns(fn, *args, n=20_000, repeats=60):
    fn(10, *args)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn(n, *args)
        best = min(best, (time.perf_counter_ns() - t0) / n)
    return best

def sample(layout, rng):
    v = np.zeros(layout.n_values)
    for row in layout.table:
        first, _, code, count = row
        for j in range(count):
            v[first + j] = (rng.uniform(-100, 100) if code in (W.FLOAT, W.DOUBLE) else rng.integers(1, 100))
    return v

def main() -> None:
    rng = np.random.default_rng(1)
    out = np.zeros(300, np.uint8)
    print(f"{'':32s} {'enc ns':>7s} {'dec ns':>7s} {'crc ns':>7s}")
    for name in ("HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "SET_POSITION_TARGET_LOCAL_NED"):
        L = W.layout_by_name(name)
        v = sample(L, rng)
        pk = []
        for d in (0.0, 1.0):
            vv = v.copy()
            vv[1] += d
            n = W.encode(L.header, L.table, vv, 1, 1, 0, out)
            pk.append(out[:n].copy())
        pkts = np.stack(pk) if len(pk[0]) == len(pk[1]) else np.stack([pk[0], pk[0]])
        enc = best_ns(enc_loop, L.header, L.table, v, out)
        dec = best_ns(dec_loop, L.header, L.table, pkts, n, np.zeros(L.n_values))
        print(f"{name:32s} {enc:7.1f} {dec:7.1f} {best_ns(crc_loop, pkts, n):7.1f}")


if __name__ == "__main__":
    main()

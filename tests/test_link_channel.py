"""An imperfect link ([link] delay, jitter, loss, reorder): the packets a run's tlog holds against the
channel's rules, and the delay margins of rvz stability against runs and an independent sampled model.

The loss test reimplements only the draw sequence (rvzcli.core.rng's hash of a sender's key, the
packet's number and the slot, and the two-state chain on it), in plain Python integers, and reads
which packets were lost from the gaps in each sender's MAVLink sequence numbers in run.tlog: an
independent reading of the engine's behaviour, not a second engine.
"""

from __future__ import annotations

import itertools
import math
import struct
from collections import defaultdict
from pathlib import Path

import pytest

from rvzcli.analysis import delay
from rvzcli.config.experiment import load_experiment
from rvzcli.engine.loop import simulate
from rvzcli.engine.metrics import Termination
from rvzcli.link.tlog import TlogWriter

ROOT = Path(__file__).resolve().parents[1]
SCENARIO1 = ROOT / "experiments" / "scenario1.toml"
LPN, ATT, GPI, SPT = 32, 30, 33, 84  # message ids whose first field is time_boot_ms


def records(path: Path) -> list[tuple[int, bytes]]:
    """(stamp in us, packet) of every tlog record."""
    data, out, i = path.read_bytes(), [], 0
    while i < len(data):
        stamp = struct.unpack(">Q", data[i:i + 8])[0]
        n = data[i + 9] + 12 + (13 if data[i + 10] & 1 else 0)
        out.append((stamp, data[i + 8:i + 8 + n]))
        i += 8 + n
    return out


def sender(packet: bytes) -> tuple[int, int]:
    return packet[5], packet[6]


def message_id(packet: bytes) -> int:
    return packet[7] | packet[8] << 8 | packet[9] << 16


def run(tmp_path: Path, controller: str, overrides: dict, name: str = "run"):  # type: ignore[no-untyped-def]
    exp = load_experiment(SCENARIO1).replace(overrides)
    path = tmp_path / f"{name}.tlog"
    with TlogWriter(path) as tlog:
        result = simulate(exp, controller, tlog)
    return exp, result, records(path)


# ------------------------------------------------------------------ the draws, reimplemented
# rvzcli.core.rng's sequence in plain Python integers (lowbias32, a word of (key, counter, slot), a
# uniform of two words, a stream's key from the seed), and the link's use of it: stream key
# stream_key(seed, 1_000_000 + sender), counter = the packet's number, slot 0 = the loss draw.

M32 = 0xFFFFFFFF


def lowbias32(x: int) -> int:
    x &= M32
    x ^= x >> 16
    x = (x * 0x7FEB352D) & M32
    x ^= x >> 15
    x = (x * 0x846CA68B) & M32
    return x ^ (x >> 16)


def word(key: int, counter: int, slot: int) -> int:
    h = lowbias32((counter & M32) ^ (key & M32))
    h = lowbias32(h ^ ((key >> 32) & M32) ^ ((counter >> 32) & M32))
    return lowbias32(h ^ lowbias32(slot + 0x632BE5AB))


def draw(key: int, counter: int, slot: int) -> float:
    return ((word(key, counter, 2 * slot) >> 5) * 67108864.0 + (word(key, counter, 2 * slot + 1) >> 6) + 0.5) / 2**53


def stream_key(seed: int, stream: int) -> int:
    low = lowbias32(lowbias32(seed & M32) ^ lowbias32(stream * 2 + 1))
    high = lowbias32(lowbias32((seed >> 32) & M32) ^ lowbias32(stream * 2 + 2) ^ low)
    return ((high & 0x3FFFFFFF) << 32) | low


def lost_pattern(seed: int, stream: int, count: int, p: float, burst: float) -> list[bool]:
    """Which of a sender's first `count` packets the Gilbert-Elliott chain loses."""
    key = stream_key(seed, 1_000_000 + stream)
    out: list[bool] = []
    for number in range(count):
        chance = p if not out else (1 - (1 - p) / burst if out[-1] else p / burst)
        out.append(draw(key, number, 0) < chance)
    return out


# ---------------------------------------------------------------------------------- the tests

def test_a_perfect_link_routed_through_the_channel_changes_nothing(tmp_path):
    """A loss probability of 1e-15 switches the channel on (every packet routed, counted, its
    setpoint's parts carried by the channel) without losing anything: same tlog and rows as today."""
    _, plain, plain_records = run(tmp_path, "joint", {"sim.duration_s": 20.0}, "plain")
    _, routed, routed_records = run(tmp_path, "joint", {"sim.duration_s": 20.0, "link.loss_probability": 1e-15},
                                    "routed")
    assert plain.link is None and routed.link is not None
    assert routed_records == plain_records
    assert list(routed.timeseries) == list(plain.timeseries)
    assert routed.metrics.effort_ugv_total == plain.metrics.effort_ugv_total
    assert routed.link.lost == (0, 0) and sum(routed.link.delivered) == routed.packets == len(plain_records)


@pytest.mark.parametrize("burst", [1.0, 4.0])
def test_seeded_loss_loses_exactly_the_packets_the_draws_say(tmp_path, burst):
    p, seed = 0.3, 12345
    _, result, recs = run(tmp_path, "joint", {"sim.duration_s": 60.0, "sim.seed": seed,
                                                "link.loss_probability": p, "link.loss_burst_length": burst})
    streams = {(1, 1): 0, (2, 1): 1, (100, 191): 2}  # UAV, UGV (downlink), the joint controller (uplink)
    seqs: dict[int, list[int]] = defaultdict(list)
    for _, packet in recs:
        seqs[streams[sender(packet)]].append(packet[4])
    losses = [0, 0]
    for stream, seen in seqs.items():
        pattern = [True] * seen[0] + [False]  # a sender's sequence numbers start at 0
        for a, b in itertools.pairwise(seen):
            pattern += [True] * ((b - a - 1) % 256) + [False]
        assert pattern == lost_pattern(seed, stream, len(pattern), p, burst), stream
        losses[0 if stream < 2 else 1] += sum(pattern)
    link = result.link
    assert link.delivered == (len(seqs[0]) + len(seqs[1]), len(seqs[2]))
    assert all(link.delivered[d] + link.lost[d] == link.sent[d] for d in (0, 1))  # no delay: none in flight
    # the exact counts, with the losses after a stream's last delivered packet (no gap shows them): the
    # two vehicles send alike (4 packets a tick, HEARTBEAT at 1 Hz), the joint controller all the uplink
    assert link.sent[0] % 2 == 0
    per_stream = {0: link.sent[0] // 2, 1: link.sent[0] // 2, 2: link.sent[1]}
    expected = {s: sum(lost_pattern(seed, s, n, p, burst)) for s, n in per_stream.items()}
    assert link.lost == (expected[0] + expected[1], expected[2])
    # the chain's long-run loss fraction is p, and a burst lasts burst / (1 - p) packets on average
    everything = lost_pattern(seed, 0, 20_000, p, burst)
    fraction = sum(everything) / len(everything)
    runs = [len(r) for r in "".join("1" if x else "0" for x in everything).split("0") if r]
    assert abs(fraction - p) < 0.02
    assert abs(sum(runs) / len(runs) - burst / (1 - p)) < 0.1 * burst / (1 - p)


def _delays_s(exp, recs) -> dict[tuple[int, int], list[tuple[float, int]]]:  # type: ignore[no-untyped-def]
    """Per sender, (delivery minus send time [s], seq) of every packet stamped with its send time."""
    out: dict[tuple[int, int], list[tuple[float, int]]] = defaultdict(list)
    for stamp, packet in recs:
        if message_id(packet) in (LPN, ATT, GPI, SPT):
            sent_ms = struct.unpack("<I", packet[10:14])[0]
            out[sender(packet)].append((stamp / 1e6 - exp.sim.epoch_unix_s - sent_ms / 1000.0, packet[4]))
    return out


@pytest.mark.parametrize("reorder", [False, True])
def test_jitter_stays_within_its_bounds_and_order_is_kept_unless_reordering(tmp_path, reorder):
    delay_s, jitter_s = 0.1, 0.08
    exp, result, recs = run(tmp_path, "consensus", {
        "sim.duration_s": 30.0, "link.downlink_delay_s": delay_s, "link.uplink_delay_s": 0.05,
        "link.jitter_s": jitter_s, "link.reorder": reorder})
    step = exp.sim.step_s
    out_of_order = 0
    for (system, _), delays in _delays_s(exp, recs).items():
        base = delay_s if system in (1, 2) else 0.05
        assert all(base - 1e-5 <= d <= base + jitter_s + step + 1e-5 for d, _ in delays), system
    for seqs in _per_sender_seqs(recs).values():
        out_of_order += sum((b - a) % 256 > 128 for a, b in itertools.pairwise(seqs))
    if reorder:
        assert out_of_order > 0 and sum(result.link.reordered) > 0
        refused = {s.name: s.refused["out of order"] for s in result.vehicles}
        assert sum(refused.values()) > 0  # an older setpoint arriving after a newer one is refused
    else:
        assert out_of_order == 0 and result.link.reordered == (0, 0)
        assert all((b - a) % 256 == 1 for seqs in _per_sender_seqs(recs).values()
                   for a, b in itertools.pairwise(seqs))  # nothing lost: every seq in turn
    assert result.link.lost == (0, 0)


def _per_sender_seqs(recs) -> dict[tuple[int, int], list[int]]:  # type: ignore[no-untyped-def]
    out: dict[tuple[int, int], list[int]] = defaultdict(list)
    for _, packet in recs:
        out[sender(packet)].append(packet[4])
    return out


def test_a_setpoint_delay_beyond_the_timeout_makes_both_vehicles_hold_until_the_first_arrives(tmp_path):
    """Uplink delay 1.5 s, lost_link_timeout_s 1 s: no setpoint before t = 1.5 s, so each vehicle
    holds from 1.0 s (the tick it times out) until the first setpoint (sent at t = 0) arrives at 1.5 s."""
    exp, result, _ = run(tmp_path, "consensus", {"sim.duration_s": 10.0, "link.uplink_delay_s": 1.5})
    for s in result.vehicles:
        assert s.holds == 1 and s.first_hold_s == pytest.approx(1.0)
        assert s.held_s == pytest.approx(0.5)
    assert result.link.setpoint_age_mean_s == pytest.approx((1.5 + exp.link.tick_s / 2,) * 2, abs=1e-3)
    rows = list(result.timeseries)
    holding = [r for r in rows if 1.0 <= r[0] < 1.5]
    assert holding and all(r[11] == r[12] == r[15] == r[16] == 0.0 for r in holding)  # no controller's term


def test_bursty_loss_triggers_the_lost_link_hold(tmp_path):
    _, result, _ = run(tmp_path, "consensus", {"link.loss_probability": 0.9, "link.loss_burst_length": 5.0,
                                               "sim.seed": 7})
    assert all(s.holds > 0 and s.held_s > 0 for s in result.vehicles)
    assert result.metrics.termination is Termination.LANDED  # late, but it lands


def test_the_descent_margin_is_the_closed_form_of_a_delayed_pd():
    """z'' = -kp z(t - tau) - kd z'(t - tau): |L(jw)| = 1 at w^4 = kd^2 w^2 + kp^2, and the phase
    margin atan(kd w / kp) spent at w gives tau."""
    exp = load_experiment(SCENARIO1)
    kp, kd = exp.descent.kp, exp.descent.kd
    w = math.sqrt((kd**2 + math.sqrt(kd**4 + 4 * kp**2)) / 2)
    m = delay.delay_margin(delay.descent_delay_loop(exp), exp.link.tick_s)
    assert m.crossing_rad_s == pytest.approx(w, rel=1e-6)
    assert m.margin_s == pytest.approx(math.atan(kd * w / kp) / w, rel=1e-6)


def test_the_margins_agree_with_the_exact_sampled_model():
    """The run's margin (continuous less half a tick) lies within the tick where the exactly sampled
    loop (ZOH at rate_hz, whole ticks of delay) stops being stable."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    exp = load_experiment(SCENARIO1)
    tick = exp.link.tick_s
    margins = {m.name: m for m in delay.loop_margins(exp)}
    with threadpoolctl.threadpool_limits(1):  # a few 300 x 300 eigenproblems: one thread is fastest
        for loop in (delay.consensus_delay_loop(exp), delay.joint_delay_loop(exp), delay.descent_delay_loop(exp)):
            d = math.floor(margins[loop.name].sampled_margin_s / tick)
            assert delay.sampled_radius(loop, tick, d) < 1.0 <= delay.sampled_radius(loop, tick, d + 1), loop.name


@pytest.mark.parametrize(("controller", "gains", "limiting"), [
    ("consensus", {}, "descent"),  # consensus 3.24 s is barely above: at 1.1 x both loops are beyond
    ("joint", {}, "joint"),
    ("consensus", {"descent.kp": 0.08, "descent.kd": 0.96}, "descent"),  # the descent alone (1.53 s)
])
def test_runs_land_at_0_9_of_the_predicted_margin_and_not_at_1_1(tmp_path, controller, gains, limiting):
    """Scenario 1's gains without its obstacles (the linear models neglect them; with them, the delayed
    virtual force lets the UGV hit obstacle 1 far below the margin): the round trip split evenly."""
    exp = load_experiment(SCENARIO1).without_obstacles().replace(gains)
    margins = delay.loop_margins(exp)
    margin = delay.run_margin(margins, controller)
    assert margin.name == limiting
    outcomes = {}
    for factor in (0.9, 1.1):
        tau = factor * margin.sampled_margin_s
        outcomes[factor] = simulate(exp.replace({"link.downlink_delay_s": tau / 2, "link.uplink_delay_s": tau / 2}),
                                    controller)
    assert outcomes[0.9].metrics.termination is Termination.LANDED
    late = outcomes[1.1].metrics
    assert late.termination is not Termination.LANDED
    assert late.detail is not None and f"{limiting} " in late.detail and "beyond the delay margin" in late.detail
    if limiting == "descent" and gains:  # the horizontal loop is stable: the UAV's altitude swings ever wider
        z = [row[3] for row in outcomes[1.1].timeseries if row[0] > late.end_time_s - 100.0]
        assert max(z) - min(z) > 2 * (exp.uav.position_m[2] - exp.rendezvous.landing_altitude_m)
    else:  # the horizontal loop oscillates with a growing amplitude
        assert late.final_separation_m > 1.0


def test_reorder_alone_or_zero_keys_switch_nothing_on():
    exp = load_experiment(SCENARIO1)
    assert not exp.link.impaired
    assert not exp.replace({"link.reorder": True, "link.jitter_s": 0.0}).link.impaired


IMPAIRED = {"sim.duration_s": 6.0, "sim.seed": 3, "link.downlink_delay_s": 0.03, "link.uplink_delay_s": 0.02,
            "link.jitter_s": 0.05, "link.loss_probability": 0.2, "link.loss_burst_length": 2.0, "link.reorder": True}
UNCOMPILED = """
import hashlib, sys
from pathlib import Path
from rvzcli.config.experiment import load_experiment
from rvzcli.engine.loop import simulate
from rvzcli.link.tlog import TlogWriter
out = Path(sys.argv[1])
with TlogWriter(out) as tlog:
    simulate(load_experiment(Path("experiments/scenario1.toml")).replace(%r), "consensus", tlog)
print(hashlib.sha256(out.read_bytes()).hexdigest())
"""


def test_an_impaired_link_gives_the_same_bytes_uncompiled_and_for_the_same_seed(tmp_path):
    import hashlib
    import subprocess
    import sys

    _, first, _ = run(tmp_path, "consensus", IMPAIRED, "first")
    run(tmp_path, "consensus", IMPAIRED, "again")
    compiled = hashlib.sha256((tmp_path / "first.tlog").read_bytes()).hexdigest()
    assert hashlib.sha256((tmp_path / "again.tlog").read_bytes()).hexdigest() == compiled
    _, other, _ = run(tmp_path, "consensus", {**IMPAIRED, "sim.seed": 4}, "other")
    assert other.link.lost != first.link.lost or other.link.reordered != first.link.reordered
    script = tmp_path / "uncompiled.py"
    script.write_text(UNCOMPILED % (IMPAIRED,))
    env = {"NUMBA_DISABLE_JIT": "1", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "plain.tlog")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == compiled


@pytest.mark.parametrize(("key", "value", "message"), [
    ("link.loss_probability", 1.0, "[link] loss_probability: must be in [0, 1), got 1"),
    ("link.loss_burst_length", 0.5, "[link] loss_burst_length: must be >= 1, got 0.5"),
    ("link.uplink_delay_s", -0.1, "[link] uplink_delay_s: must be >= 0, got -0.1"),
    ("link.jitter_distribution", "normal", "[link] jitter_distribution: must be one of uniform, got 'normal'"),
    ("sim.seed", -1, "[sim] seed: must be between 0 and 4611686018427387904, got -1"),
])
def test_bad_link_values_are_one_line_errors(key, value, message):
    from rvzcli.config.experiment import ExperimentError

    with pytest.raises(ExperimentError) as caught:
        load_experiment(SCENARIO1).replace({key: value})
    assert message in str(caught.value) and "\n" not in str(caught.value)

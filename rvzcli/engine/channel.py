"""The link between the vehicles and the controllers: delay, jitter, loss and reordering, compiled.

Every packet a vehicle sends goes down (downlink, to the controllers), every packet a controller
sends goes up (uplink, to the vehicles). With `[link]` at its defaults the link is perfect and the
tick delivers each packet the moment it is sent (the engine never calls this module's queue). When
it is impaired, each packet of each sender (its *stream*) is

1. lost or not: a two-state Gilbert-Elliott chain per stream with long-run loss fraction p =
   `loss_probability` and burstiness b = `loss_burst_length`: P(lost | the stream's previous packet
   lost) = 1 - (1 - p) / b, P(lost | previous delivered) = p / b (the first packet: p). The chain's
   stationary loss fraction is p for every b; a run of losses lasts b / (1 - p) packets on average
   and b = 1 is independent losses;
2. delayed by the direction's delay plus a jitter draw, uniform on [0, `jitter_s`]; the delivery time
   is rounded up to the plant step (`[sim] step_s`), the finest time the engine has: the plants hold
   a setpoint over a step, so a setpoint that arrives between link ticks is obeyed from the next
   step on, as an autopilot running faster than the link would; telemetry that arrives between ticks
   is used by the controllers at their next tick (they run at `rate_hz`);
3. with `reorder = false`, held until the stream's previous packet has arrived (each stream stays in
   order; the delay still stays within [delay, delay + jitter_s] plus the rounding), else delivered
   after its own delay, so packets of a stream overtake each other when the jitter exceeds their spacing.

Random draws come from the run's one generator, rvzcli.core.rng (counter-based: a pure function of
a stream's key, a counter and a slot): each sender's stream has the key
`stream_key([sim] seed, LINK_STREAMS + its index)`, the counter is the packet's number in its
stream and the slot says what for (LOSS_DRAW, JITTER_DRAW), so a draw depends on no other stream
and not on the order the engine asks for them.

Packets in flight wait in a preallocated pool ordered by a binary min-heap on (delivery step, send
order); the compiled tick allocates nothing. The pool holds the most packets that can be in flight
(`capacity`); a packet that finds it full is counted (`overflow`) and dropped.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from rvzcli.config.experiment import Experiment
from rvzcli.core import rng
from rvzcli.core.layout import end, layout
from rvzcli.engine.messages import MAX_PACKET

DOWNLINK, UPLINK = 0, 1
DIRECTIONS = ("downlink", "uplink")
LOSS_DRAW, JITTER_DRAW = 0, 1  # rvzcli.core.rng slots
LINK_STREAMS = 1_000_000  # rvzcli.core.rng stream numbers of the link's senders: this + sender index
MASK32 = 0xFFFFFFFF
NOW, LOST, FULL = -2, -1, -3  # route(): deliver at once, lost, pool full (else the pool slot)

Params = layout("ChannelParams", [
    "downlink_delay_s", "uplink_delay_s", "jitter_s", "loss_probability", "loss_burst_length", "step_s",
])
Counters = layout("ChannelCounters", [
    "active", "reorder", "queued", "order", "overflow",
    "tick_bytes",  # tlog bytes a tick's own packets can take at most (rvzcli.engine.tick.room_for_tick)
    "sent_0", "delivered_0", "lost_0", "reordered_0",  # downlink
    "sent_1", "delivered_1", "lost_1", "reordered_1",  # uplink
])
COUNTERS = end(Counters)
PER_DIRECTION = Counters.sent_1 - Counters.sent_0
Stream = layout("ChannelStream", ["direction", "key", "sent", "lost_before", "last_due", "newest"])
Slot = layout("ChannelSlot", ["key", "due", "length", "stream", "number", "target"])
Age = layout("SetpointAge", ["sum_s2", "max_s", "time_s"])  # integral of the age, its largest, time counted

Channel = namedtuple("Channel", ["p", "c", "streams", "heap", "free", "slots", "bytes", "parts", "age"])
"""A run's link: p (Params), c (Counters), per stream its row of `Stream`; the pool of packets in
flight: heap (slot numbers, a min-heap on their key), free (a stack of free slots), slots (`Slot`),
bytes (each slot's packet), parts (a setpoint's command parts, for the vehicle's metrics); age (per
vehicle, the age of the setpoint it holds: `Age`)."""


# ------------------------------------------------------------------------------------- building

def capacity(exp: Experiment, packets_per_tick: int) -> int:
    """The most packets that can be in flight at once: every packet of the ticks within the longest
    delay (delay + jitter, plus the tick it was sent in and one for the rounding)."""
    li = exp.link
    longest = max(li.downlink_delay_s, li.uplink_delay_s) + li.jitter_s
    return packets_per_tick * (math.ceil(longest / li.tick_s + 1e-9) + 2)


def build_channel(exp: Experiment, streams: np.ndarray, packets_per_tick: int, vehicles: int,
                  record_bytes: int) -> Channel:
    """The link of `exp`; `streams` gives each sender's direction (vehicles first, then controllers)."""
    li = exp.link
    p = np.zeros(len(Params))
    p[Params.downlink_delay_s], p[Params.uplink_delay_s], p[Params.jitter_s] = \
        li.downlink_delay_s, li.uplink_delay_s, li.jitter_s
    p[Params.loss_probability], p[Params.loss_burst_length] = li.loss_probability, li.loss_burst_length
    p[Params.step_s] = exp.sim.step_s
    c = np.zeros(COUNTERS, np.int64)
    c[Counters.active], c[Counters.reorder] = int(li.impaired), int(li.reorder)
    c[Counters.tick_bytes] = packets_per_tick * record_bytes
    rows = np.zeros((len(streams), len(Stream)), np.int64)
    rows[:, Stream.direction] = streams
    if li.impaired:
        seed = int(exp.sim.seed or 0)
        rows[:, Stream.key] = [rng.stream_key(seed, LINK_STREAMS + i) for i in range(len(streams))]
    rows[:, Stream.lost_before] = -1  # the first packet is lost with probability p
    rows[:, Stream.newest] = -1
    size = capacity(exp, packets_per_tick) if li.impaired else 0
    return Channel(p, c, rows, np.zeros(size, np.int64), np.arange(size, dtype=np.int64)[::-1].copy(),
                   np.zeros((size, len(Slot)), np.int64), np.zeros((size, MAX_PACKET), np.uint8),
                   np.zeros((size, 6)), np.zeros((vehicles, len(Age))))


def sample_channel() -> Channel:
    """A channel of empty arrays with the engine's dtypes (rvzcli.engine.world.sample_world)."""
    f1, f2, i1, i2 = np.zeros(0), np.zeros((0, 0)), np.zeros(0, np.int64), np.zeros((0, 0), np.int64)
    return Channel(f1, i1, i2, i1, i1, i2, np.zeros((0, 0), np.uint8), f2, f2)


# ---------------------------------------------------------------------------------- the loss

@njit(cache=True, _nrt=False)
def loss_probability_now(p: float, burst: float, lost_before: int) -> float:
    """P(this packet is lost) given whether the stream's previous one was (-1: none before)."""
    if lost_before < 0:
        return p
    if lost_before == 1:
        return 1.0 - (1.0 - p) / burst
    return p / burst


# ----------------------------------------------------------------------------------- the pool

@njit(cache=True, _nrt=False)
def _less(slots: np.ndarray, heap: np.ndarray, i: int, j: int) -> bool:
    return slots[heap[i], Slot.key] < slots[heap[j], Slot.key]


@njit(cache=True, _nrt=False)
def _push(ch, slot: int) -> None:  # type: ignore[no-untyped-def]
    heap, slots, c = ch.heap, ch.slots, ch.c
    i = c[Counters.queued]
    heap[i] = slot
    c[Counters.queued] = i + 1
    while i > 0:
        parent = (i - 1) // 2
        if not _less(slots, heap, i, parent):
            break
        heap[i], heap[parent] = heap[parent], heap[i]
        i = parent


@njit(cache=True, _nrt=False)
def pop(ch) -> int:  # type: ignore[no-untyped-def]
    """The slot of the packet due first (the caller checked `due_step`); it leaves the heap (the
    caller frees the slot once it has read it: `release`)."""
    heap, slots, c = ch.heap, ch.slots, ch.c
    top = heap[0]
    n = c[Counters.queued] - 1
    c[Counters.queued] = n
    heap[0] = heap[n]
    i = 0
    while True:
        left, right, smallest = 2 * i + 1, 2 * i + 2, i
        if left < n and _less(slots, heap, left, smallest):
            smallest = left
        if right < n and _less(slots, heap, right, smallest):
            smallest = right
        if smallest == i:
            break
        heap[i], heap[smallest] = heap[smallest], heap[i]
        i = smallest
    return top


@njit(cache=True, _nrt=False)
def due_step(ch) -> int:  # type: ignore[no-untyped-def]
    """The plant step at which the next packet in flight is due; -1 when none is."""
    if ch.c[Counters.queued] == 0:
        return -1
    return ch.slots[ch.heap[0], Slot.due]


@njit(cache=True, _nrt=False)
def release(ch, slot: int) -> None:  # type: ignore[no-untyped-def]
    free = ch.free
    n = free.shape[0] - ch.c[Counters.queued] - 1  # free slots before this one is returned
    free[n] = slot


# --------------------------------------------------------------------------------- the route

@njit(cache=True, _nrt=False)
def route(ch, pkt: np.ndarray, n: int, stream: int, step: int) -> int:  # type: ignore[no-untyped-def]
    """A packet of `stream`, `n` bytes in pkt, sent at plant step `step`: NOW (deliver it at once),
    LOST, FULL (dropped: the pool is full), or the pool slot it waits in."""
    c, p, row = ch.c, ch.p, ch.streams[stream]
    d = row[Stream.direction]
    number = row[Stream.sent]
    row[Stream.sent] = number + 1
    c[Counters.sent_0 + d * PER_DIRECTION] += 1
    key = row[Stream.key]
    chance = loss_probability_now(p[Params.loss_probability], p[Params.loss_burst_length], row[Stream.lost_before])
    lost = chance > 0.0 and rng.uniform(key, number, LOSS_DRAW) < chance
    row[Stream.lost_before] = 1 if lost else 0
    if lost:
        c[Counters.lost_0 + d * PER_DIRECTION] += 1
        return LOST
    delay = p[Params.uplink_delay_s] if d == UPLINK else p[Params.downlink_delay_s]
    if p[Params.jitter_s] > 0.0:
        delay += p[Params.jitter_s] * rng.uniform(key, number, JITTER_DRAW)
    due = step + math.ceil(delay / p[Params.step_s] - 1e-9)
    if c[Counters.reorder] == 0 and row[Stream.last_due] > due:
        due = row[Stream.last_due]  # waits for the stream's previous packet
    row[Stream.last_due] = due
    if due <= step:
        delivered(ch, stream, number)
        return NOW
    if c[Counters.queued] >= ch.heap.shape[0]:
        c[Counters.overflow] += 1
        return FULL
    slot = ch.free[ch.free.shape[0] - c[Counters.queued] - 1]
    s = ch.slots[slot]
    s[Slot.key] = (due << 32) | (c[Counters.order] & MASK32)
    c[Counters.order] += 1
    s[Slot.due], s[Slot.length], s[Slot.stream], s[Slot.number], s[Slot.target] = due, n, stream, number, -1
    b = ch.bytes[slot]
    for i in range(n):
        b[i] = pkt[i]
    _push(ch, slot)
    return slot


@njit(cache=True, _nrt=False)
def delivered(ch, stream: int, number: int) -> None:  # type: ignore[no-untyped-def]
    """Count packet `number` of `stream` delivered, and reordered if a later one of its stream came first."""
    row, c = ch.streams[stream], ch.c
    d = row[Stream.direction]
    c[Counters.delivered_0 + d * PER_DIRECTION] += 1
    if number < row[Stream.newest]:
        c[Counters.reordered_0 + d * PER_DIRECTION] += 1
    else:
        row[Stream.newest] = number


@njit(cache=True, _nrt=False)
def travel_with(ch, slot: int, v: int, parts: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """The setpoint waiting in `slot` is for vehicle v; keep the command's parts (rvzcli.control.base
    Command: own term, virtual force) to give the vehicle when it arrives."""
    ch.slots[slot, Slot.target] = v
    row = ch.parts[slot]
    for i in range(6):
        row[i] = parts[i]


@njit(cache=True, _nrt=False)
def note_age(ch, v: int, mid_s: float, end_s: float, dt: float) -> None:  # type: ignore[no-untyped-def]
    """Vehicle v held a setpoint mid_s old at the middle of a plant step of dt, end_s at its end."""
    a = ch.age[v]
    a[Age.sum_s2] += mid_s * dt
    a[Age.time_s] += dt
    if end_s > a[Age.max_s]:
        a[Age.max_s] = end_s

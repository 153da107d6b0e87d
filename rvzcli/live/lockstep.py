"""Lock-step pacing that packet loss cannot change.

A tick advances only once every vehicle's controller has answered *that* tick (a setpoint the vehicle
obeyed, stamped with the tick's time_boot_ms). What is lost on the way, telemetry or answer, is
recovered by resending the tick's telemetry every `retry_interval_s` of wall clock until the answers
are in (a controller answers a repeated tick again, the same way; the vehicle takes the repeat as
already answered). So loss, duplication and reordering change how long a tick takes, never which
setpoints the plants follow: the run is the fault-free run, only slower.

A controller that answers nothing for `answer_timeout_s` (`connect_timeout_s` before its first
answer) counts as lost: the tick goes on without it, and so does every following tick, each paced to
1 / rate_hz of wall clock divided by `speed` (real time by default), still sending the telemetry and
taking an answer the moment one arrives; the vehicle meanwhile holds after `[link] lost_link_timeout_s`
(rvzcli.onboard.failsafe), as in real-time mode. A lost controller that answers again is waited for
again. One that has answered no tick for `lost_limit_s` of simulated time ends the run
(`controller lost`). The run is never unpaced.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from rvzcli.core import interrupts

FIRST_RETRY_MAX_S = 1.0  # before a controller's first answer the resends back off to this interval
RECEIVE_MAX_S = 0.1  # the longest single wait: a signal noted meanwhile ends the run within this


@dataclass(slots=True)
class LockStepCounters:
    resends: int = 0  # times a tick's telemetry was sent again
    retried_ticks: int = 0  # ticks that needed at least one resend
    unanswered_ticks: int = 0  # ticks after which a controller was declared lost
    lost_ticks: int = 0  # ticks run, paced, while a controller was lost


@dataclass
class LockStep:
    """The waiting of one run in lock-step, for the vehicles (system ids) whose controllers answer."""

    vehicles: tuple[int, ...]
    tick_s: float
    retry_interval_s: float
    answer_timeout_s: float
    connect_timeout_s: float
    lost_limit_s: float
    speed: float
    clock: Callable[[], float]
    present: set[int] = field(default_factory=set)  # vehicles whose controller has been heard (any setpoint)
    lost: set[int] = field(default_factory=set)
    last_answered_s: dict[int, float] = field(default_factory=dict)  # simulated time of its last answered tick
    counters: LockStepCounters = field(default_factory=LockStepCounters)

    def wait(self, time_s: float, answered: set[int], receive: Callable[[float], None],
             resend: Callable[[], None]) -> int | None:
        """Wait for tick `time_s`'s answers: `answered` fills as `receive(timeout)` takes packets in;
        `resend()` sends the tick's telemetry again. Returns the system id of a vehicle whose
        controller has now been lost for `lost_limit_s` (the run ends), or None."""
        start = self.clock()
        paced_end = start + self.tick_s / self.speed if math.isfinite(self.speed) else start
        attempt, next_resend = 0, start + self._retry_s(0)
        while True:
            interrupts.raise_pending()
            missing = set(self.vehicles) - answered
            awaited = missing - self.lost
            now = self.clock()
            if awaited:
                newly_lost = {v for v in awaited if now - start >= self._timeout_s(v)}
                if newly_lost:
                    self.lost |= newly_lost
                    self.counters.unanswered_ticks += 1
                    continue
            elif not missing or now >= paced_end:
                break
            if awaited and now >= next_resend:
                resend()
                self.counters.resends += 1
                self.counters.retried_ticks += attempt == 0
                attempt += 1
                next_resend = now + self._retry_s(attempt)
            until = min([paced_end] if not awaited else
                        [next_resend, *(start + self._timeout_s(v) for v in awaited)])
            receive(min(RECEIVE_MAX_S, max(0.0, until - now)))
        return self._after_tick(time_s, answered)

    def _after_tick(self, time_s: float, answered: set[int]) -> int | None:
        for v in self.vehicles:
            if v not in answered and time_s - self.last_answered_s.get(v, 0.0) >= self.lost_limit_s - 1e-9:
                return v  # the run ends at this tick, which does not run
        if self.lost - answered:
            self.counters.lost_ticks += 1
        for v in answered:
            self.lost.discard(v)
            self.last_answered_s[v] = time_s
        return None

    def _timeout_s(self, vehicle: int) -> float:
        return self.answer_timeout_s if vehicle in self.present else self.connect_timeout_s

    def _retry_s(self, attempt: int) -> float:
        """Resend interval: `retry_interval_s`, backing off to FIRST_RETRY_MAX_S while a controller
        has not been heard yet (it may not have started)."""
        if set(self.vehicles) <= self.present:
            return self.retry_interval_s
        return min(FIRST_RETRY_MAX_S, self.retry_interval_s * 2.0 ** attempt)

"""A control loop's clock: ticks on a monotonic grid, and what they cost.

Tick k's deadline is ``t0 + k / rate`` (``time.monotonic_ns``, never the wall clock, so a
clock change cannot stretch or stop the loop). The loop sleeps to ``SPIN`` before a deadline
and spins the rest (Linux wakes a sleeping thread 50-100 us late), then acts. Per tick it
records the jitter (action time minus deadline), the CPU time of its work
(``time.thread_time_ns``) and whether the work ran past the next deadline (an overrun); a
tick more than one period late skips the deadlines it missed, and the caller steps its model
over the whole gap, so the model's time stays the clock's.
"""

from __future__ import annotations

import contextlib
import gc
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@contextlib.contextmanager
def steady_heap() -> Iterator[None]:
    """Keep the garbage collector's full passes out of a loop's ticks: everything alive when
    the loop starts is collected once and frozen (``gc.freeze``), so a pass scans only what
    the loop itself made. Measured: without it a full pass inside a test process stopped a
    1 kHz stream for 27 ms, which a servo tracking the stream feels as a jolt."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


#: s: sleep until this long before a deadline, then spin
SPIN = 2e-4
#: the most ticks whose timings are kept for the report's percentiles (the newest: 33 minutes
#: at 1 kHz, 32 MB)
KEPT_TICKS = 2_000_000


@dataclass(frozen=True)
class TickStats:
    """What a loop's ticks cost: counts and percentiles in microseconds."""

    ticks: int
    overruns: int
    skipped: int
    jitter_median_us: float
    jitter_p999_us: float
    jitter_max_us: float
    cpu_median_us: float
    cpu_mean_us: float
    cpu_max_us: float

    def line(self, rate: float) -> str:
        return (
            f"{self.ticks} ticks at {rate:g} Hz: jitter median {self.jitter_median_us:.1f} us, "
            f"99.9 % {self.jitter_p999_us:.1f} us, max {self.jitter_max_us:.1f} us; CPU a tick "
            f"median {self.cpu_median_us:.1f} us, mean {self.cpu_mean_us:.1f} us, max "
            f"{self.cpu_max_us:.1f} us; {self.overruns} overruns, {self.skipped} ticks skipped"
        )


class TickClock:
    """Deadlines at ``rate`` Hz from :meth:`start`; :meth:`wait` blocks until the next one and
    returns how many periods have passed since the previous tick (1, or more after an
    overrun); :meth:`done` closes the tick's work."""

    def __init__(self, rate: float, capacity: int):
        self.period_ns = int(round(1e9 / rate))
        n = max(1, min(int(capacity), KEPT_TICKS))
        self._jitter = np.zeros(n)
        self._cpu = np.zeros(n)
        self.ticks = self.overruns = self.skipped = 0
        self.late_us = 0.0
        self._k = 0  # the index of the deadline last waited for
        self.t0 = 0
        self._cpu0 = 0

    def start(self) -> None:
        self.t0 = time.monotonic_ns() + self.period_ns
        self._k = -1

    def deadline(self, k: int) -> int:
        return self.t0 + k * self.period_ns

    def elapsed(self) -> float:
        """Seconds from the first deadline to the last one waited for."""
        return max(self._k, 0) * self.period_ns * 1e-9

    def wait(self) -> int:
        k = self._k + 1
        now = time.monotonic_ns()
        late = (now - self.deadline(k)) // self.period_ns
        if late >= 1:  # the work ran over whole periods: those deadlines are gone
            self.skipped += int(late)
            k += int(late)
        target = self.deadline(k)
        gap = (target - now) * 1e-9
        if gap > SPIN:
            time.sleep(gap - SPIN)
        while time.monotonic_ns() < target:
            pass
        acted = time.monotonic_ns()
        i = self.ticks % self._jitter.size
        self.late_us = (acted - target) * 1e-3  # this tick's
        self._jitter[i] = self.late_us
        steps, self._k = k - self._k, k
        self._cpu0 = time.thread_time_ns()
        return steps

    def done(self) -> None:
        i = self.ticks % self._cpu.size
        self._cpu[i] = (time.thread_time_ns() - self._cpu0) * 1e-3
        if time.monotonic_ns() > self.deadline(self._k + 1):
            self.overruns += 1
        self.ticks += 1

    def stats(self) -> TickStats:
        n = min(self.ticks, self._jitter.size)
        if n == 0:
            return TickStats(0, 0, 0, *([float("nan")] * 6))
        j, c = self._jitter[:n], self._cpu[:n]
        return TickStats(
            self.ticks,
            self.overruns,
            self.skipped,
            float(np.median(j)),
            float(np.quantile(j, 0.999)),
            float(j.max()),
            float(np.median(c)),
            float(c.mean()),
            float(c.max()),
        )

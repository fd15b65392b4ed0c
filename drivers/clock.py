"""Clocks for the streamer: the monotonic wall clock, or any object with the same two methods."""

from __future__ import annotations

import time
from typing import Protocol

__all__ = ["Clock", "MonotonicClock", "ManualClock"]

_SPIN_S = 0.002  # the last stretch before a deadline is spun, not slept, for sub-millisecond jitter


class Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        while True:
            remaining = t - time.perf_counter()
            if remaining <= 0:
                return
            if remaining > _SPIN_S:
                time.sleep(remaining - _SPIN_S)


class ManualClock:
    """Simulated time that jumps to each deadline: deterministic streaming against the simulator."""

    def __init__(self, start: float = 0.0) -> None:
        self.t = start

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def __call__(self) -> float:
        return self.t

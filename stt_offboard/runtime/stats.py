"""Loop statistics of the 50 Hz control task: period, jitter, overruns, compute time, pose age.

Pure bookkeeping (times are arguments). Percentiles over the whole run from bounded reservoirs
(the last ``keep`` ticks: 30 min at 50 Hz by default), so memory stays flat on a long flight.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np


def _p99(values: collections.deque[float]) -> float:
    if not values:
        return math.nan
    return float(np.percentile(np.fromiter(values, dtype=np.float64), 99.0))


@dataclass(slots=True)
class LoopStats:
    nominal_period_s: float = 0.02
    keep: int = 90_000
    ticks: int = 0
    overruns: int = 0
    overruns_in_row: int = 0
    setpoints: int = 0
    last_period_ms: float = math.nan
    _first_t_s: float | None = None
    _last_t_s: float | None = None
    _periods_s: collections.deque[float] = field(default_factory=collections.deque)
    _tick_us: collections.deque[float] = field(default_factory=collections.deque)
    _pose_age_s: collections.deque[float] = field(default_factory=collections.deque)
    _tick_us_sum: float = 0.0

    def _push(self, q: collections.deque[float], v: float) -> None:
        q.append(v)
        if len(q) > self.keep:
            q.popleft()

    def overrun(self, missed_ticks: int = 1) -> None:
        """A tick started more than one period late (the schedule skipped ``missed_ticks``
        slots; each is one overrun: nothing was sent in any of them)."""
        self.overruns += missed_ticks
        self.overruns_in_row += missed_ticks

    def tick(self, now_s: float, tick_us: float, pose_age_s: float, sent: bool) -> None:
        if self._last_t_s is not None:
            period = now_s - self._last_t_s
            self.last_period_ms = period * 1e3
            self._push(self._periods_s, period)
            if period <= 1.5 * self.nominal_period_s:
                self.overruns_in_row = 0
        else:
            self._first_t_s = now_s
        self._last_t_s = now_s
        self.ticks += 1
        self._tick_us_sum += tick_us
        self._push(self._tick_us, tick_us)
        if math.isfinite(pose_age_s) and sent:
            self._push(self._pose_age_s, pose_age_s)
        if sent:
            self.setpoints += 1

    def rate_hz(self) -> float:
        if self._first_t_s is None or self._last_t_s is None or self.ticks < 2:
            return math.nan
        return (self.ticks - 1) / max(self._last_t_s - self._first_t_s, 1e-9)

    def jitter_p99_ms(self) -> float:
        if not self._periods_s:
            return math.nan
        dev = collections.deque(abs(p - self.nominal_period_s) for p in self._periods_s)
        return _p99(dev) * 1e3

    def tick_us_mean(self) -> float:
        return self._tick_us_sum / self.ticks if self.ticks else math.nan

    def tick_us_p99(self) -> float:
        return _p99(self._tick_us)

    def tick_us_max(self) -> float:
        return max(self._tick_us) if self._tick_us else math.nan

    def pose_age_p99_ms(self) -> float:
        return _p99(self._pose_age_s) * 1e3

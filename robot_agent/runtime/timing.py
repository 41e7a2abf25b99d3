"""The adaptive sampling period δ_k (paper, section IV: "the sampling time is calculated based on
the average past results", after [17]).

Each agent measures how long its control cycles take and sets its next period from the mean of
the last M durations, with a safety margin, inside fixed bounds::

    δ_k = clip((1 + margin) · mean(d_{k-M} … d_{k-1}), δ_min, δ_max)

so a slower computer simply runs at a longer period instead of overrunning. Agents therefore run
asynchronously, each at its own pace; the NMPC takes δ_k as a parameter of every solve, so a new
δ never rebuilds anything. Durations are in seconds, measured with ``time.monotonic()``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class SamplingSettings:
    """Bounds and averaging of the sampling period.

    Attributes:
        window: M, the number of past cycle durations averaged.
        margin: relative safety margin added to the mean (0.25: 25 % longer than the mean).
        minimum, maximum: bounds of δ_k [s].
        initial: δ before any cycle was measured [s].
    """

    window: int = 20
    margin: float = 0.25
    minimum: float = 0.02
    maximum: float = 0.075  # the paper's δ; above it Table I's follower 1 fails (12) in discrete time
    initial: float = 0.05

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError("window must be >= 1 cycle")
        if not (math.isfinite(self.margin) and self.margin >= 0.0):
            raise ValueError("margin must be >= 0")
        if not (0.0 < self.minimum <= self.initial <= self.maximum):
            raise ValueError("sampling bounds must satisfy 0 < minimum <= initial <= maximum")


class SamplingPeriod:
    """The current δ_k, updated from measured cycle durations; counts overruns."""

    def __init__(self, settings: SamplingSettings | None = None) -> None:
        self.settings = settings or SamplingSettings()
        self._durations: deque[float] = deque(maxlen=self.settings.window)
        self._period = self.settings.initial
        self.cycles = 0
        self.overruns = 0

    @property
    def period(self) -> float:
        """δ_k [s] for the next cycle."""
        return self._period

    def record(self, duration: float) -> float:
        """Record a finished cycle's duration [s]; returns the new δ_k [s].

        A cycle longer than the period it was given counts as an overrun. Non-finite or negative
        durations (a clock fault) are ignored.
        """
        if not (math.isfinite(duration) and duration >= 0.0):
            return self._period
        self.cycles += 1
        if duration > self._period:
            self.overruns += 1
        self._durations.append(duration)
        mean = sum(self._durations) / len(self._durations)
        target = (1.0 + self.settings.margin) * mean
        self._period = min(max(target, self.settings.minimum), self.settings.maximum)
        return self._period

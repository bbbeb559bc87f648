"""Time sources for the fake fleet: real time by default, a hand-driven one for tests.

The fake runs in real time because MAVSDK does; tests of failsafe timing or
dynamics inject a `ManualClock` and advance it themselves, so the same inputs
give the same outputs.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """A monotonic time source in seconds."""

    def now(self) -> float: ...


class MonotonicClock:
    """Wall-clock time (time.monotonic)."""

    def now(self) -> float:
        return time.monotonic()


class ManualClock:
    """A clock that moves only when told to."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = start

    def now(self) -> float:
        return self._t

    def advance(self, seconds: float) -> float:
        if seconds < 0:
            raise ValueError("a clock cannot go backwards")
        self._t += seconds
        return self._t

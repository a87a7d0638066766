"""The one clock abstraction (trio's idea): cores never read time, they are handed ``now``.

``VirtualClock`` jumps straight to the next deadline, so a 10 s trial runs as fast as the CPU
allows and tests never sleep. The wall-clock implementation used by the real-time processes lives
beside it and exposes the same two methods, so the code that wires cores together does not care
which one it has.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now_s(self) -> float:
        """Seconds since the clock's epoch (the start of the run)."""
        ...

    def advance_to(self, t_s: float) -> None:
        """Return once ``now_s() >= t_s`` (a jump for virtual time, a wait for wall time)."""
        ...


class VirtualClock:
    """Time that moves only when told to, and only forwards."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = start_s

    def now_s(self) -> float:
        return self._now_s

    def advance_to(self, t_s: float) -> None:
        if t_s > self._now_s:
            self._now_s = t_s


class WallClock:
    """Monotonic wall time relative to construction; ``advance_to`` sleeps (coarse, ~1 ms).

    Sub-millisecond schedules in the real-time shells use their own precise timer on top of
    ``now_s``; this class only gives them a shared epoch and the same interface as virtual time.
    """

    def __init__(self) -> None:
        self._t0_ns = time.monotonic_ns()

    def now_s(self) -> float:
        return (time.monotonic_ns() - self._t0_ns) * 1e-9

    def advance_to(self, t_s: float) -> None:
        dt = t_s - self.now_s()
        if dt > 0:
            time.sleep(dt)

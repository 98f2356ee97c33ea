"""The one time base: simulated time in simulation, the host clock on the real robot.

Services stamp messages with ``clock.now_ns()``. In simulation the robot bridge
publishes ``tamp/sim/clock`` and every other service follows it with a
:class:`FollowedClock`, so the log and the logic share the simulator's time.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """Something that tells the time base in nanoseconds."""

    def now_ns(self) -> int: ...


class WallClock:
    """The host clock (the real robot's time base)."""

    def now_ns(self) -> int:
        return time.time_ns()


class FollowedClock:
    """The latest time heard on tamp/sim/clock (0 before the first tick)."""

    def __init__(self) -> None:
        self._ns = 0
        self._cond = threading.Condition()

    def update(self, ns: int) -> None:
        with self._cond:
            if ns > self._ns:
                self._ns = ns
                self._cond.notify_all()

    def now_ns(self) -> int:
        return self._ns

    def wait_until(self, ns: int, timeout_s: float) -> bool:
        """Block until the clock reaches ``ns`` (True) or the wall timeout passes (False)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._ns >= ns, timeout=timeout_s)


class ManualClock:
    """A clock the owner sets (the simulator's own clock, and tests)."""

    def __init__(self, ns: int = 0) -> None:
        self.ns = ns

    def now_ns(self) -> int:
        return self.ns

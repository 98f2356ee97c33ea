"""How fast simulated time runs against the wall clock.

``speed`` X > 0: X times real time. ``speed`` 0: as fast as possible while a command
runs, real time while idle (an idle robot must not flood the bus with clock ticks).
The pacer only computes how long to wait; the loop does the waiting, so this is testable
without sleeping.
"""

from __future__ import annotations


class Pacer:
    """Wall-clock deadlines for successive ticks of dt_s simulated seconds."""

    MAX_LAG_S = 0.5
    """Falling further behind than this is forgiven instead of caught up in a burst."""

    def __init__(self, speed: float, now_s: float) -> None:
        if speed < 0.0:
            raise ValueError(f"--speed {speed}: must be >= 0")
        self.speed = speed
        self._deadline_s = now_s

    def wait_s(self, dt_s: float, busy: bool, now_s: float) -> float:
        """Seconds to wait before the next tick."""
        speed = self.speed if self.speed > 0.0 else (0.0 if busy else 1.0)
        if speed == 0.0:
            self._deadline_s = now_s
            return 0.0
        self._deadline_s = max(self._deadline_s + dt_s / speed, now_s - self.MAX_LAG_S)
        return max(0.0, self._deadline_s - now_s)

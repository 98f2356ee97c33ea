"""Lockstep at --speed 0: the simulator runs as fast as the processes watching it can follow, no faster.

Why: at --speed 0 the simulator ticked as fast as the machine let it, about 40x real time on a drive, and
nothing bound how far it got ahead of mocap and the executive. A change during a drive had to travel from
the simulator through mocap to the executive and back as a stop while the simulated robot drove on, so
how late the stop came, in sim time, was whatever the wall clock and the machine's load made it. The
tests of such reactions ran at 1.5-4x real time to win that race, and a loaded machine could still lose
it (issue 21). Now a process that must not be outrun (a *follower*) says up to which sim time it has
handled its input, and the simulator does not tick more than :data:`LEAD_NS` past the slowest follower
that holds it. The bound is in sim time: a reaction comes as soon in the log on a loaded machine as on a
quiet one, and an episode still runs as fast as its slowest follower.

- A follower enrols by publishing on ``tamp/sim/follow/<its name>`` (:class:`Follower`); the simulator
  waits for it only while its health token is present, so a killed follower does not freeze the world (the
  bridge's watchdog must still stop the robot a killed planner was driving).
- A follower waiting for sim time to pass (the executive waiting for the world state from after a stop)
  releases its hold (``holding`` false): it would otherwise wait for a simulator that waits for it.
- A follower silent for :data:`STALL_S` of wall time while it holds the simulator back is let go, with a
  warning on the simulator's log, until it next speaks: a bug in a follower slows an episode, it does not
  hang it.

Only the simulator at --speed 0 waits. At a real-time speed the simulated world, like the real one, does
not wait for anybody, and the real robot ignores followers.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from services.kernel import messages as m

LEAD_NS = 1_000_000_000
"""How far (sim time) the simulator may run ahead of a holding follower. A follower reacts to what it sees
within this much sim time at most (the robot's base covers at most 0.3 m in it)."""
PERIOD_NS = 250_000_000
"""A follower reports its progress every this much sim time it handles (4 messages per simulated second)."""
STALL_S = 10.0
"""Wall seconds a holding follower may stay silent while the simulator waits for it before it is let go."""
STOP_CHECK_S = 0.1
"""A waiting tick looks at its stop event this often (the event cannot wake the condition it waits on)."""


class Follower:
    """The follower's side: says how far in sim time this process has handled its input.

    ``port`` is anything with ``publish(topic, msg, key=...)`` (a Bus, a FakeBus); ``name`` must
    be the name of the process's health token (its service name), by which the simulator knows it is alive.
    Safe to call from several threads.
    """

    def __init__(self, port: Any, name: str, period_ns: int = PERIOD_NS) -> None:
        self.port = port
        self.name = name
        self.period_ns = period_ns
        self._lock = threading.Lock()
        self._sent_ns: int | None = None
        self._holding = False

    def handled(self, through_ns: int) -> None:
        """Everything up to ``through_ns`` has been handled: hold the simulator at most LEAD_NS past it.

        Published when the hold starts, and then at most once per period of sim time handled.
        """
        with self._lock:
            if self._holding and self._sent_ns is not None and through_ns < self._sent_ns + self.period_ns:
                return
            self._holding = True
            self._sent_ns = max(through_ns, self._sent_ns or 0)
            self.port.publish(m.SIM_FOLLOW, m.SimFollow(follower=self.name, through_ns=self._sent_ns),
                              key=m.follow_key(self.name))

    def release(self) -> None:
        """Let the simulator run on without this process (until it next calls ``handled``)."""
        with self._lock:
            if not self._holding:
                return
            self._holding = False
            self.port.publish(m.SIM_FOLLOW, m.SimFollow(follower=self.name, through_ns=self._sent_ns or 0,
                                                        holding=False), key=m.follow_key(self.name))

    @property
    def holding(self) -> bool:
        return self._holding


@dataclass
class _Heard:
    through_ns: int
    holding: bool
    heard_s: float


class Followers:
    """The simulator's side: who holds it back, and waiting until they have caught up.

    ``clock_s`` is the wall clock (monotonic) the stall bound is measured on; a test passes its own.
    """

    def __init__(self, lead_ns: int = LEAD_NS, stall_s: float = STALL_S,
                 clock_s: Callable[[], float] = time.monotonic) -> None:
        self.lead_ns = lead_ns
        self.stall_s = stall_s
        self._clock_s = clock_s
        self._cond = threading.Condition()
        self._heard: dict[str, _Heard] = {}
        self._alive: set[str] = set()
        self.let_go = 0
        """Followers let go for stalling (each also logged)."""

    def on_follow(self, msg: m.SimFollow) -> None:
        """A follower's report (a bus callback)."""
        with self._cond:
            self._heard[msg.follower] = _Heard(msg.through_ns, msg.holding, self._clock_s())
            self._cond.notify_all()

    def on_liveliness(self, service: str, alive: bool) -> None:
        """A health token came or went; a follower whose token went is forgotten (it holds nothing)."""
        with self._cond:
            if alive:
                self._alive.add(service)
            else:
                self._alive.discard(service)
                self._heard.pop(service, None)
            self._cond.notify_all()

    def holding_back(self, tick_ns: int, since_ns: int) -> list[str]:
        """The live followers that a tick at ``tick_ns`` would outrun by more than the lead, sorted.

        since_ns: when this simulator started (or resumed). The first lead after it runs without waiting:
        a resumed simulator's followers last reported the time of the one before, and can only catch up
        with this one on its ticks.
        """
        with self._cond:
            return self._holding_back(tick_ns, since_ns)

    def _holding_back(self, tick_ns: int, since_ns: int) -> list[str]:
        limit = tick_ns - self.lead_ns
        if limit <= since_ns:
            return []
        return sorted(name for name, heard in self._heard.items()
                      if heard.holding and name in self._alive and heard.through_ns < limit)

    def wait(self, tick_ns: int, since_ns: int, stop: threading.Event,
             warn: Callable[[str], None] = lambda line: None) -> None:
        """Block until no follower holds a tick at ``tick_ns`` back, ``stop`` is set, or stalled ones are let go."""
        with self._cond:
            while not stop.is_set():
                behind = self._holding_back(tick_ns, since_ns)
                if not behind:
                    return
                now = self._clock_s()
                stalled = [n for n in behind if now - self._heard[n].heard_s >= self.stall_s]
                for name in stalled:
                    heard = self._heard[name]
                    heard.holding = False
                    self.let_go += 1
                    warn(f"lockstep: {name} has not followed past {heard.through_ns / 1e9:.2f} s for "
                         f"{self.stall_s:.0f} s of wall time; the simulation runs on without it until it "
                         "reports again")
                if stalled:
                    continue
                oldest = min(self._heard[n].heard_s for n in behind)
                # woken by a report or a token; the timeout only re-checks the stall bound and ``stop``
                self._cond.wait(min(STOP_CHECK_S, max(0.001, oldest + self.stall_s - now)))

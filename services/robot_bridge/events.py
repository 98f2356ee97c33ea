"""World events injected into the simulation at a simulated time, to test reactivity.

``--event T:KIND:ARGS`` with KIND one of move:OBJ:x,y,z (teleport the object's
position), remove:OBJ (it no longer exists), spill:OBJ (it loses every affordance it
has), grip_fail:OBJ (the next grip of it fails once). T is seconds of simulated time,
or ``stepK+S``: S seconds after the robot began step K (from 1) of the first plan that
reaches it. The second form pins an event to what the robot does, whatever the time
planning took ("2 s into the first drive"), so a test acts when the episode is where
it means, not at a wall-clock guess.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

from services.kernel.errors import InputError

EVENT_KINDS = ("move", "remove", "spill", "grip_fail")


class EventError(InputError):
    """An --event flag that cannot be parsed; the message names the flag and what is wrong."""


@dataclass(frozen=True)
class ScheduledEvent:
    """One event: when (sim ns), what, on which object, and (for move) where to."""

    at_ns: int
    kind: str
    object: str
    position: tuple[float, float, float] | None = None
    after_step: int | None = None
    """stepK+S: K (from 1); at_ns is then S, counted from the start of that step (see arm)."""

    def describe(self) -> str:
        where = "" if self.position is None else " to ({:.3f}, {:.3f}, {:.3f})".format(*self.position)
        when = f"step {self.after_step} + {self.at_ns / 1e9:.2f} s" if self.after_step else f"{self.at_ns / 1e9:.2f} s"
        return f"event at {when}: {self.kind} {self.object}{where}"


def parse_event(text: str) -> ScheduledEvent:
    """Parse T:KIND:ARGS, raising EventError with the flag and the problem."""
    parts = text.split(":")
    if len(parts) < 3:
        raise EventError(f"--event {text!r}: expected T:KIND:ARGS, e.g. 5:remove:ladle")
    time_text, kind, args = parts[0], parts[1], parts[2:]
    relative = re.fullmatch(r"step([1-9][0-9]*)\+(.+)", time_text)
    after_step = int(relative.group(1)) if relative else None
    try:
        at_s = float(relative.group(2) if relative else time_text)
    except ValueError:
        raise EventError(f"--event {text!r}: time {time_text!r} is not seconds or stepK+seconds") from None
    if not math.isfinite(at_s) or at_s < 0.0:
        raise EventError(f"--event {text!r}: time must be >= 0 seconds")
    if kind not in EVENT_KINDS:
        raise EventError(f"--event {text!r}: kind {kind!r} is not one of {', '.join(EVENT_KINDS)}")
    expected = 2 if kind == "move" else 1
    if len(args) != expected or not args[0]:
        form = "move:OBJ:x,y,z" if kind == "move" else f"{kind}:OBJ"
        raise EventError(f"--event {text!r}: expected T:{form}")
    position = None
    if kind == "move":
        try:
            values = tuple(float(v) for v in args[1].split(","))
        except ValueError:
            values = ()
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            raise EventError(f"--event {text!r}: position {args[1]!r} is not x,y,z in metres")
        position = (values[0], values[1], values[2])
    return ScheduledEvent(at_ns=round(at_s * 1e9), kind=kind, object=args[0], position=position,
                          after_step=after_step)


def check_event_objects(events: Iterable[ScheduledEvent], known: set[str]) -> None:
    """Every event names an object of the scene (EventError otherwise)."""
    for event in events:
        if event.object not in known:
            flag = f"{event.at_ns / 1e9:g}:{event.kind}:{event.object}"
            raise EventError(f"--event {flag}: the scene has no object {event.object!r} "
                             f"(it has {', '.join(sorted(known))})")


def arm(events: list[ScheduledEvent], step_index: int, now_ns: int) -> list[ScheduledEvent]:
    """The events with stepK+S for the step (from 0) that begins now made absolute: S after now."""
    return [ScheduledEvent(now_ns + e.at_ns, e.kind, e.object, e.position) if e.after_step == step_index + 1 else e
            for e in events]


def due(events: list[ScheduledEvent], now_ns: int) -> list[ScheduledEvent]:
    """Remove and return the events whose time has come, in time order (stable for ties)."""
    ready = [e for e in events if e.after_step is None and e.at_ns <= now_ns]
    for event in ready:
        events.remove(event)
    return sorted(ready, key=lambda e: e.at_ns)

"""World events injected into the simulation at a simulated time, to test reactivity.

``--event T:KIND:ARGS`` with KIND one of move:OBJ:x,y,z (teleport the object's
position), remove:OBJ (it no longer exists), spill:OBJ (it loses every affordance it
has), grip_fail:OBJ (the next grip of it fails once).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

EVENT_KINDS = ("move", "remove", "spill", "grip_fail")


class EventError(ValueError):
    """An --event flag that cannot be parsed; the message names the flag and what is wrong."""


@dataclass(frozen=True)
class ScheduledEvent:
    """One event: when (sim ns), what, on which object, and (for move) where to."""

    at_ns: int
    kind: str
    object: str
    position: tuple[float, float, float] | None = None

    def describe(self) -> str:
        where = "" if self.position is None else " to ({:.3f}, {:.3f}, {:.3f})".format(*self.position)
        return f"event at {self.at_ns / 1e9:.2f} s: {self.kind} {self.object}{where}"


def parse_event(text: str) -> ScheduledEvent:
    """Parse T:KIND:ARGS, raising EventError with the flag and the problem."""
    parts = text.split(":")
    if len(parts) < 3:
        raise EventError(f"--event {text!r}: expected T:KIND:ARGS, e.g. 5:remove:ladle")
    time_text, kind, args = parts[0], parts[1], parts[2:]
    try:
        at_s = float(time_text)
    except ValueError:
        raise EventError(f"--event {text!r}: time {time_text!r} is not a number of seconds") from None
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
    return ScheduledEvent(at_ns=round(at_s * 1e9), kind=kind, object=args[0], position=position)


def check_event_objects(events: Iterable[ScheduledEvent], known: set[str]) -> None:
    """Every event names an object of the scene (EventError otherwise)."""
    for event in events:
        if event.object not in known:
            flag = f"{event.at_ns / 1e9:g}:{event.kind}:{event.object}"
            raise EventError(f"--event {flag}: the scene has no object {event.object!r} "
                             f"(it has {', '.join(sorted(known))})")


def due(events: list[ScheduledEvent], now_ns: int) -> list[ScheduledEvent]:
    """Remove and return the events whose time has come, in time order (stable for ties)."""
    ready = [e for e in events if e.at_ns <= now_ns]
    for event in ready:
        events.remove(event)
    return sorted(ready, key=lambda e: e.at_ns)

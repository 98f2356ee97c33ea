"""What a motion-capture source yields, independent of where it came from.

A :class:`Frame` is one capture instant: named rigid bodies with their poses.
A :class:`ContentsObservation` is the simulated perception of what each
container holds (the sim source has it; OptiTrack does not).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from services.kernel import messages as m

ROBOT_BODY = "stretch"
"""The rigid-body name of the robot base in every source."""

FRAME_RATE_HZ = 240
"""The OptiTrack system's frame rate (paper, section IV-A)."""


@dataclass
class Frame:
    """One capture instant. stamp_ns: time base of the capture; number: the source's frame counter."""

    stamp_ns: int
    number: int
    bodies: list[m.RigidBody]

    def to_message(self) -> m.MocapFrame:
        """The bus message of this frame (the header is filled in when published)."""
        return m.MocapFrame(frame=self.number, bodies=list(self.bodies))

    @classmethod
    def from_message(cls, msg: m.MocapFrame) -> Frame:
        """A frame read back from the bus or a log; its stamp is the message's."""
        return cls(stamp_ns=msg.header.stamp_ns, number=msg.frame, bodies=list(msg.bodies))


@dataclass
class ContentsObservation:
    """has: affordances each body currently has; present: whether it is still in the world."""

    stamp_ns: int
    has: dict[str, list[str]] = field(default_factory=dict)
    present: dict[str, bool] = field(default_factory=dict)

    @classmethod
    def from_truth(cls, truth: m.SimTruth) -> ContentsObservation:
        """The contents the simulator reports in one ground-truth sample."""
        return cls(stamp_ns=truth.header.stamp_ns,
                   has={b.name: sorted(b.has) for b in truth.bodies},
                   present={b.name: b.present for b in truth.bodies})

"""The gate every frame passes before anyone sees it: bad bodies and bad stamps are dropped and counted.

Dropping is per rigid body where the body alone is wrong (an unknown name, a NaN,
a quaternion that is not unit), so one bad marker set does not blind the whole
frame; a frame whose stamp goes backwards is dropped whole, because the estimator
reasons in time. Every drop is counted under its reason.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from services.kernel import messages as m
from services.kernel.pose import IDENTITY_QUAT, quat_norm
from services.mocap.frames import Frame

UNKNOWN_BODY = "unknown_body"
NOT_FINITE = "not_finite"
NON_UNIT_QUATERNION = "non_unit_quaternion"
TIME_BACKWARDS = "time_backwards"
TRUNCATED_PACKET = "truncated_packet"
NO_MODEL_DEFINITION = "no_model_definition"

DROP_REASONS = (UNKNOWN_BODY, NOT_FINITE, NON_UNIT_QUATERNION, TIME_BACKWARDS, TRUNCATED_PACKET,
                NO_MODEL_DEFINITION)

QUATERNION_TOLERANCE = 1e-3
"""How far from 1 a quaternion's norm may be: float32 streams round to ~1e-7, so 1e-3 is a real error."""


class DropCounts:
    """Dropped frames and bodies by reason (single-threaded: each source owns one)."""

    def __init__(self) -> None:
        self.by_reason: dict[str, int] = {}

    def count(self, reason: str, n: int = 1) -> None:
        self.by_reason[reason] = self.by_reason.get(reason, 0) + n

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def snapshot(self) -> dict[str, int]:
        return dict(sorted(self.by_reason.items()))


class FrameFilter:
    """Drops what must not reach the world state.

    known_bodies: the names allowed through (None: any name, e.g. sim truth with no
    scene loaded yet). Untracked bodies carry no trustworthy pose, so their pose is
    replaced by the identity rather than checked.
    """

    def __init__(self, known_bodies: Iterable[str] | None = None, drops: DropCounts | None = None) -> None:
        self.known = None if known_bodies is None else frozenset(known_bodies)
        self.drops = drops or DropCounts()
        self.last_stamp_ns: int | None = None
        self._passed: dict[str, tuple[tuple[float, ...], tuple[float, ...], float]] = {}
        """Per body name, the position, orientation and error of the last tracked pose that passed."""

    def set_known_bodies(self, names: Iterable[str] | None) -> None:
        """Change the names allowed through (a new scene arrived)."""
        self.known = None if names is None else frozenset(names)

    def check_body(self, body: m.RigidBody) -> tuple[m.RigidBody | None, str | None]:
        """(the body to pass on, None) or (None, the drop reason)."""
        if self.known is not None and body.name not in self.known:
            return None, UNKNOWN_BODY
        if not body.tracked:
            return m.RigidBody(name=body.name, id=body.id, pose=m.Pose(position=(0.0, 0.0, 0.0),
                               orientation=IDENTITY_QUAT), tracked=False, error_m=0.0), None
        pose = body.pose
        seen = (pose.position, pose.orientation, body.error_m)
        if self._passed.get(body.name) == seen:
            # the values that passed last time (a body standing still: most of them, in most frames) pass
            # again; comparing the tuples, which are often the very same objects, costs a fraction of the checks
            return body, None
        values = (*pose.position, *pose.orientation, body.error_m)
        if not all(map(math.isfinite, values)):  # map, not a generator: this runs per body at 240 Hz
            return None, NOT_FINITE
        if abs(quat_norm(pose.orientation) - 1.0) > QUATERNION_TOLERANCE:
            return None, NON_UNIT_QUATERNION
        self._passed[body.name] = seen
        return body, None

    def accept(self, frame: Frame) -> Frame | None:
        """The frame with its bad bodies removed, or None when the whole frame is dropped.

        A stamp equal to the previous one counts as going backwards: time must advance.
        """
        if self.last_stamp_ns is not None and frame.stamp_ns <= self.last_stamp_ns:
            self.drops.count(TIME_BACKWARDS)
            return None
        kept: list[m.RigidBody] = []
        for body in frame.bodies:
            good, reason = self.check_body(body)
            if reason is not None:
                self.drops.count(reason)
            else:
                kept.append(good)  # type: ignore[arg-type]
        if not kept and frame.bodies:
            return None  # every body was bad and is already counted under its reason
        self.last_stamp_ns = frame.stamp_ns
        return Frame(stamp_ns=frame.stamp_ns, number=frame.number, bodies=kept)

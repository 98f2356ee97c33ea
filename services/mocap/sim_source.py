"""The simulated motion capture: 50 Hz ground truth in, 240 Hz frames out.

The simulator publishes its truth at its own rate; OptiTrack runs at 240 Hz.
:class:`SimMocap` emits every frame of the 240 Hz grid that falls between two
truth samples, interpolating poses (linear position, slerp orientation), and can
add the imperfections of a real system: position noise (seeded), latency and
dropped frames, all off by default. A body that moved between two truth samples
faster than anything in the scene can move (an injected event teleported it) is not
slid through the space between: it shows at its new place from the next frame on,
as real motion capture would see it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from services.kernel import messages as m
from services.kernel.pose import interpolate_pose
from services.mocap.frame_filter import TIME_BACKWARDS, DropCounts
from services.mocap.frames import FRAME_RATE_HZ, ROBOT_BODY, ContentsObservation, Frame

NS_PER_S = 1_000_000_000
JUMP_SPEED_M_S = 3.0
"""Faster than this between two truth samples is a jump, not a motion (the Stretch moves < 1 m/s)."""


@dataclass
class SimMocapOptions:
    """noise_m: position sigma per axis; latency_ns: delay before a frame is released;
    drop_rate: probability a frame is lost; max_gap_s: longer truth gaps are not filled in."""

    rate_hz: int = FRAME_RATE_HZ
    noise_m: float = 0.0
    latency_ns: int = 0
    drop_rate: float = 0.0
    seed: int = 0
    max_gap_s: float = 0.5


def grid_stamp_ns(index: int, rate_hz: int) -> int:
    """The stamp of frame ``index`` of the capture grid (integer ns, rounded down)."""
    return index * NS_PER_S // rate_hz


def first_index_after(stamp_ns: int, rate_hz: int) -> int:
    """The smallest grid index whose stamp is strictly after ``stamp_ns``."""
    index = stamp_ns * rate_hz // NS_PER_S
    while grid_stamp_ns(index, rate_hz) <= stamp_ns:
        index += 1
    while index > 0 and grid_stamp_ns(index - 1, rate_hz) > stamp_ns:
        index -= 1
    return index


def truth_poses(truth: m.SimTruth) -> dict[str, m.Pose]:
    """Name -> pose of the robot and every present body of a truth sample."""
    poses = {ROBOT_BODY: truth.robot}
    for body in truth.bodies:
        if body.present:
            poses[body.name] = body.pose
    return poses


class SimMocap:
    """Turns SimTruth samples into 240 Hz frames. Pure: time comes from the truth stamps."""

    def __init__(self, options: SimMocapOptions | None = None, drops: DropCounts | None = None) -> None:
        self.options = options or SimMocapOptions()
        self.drops = drops or DropCounts()
        self._rng = np.random.default_rng(self.options.seed)
        self._prev_stamp_ns: int | None = None
        self._prev_poses: dict[str, m.Pose] = {}
        self._ids: dict[str, int] = {ROBOT_BODY: 1}
        self._pending: deque[Frame] = deque()

    def body_id(self, name: str) -> int:
        """A stable id per body name: the robot is 1, others numbered in order of first sight."""
        if name not in self._ids:
            self._ids[name] = len(self._ids) + 1
        return self._ids[name]

    def push(self, truth: m.SimTruth) -> tuple[list[Frame], ContentsObservation | None]:
        """The frames released by one truth sample, and its contents observation.

        A truth whose stamp does not advance is dropped (counted) and yields nothing.
        """
        stamp = truth.header.stamp_ns
        if self._prev_stamp_ns is not None and stamp <= self._prev_stamp_ns:
            self.drops.count(TIME_BACKWARDS)
            return [], None
        rate = self.options.rate_hz
        poses = truth_poses(truth)
        for name in sorted(poses):
            self.body_id(name)
        prev = self._prev_stamp_ns
        if prev is None or stamp - prev > self.options.max_gap_s * NS_PER_S:
            # first sample or a long pause: restart the grid at this sample instead of
            # inventing a flood of frames; only a grid point at or before it is captured
            index = stamp * rate // NS_PER_S
            on_grid = prev is None and grid_stamp_ns(index, rate) == stamp
            resumed = prev is not None and grid_stamp_ns(index, rate) > prev
            captured = [self._capture(index, poses, poses, stamp, stamp)] if on_grid or resumed else []
        else:
            captured = []
            index = first_index_after(prev, rate)
            while grid_stamp_ns(index, rate) <= stamp:
                captured.append(self._capture(index, self._prev_poses, poses, prev, stamp))
                index += 1
        self._prev_stamp_ns = stamp
        self._prev_poses = poses
        for frame in captured:
            if self.options.drop_rate > 0.0 and self._rng.random() < self.options.drop_rate:
                continue
            self._pending.append(frame)
        return self._release(stamp), ContentsObservation.from_truth(truth)

    def _capture(self, index: int, before: dict[str, m.Pose], after: dict[str, m.Pose],
                 t0_ns: int, t1_ns: int) -> Frame:
        stamp = grid_stamp_ns(index, self.options.rate_hz)
        alpha = 1.0 if t1_ns == t0_ns else (stamp - t0_ns) / (t1_ns - t0_ns)
        alpha = min(1.0, max(0.0, alpha))
        bodies = []
        jump_m = JUMP_SPEED_M_S * (t1_ns - t0_ns) / NS_PER_S
        for name in sorted(after):
            pose = after[name]
            if name in before and math.dist(before[name].position, pose.position) <= jump_m:
                pose = interpolate_pose(before[name], pose, alpha)
            if self.options.noise_m > 0.0:
                noise = self._rng.normal(0.0, self.options.noise_m, 3)
                pose = m.Pose(position=tuple(float(p + n) for p, n in zip(pose.position, noise, strict=True)),
                              orientation=pose.orientation)  # type: ignore[arg-type]
            bodies.append(m.RigidBody(name=name, id=self._ids[name], pose=pose))
        return Frame(stamp_ns=stamp, number=index, bodies=bodies)

    def _release(self, now_ns: int) -> list[Frame]:
        """Frames whose latency has elapsed by ``now_ns`` (sim time), oldest first."""
        out = []
        while self._pending and self._pending[0].stamp_ns + self.options.latency_ns <= now_ns:
            out.append(self._pending.popleft())
        return out

"""What the mocap service does with each input, bus-agnostic so a FakeBus can drive it.

frame -> filter -> tamp/mocap/frame (stamped with the frame's own time) -> world
state estimator -> tamp/world/state and tamp/world/event when something changed;
every ~1/30 s of frame time, the poses also go to viewers as foxglove
FrameTransforms. Inputs may arrive on several bus threads, hence the lock.
"""

from __future__ import annotations

import threading
from typing import Any

from services.bus import viz
from services.bus.follow import Follower
from services.kernel import messages as m
from services.kernel.scene import Scene
from services.mocap.frame_filter import DropCounts, FrameFilter
from services.mocap.frames import ROBOT_BODY, ContentsObservation, Frame
from services.mocap.world_state import Thresholds, Update, WorldStateEstimator, stretch_gripper

VIZ_PERIOD_NS = 1_000_000_000 // 30
VIZ_MAX_STAMP_NS = 253_402_300_799 * 10**9
"""The last instant a protobuf Timestamp holds (9999-12-31T23:59:59Z)."""


class CountingDrops(DropCounts):
    """Drop counts that are also added to the bus's counters, so tamp/drops/mocap reports them."""

    def __init__(self, bus: Any) -> None:
        super().__init__()
        self._bus_drops = getattr(bus, "drops", None)

    def count(self, reason: str, n: int = 1) -> None:
        super().count(reason, n)
        if self._bus_drops is not None:
            for _ in range(n):
                self._bus_drops.count(f"mocap/{reason}")


class MocapPipeline:
    """The service's core loop body; ``bus`` is a Bus or FakeBus."""

    def __init__(self, bus: Any, scene: Scene | None = None, thresholds: Thresholds | None = None,
                 viz_period_ns: int = VIZ_PERIOD_NS, gripper: Any = stretch_gripper) -> None:
        self.bus = bus
        self.thresholds = thresholds or Thresholds()
        self.viz_period_ns = viz_period_ns
        self.drops = CountingDrops(bus)
        self.filter = FrameFilter(None, self.drops)
        self.estimator: WorldStateEstimator | None = None
        self.frames_published = 0
        self._gripper = gripper
        self._last_viz_ns: int | None = None
        self._lock = threading.Lock()
        if scene is not None:
            self.set_scene(scene)

    def set_scene(self, scene: Scene) -> None:
        """Start estimating a (new) scene: only its objects and the robot pass the filter.

        The scene it already estimates changes nothing. Every planner announces its scene on tamp/scene,
        a restarted one too, in the middle of an episode; a new estimator would start from the scene file
        (the objects where the file puts them, its contents) with no word yet from the bridge. Its first
        state, made on the next frame, said the robot held nothing. A planner restarted in step 3 of demo 1
        planned from that state, planned to reach for the ladle it held, and ended infeasible (CI,
        2026-12-17). A different scene does start a new estimator, which keeps what the bridge last said
        about the robot (services.mocap.world_state.WorldStateEstimator.carry_robot).
        """
        with self._lock:
            previous = self.estimator
            if previous is not None and previous.scene == scene:
                return
            self.filter.set_known_bodies([o.name for o in scene.objects] + [ROBOT_BODY])
            self.estimator = WorldStateEstimator(scene, self.thresholds, gripper=self._gripper)
            if previous is not None:  # revisions never go back, so "newer" stays meaningful to the planner
                self.estimator.revision = previous.revision
                self.estimator.carry_robot(previous)

    def on_frame(self, frame: Frame) -> None:
        """A frame from the source."""
        with self._lock:
            self._frame(frame)

    def on_sim_output(self, frames: list[Frame], contents: ContentsObservation | None,
                      follower: Follower | None = None, through_ns: int | None = None) -> None:
        """What SimMocap.push made of one truth sample: its frames in order, then its contents, then (with a
        follower) the sample's stamp as mocap's progress (services.bus.follow), after what it made.

        All it publishes (the ~5 frames of a 50 Hz truth sample, their world states, events and viewer
        poses) goes out as one burst (services.bus.session.Bus.batch), which costs this process, the
        router and the recorder one wake-up instead of one per message. Every frame is published, but the
        world is judged once per sample, after its contents (or at its last frame): the frames between two
        truth samples are interpolated from them and show nothing the sample does not, and judging each
        (240 Hz, plus the contents) was most of mocap's own CPU. The lock is held until the
        burst is sent: a robot state handled meanwhile on another thread publishes world states too,
        and its sequence numbers come after the burst's, so it must not go out before them.
        """
        with self._lock, self.bus.batch():
            last: Frame | None = None
            for frame in frames:
                last = self._frame(frame, evaluate=False) or last
            if contents is not None:
                self._contents(contents)
            elif last is not None and self.estimator is not None:
                self._publish(self.estimator.evaluate(last.stamp_ns))
            if follower is not None and through_ns is not None:
                follower.handled(through_ns)

    def on_contents(self, obs: ContentsObservation) -> None:
        """A contents observation from the source (sim)."""
        with self._lock:
            self._contents(obs)

    def _contents(self, obs: ContentsObservation) -> None:
        if self.estimator is not None:
            self._publish(self.estimator.on_contents(obs))

    def _frame(self, frame: Frame, *, evaluate: bool = True) -> Frame | None:
        """Filter and publish a frame and give it to the estimator (which judges the world if ``evaluate``);
        the frame that passed the filter, or None."""
        good = self.filter.accept(frame)
        if good is None:
            return None
        self.bus.publish(m.MOCAP_FRAME, good.to_message(), stamp_ns=good.stamp_ns)
        self.frames_published += 1
        self._publish_viz(good)
        if self.estimator is not None:
            if evaluate:
                self._publish(self.estimator.on_frame(good))
            else:
                self.estimator.absorb(good)
        return good

    def on_robot_state(self, msg: m.RobotState) -> None:
        """The robot bridge's state (held object, arm)."""
        with self._lock:
            if self.estimator is not None:
                self._publish(self.estimator.on_robot_state(msg))

    def _publish(self, update: Update) -> None:
        for event in update.events:
            self.bus.publish(m.WORLD_EVENT, event, stamp_ns=update.stamp_ns)
        if update.state is not None:
            self.bus.publish(m.WORLD_STATE, update.state, stamp_ns=update.stamp_ns)

    def _publish_viz(self, frame: Frame) -> None:
        if not 0 <= frame.stamp_ns <= VIZ_MAX_STAMP_NS:
            return  # a nonsense stamp (a bad truth sample) cannot be a protobuf Timestamp: no viewer poses
        if self._last_viz_ns is not None and frame.stamp_ns - self._last_viz_ns < self.viz_period_ns:
            return
        self._last_viz_ns = frame.stamp_ns
        poses = [(b.name, b.pose) for b in frame.bodies if b.tracked]
        publish_raw = getattr(self.bus, "publish_raw", None)
        if poses and publish_raw is not None:
            publish_raw(m.VIZ_TRANSFORMS_KEY, viz.encode_transforms(frame.stamp_ns, poses),
                        stamp_ns=frame.stamp_ns)

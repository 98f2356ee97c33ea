"""The executive's inputs: a thread-safe mailbox that bus callbacks fill and the executive reads.

Bus callbacks run on Zenoh's threads; the executive runs in its own. Everything it
listens to lands here: world state and events (mocap), robot feedback and state
(bridge), motion replies (motion) and the services' liveliness. A step in progress
waits on the feedback queue, and any world change puts a wake-up (``None``) in that
queue too, so the step looks at the new world at once rather than on a poll.
"""

from __future__ import annotations

import queue
import threading
from collections import OrderedDict
from collections.abc import Callable

from services.kernel import messages as m

WATCHED_SERVICES = ("bridge", "motion")
"""Services a step in progress needs: without the bridge the command is lost, without motion the
executive cannot re-check a changed world, so the robot must not go on blind."""
WAKE_BACKLOG = 4
"""World-change wake-ups queued for a waiting step at most (it re-reads the latest world anyway)."""
TERMINAL_FEEDBACK = ("succeeded", "failed", "refused", "stopped")
UNCLAIMED_REPLIES_KEPT = 64
"""Motion replies kept that no wait has taken yet, newest first. The one being waited for is among the
newest (its request has just been sent); the others are copies answering a request sent again, or
replies that came after their wait gave up, and were kept for the life of the planner."""


class Mailbox:
    """Everything the executive listens to, safe to fill from any thread."""

    def __init__(self) -> None:
        self.world: m.WorldState | None = None
        self._world_cond = threading.Condition()
        self.events: queue.Queue[m.WorldEvent] = queue.Queue()
        self.feedback: queue.Queue[m.RobotFeedback | None] = queue.Queue()
        """Robot feedback, and None when the world changed: a step in progress looks at it at once."""
        self._replies: OrderedDict[str, m.MotionReply] = OrderedDict()
        self._replies_cond = threading.Condition()
        self._alive_cond = threading.Condition()
        self.alive: dict[str, bool] = {}
        """Liveliness of every service by name, from its health token (a step watches WATCHED_SERVICES)."""
        self._losses: dict[str, int] = {}
        self._repeated: tuple[str, str] | None = None
        self.robot_state: m.RobotState | None = None
        """The bridge's latest state (what it runs, its latest feedback)."""
        self.collisions = 0
        """Collisions the simulator reported (tamp/sim/collision); the episode status carries the count."""
        self.mocap_through_ns: int | None = None
        """The sim time up to which mocap has published what it made of the simulator's truth (its reports on
        tamp/sim/follow): every world state from up to then has been heard before the report. None: mocap
        does not follow a simulator (the real OptiTrack, a log)."""
        self.closed = False
        """The planner is stopping: every wait returns at once, so the executive ends and can be joined."""

    def close(self) -> None:
        """Wake every wait for good (the planner is stopping; see services.planner.service)."""
        self.closed = True
        for cond in (self._alive_cond, self._world_cond, self._replies_cond):
            with cond:
                cond.notify_all()
        self.feedback.put(None)

    # -- liveliness ---------------------------------------------------------------------

    def on_liveliness(self, service: str, alive: bool) -> None:
        with self._alive_cond:
            if self.alive.get(service) and not alive:
                self._losses[service] = self._losses.get(service, 0) + 1
            self.alive[service] = alive
            if service == "mocap" and not alive:
                # its progress no longer says anything: a step must not hold the simulator at where a dead
                # mocap got to (the simulator, waiting, would make nothing for a restarted one to catch up on)
                self.mocap_through_ns = None
            self._alive_cond.notify_all()
        self._wake()

    def wait_alive(self, service: str, timeout_s: float) -> bool:
        with self._alive_cond:
            return self._alive_cond.wait_for(lambda: self.closed or self.alive.get(service, False),
                                             timeout_s) and self.alive.get(service, False)

    def loss_counts(self) -> dict[str, int]:
        """How often each watched service went away: a command in flight is lost with the bridge."""
        with self._alive_cond:
            return {s: self._losses.get(s, 0) for s in WATCHED_SERVICES}

    # -- the world ------------------------------------------------------------------------

    def on_world_state(self, msg: m.WorldState) -> None:
        with self._world_cond:
            # by time, not revision: a restarted mocap counts its revisions from 1 again
            if self.world is None or msg.header.stamp_ns >= self.world.header.stamp_ns:
                self.world = msg
            self._world_cond.notify_all()
        self._wake()

    def on_follow(self, msg: m.SimFollow) -> None:
        """A follower's progress (tamp/sim/follow): mocap's says how far its world states have got."""
        if msg.follower == "mocap":
            self.mocap_through_ns = msg.through_ns
            if self.feedback.empty():  # a wake-up pending reads the new progress anyway
                self.feedback.put(None)

    def on_world_event(self, msg: m.WorldEvent) -> None:
        self.events.put(msg)
        self._wake()

    def wait_world(self, timeout_s: float,
                   predicate: Callable[[m.WorldState], bool] = lambda w: True) -> m.WorldState | None:
        """The latest world state once ``predicate`` holds for it (None on timeout, or once closed)."""

        def ready() -> bool:
            return self.world is not None and predicate(self.world)

        with self._world_cond:
            ok = self._world_cond.wait_for(lambda: self.closed or ready(), timeout_s) and ready()
            return self.world if ok else None

    def next_event(self) -> m.WorldEvent | None:
        """The oldest queued world event, or None."""
        try:
            return self.events.get_nowait()
        except queue.Empty:
            return None

    def drain_events(self) -> None:
        while self.next_event() is not None:
            pass

    def _wake(self) -> None:
        """Tell a waiting step the world changed (a few pending wake-ups are as good as many)."""
        if self.feedback.qsize() < WAKE_BACKLOG:
            self.feedback.put(None)

    # -- the robot and motion ---------------------------------------------------------

    def on_collision(self, msg: m.Collision) -> None:
        self.collisions += 1

    def on_feedback(self, msg: m.RobotFeedback) -> None:
        self.feedback.put(msg)

    def on_robot_state(self, msg: m.RobotState) -> None:
        """The bridge repeats its latest feedback in every state: recovers one lost in a network outage."""
        last = msg.last_feedback
        self.robot_state = msg
        if last is not None and last.status in TERMINAL_FEEDBACK:
            key = (last.command_id, last.status)
            if key != self._repeated:
                self._repeated = key
                self.feedback.put(last)

    def next_feedback(self, timeout_s: float) -> m.RobotFeedback | None:
        """The next feedback, or None when the world changed or ``timeout_s`` passed quietly (at once if closed)."""
        try:
            return self.feedback.get(timeout=0.0 if self.closed else timeout_s)
        except queue.Empty:
            return None

    def on_motion_reply(self, msg: m.MotionReply) -> None:
        with self._replies_cond:
            self._replies[msg.request_id] = msg
            self._replies.move_to_end(msg.request_id)
            while len(self._replies) > UNCLAIMED_REPLIES_KEPT:
                self._replies.popitem(last=False)
            self._replies_cond.notify_all()

    def wait_reply(self, request_id: str, timeout_s: float) -> m.MotionReply | None:
        with self._replies_cond:
            self._replies_cond.wait_for(lambda: self.closed or request_id in self._replies, timeout_s)
            return self._replies.pop(request_id, None)

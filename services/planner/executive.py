"""The executive (paper III-B-3/4): plan from the observed world, check, execute, watch, replan.

It runs as one sequential loop in its own thread of the planner service. Its
inputs arrive from bus callbacks (world state and events from mocap, feedback
from the bridge, replies from motion); its outputs go out on the bus through a
``Port`` (plans, motion requests, robot commands, episode status). Everything
it decides depends on those messages, never on wall-clock time, and every id
and seed it makes is derived from the plan number and step index, so two runs
of the same scene ask the same questions and give the same answers.

It replans from the current state, not the initial one, when a step fails,
when the motion planner cannot execute a step from where the robot now is,
when a step's effect is not observed, and when mocap reports a change that
touches the rest of the plan (an object moved, was removed or lost, or a fact
such as has_liquid(pot) disappeared). A trajectory in progress whose target
moved is stopped first.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
from dataclasses import dataclass, field
from typing import Protocol

import msgspec

from services.bus import messages as m
from services.planner.feasibility import plan_feasible
from services.planner.plan_message import plan_message
from services.planner.planner import Planner
from services.planner.steps import command_for, expected_after, step_objects
from services.planner.symbolic_state import SymbolicState, goal_holds, goal_literals, state_from_world
from services.scene.load import scene_to_dict
from services.scene.model import Scene

log = logging.getLogger(__name__)

REQUIRED_SERVICES = frozenset({"motion", "bridge", "mocap"})
MAX_REPLANS = 8
RELEVANT_EVENTS = ("moved", "removed", "lost", "fact_removed")
WATCHED_SERVICES = ("bridge", "motion")
"""Services a step in progress needs: without the bridge the command is lost, without motion the
executive cannot re-check a changed world, so the robot must not go on blind."""
WAKE_BACKLOG = 4
"""World-change wake-ups queued for a waiting step at most (it re-reads the latest world anyway)."""
MOVED_REPLAN_M = 0.05
"""An object the rest of the plan uses that is this far from where it was planned with: replan."""


class Port(Protocol):
    """Where the executive's messages go (the bus in the service, a recorder in tests)."""

    def publish(self, topic: m.Topic, msg: m.Message) -> m.Message: ...


@dataclass
class Timeouts:
    """Wall-clock bounds (s) on waiting for other processes; they only decide when to give up."""

    services_s: float = 60.0
    world_s: float = 30.0
    motion_s: float = 60.0
    motion_resend_s: float = 5.0
    step_s: float = 600.0
    effect_s: float = 5.0
    catch_up_s: float = 60.0
    """How long mocap may lag behind the bridge (at --speed 0 a drive is a burst of 240 Hz frames)."""


class EpisodeEnd(Exception):
    """The episode is over: state (succeeded, failed, infeasible) and reason."""

    def __init__(self, state: str, reason: str) -> None:
        super().__init__(reason)
        self.state = state
        self.reason = reason


class Replan(Exception):
    """The current plan no longer holds; cause says why."""


@dataclass
class Inputs:
    """Thread-safe mailbox of everything the executive listens to."""

    world: m.WorldState | None = None
    world_cond: threading.Condition = field(default_factory=threading.Condition)
    events: queue.Queue[m.WorldEvent] = field(default_factory=queue.Queue)
    feedback: queue.Queue[m.RobotFeedback | None] = field(default_factory=queue.Queue)
    """Robot feedback, and None when the world changed: a step in progress looks at it at once."""
    replies: dict[str, m.MotionReply] = field(default_factory=dict)
    replies_cond: threading.Condition = field(default_factory=threading.Condition)
    alive_cond: threading.Condition = field(default_factory=threading.Condition)
    alive: dict[str, bool] = field(default_factory=dict)
    """Liveliness of every service by name, from its health token (a step watches WATCHED_SERVICES)."""
    losses: dict[str, int] = field(default_factory=dict)
    """How often each went away: a command in flight is lost with the bridge, the eyes with motion."""
    _repeated: tuple[str, str] | None = None

    def on_liveliness(self, service: str, alive: bool) -> None:
        with self.alive_cond:
            if self.alive.get(service) and not alive:
                self.losses[service] = self.losses.get(service, 0) + 1
            self.alive[service] = alive
            self.alive_cond.notify_all()
        self._wake()

    def wait_alive(self, service: str, timeout_s: float) -> bool:
        with self.alive_cond:
            return self.alive_cond.wait_for(lambda: self.alive.get(service, False), timeout_s)

    def loss_counts(self) -> dict[str, int]:
        with self.alive_cond:
            return {s: self.losses.get(s, 0) for s in WATCHED_SERVICES}

    def on_world_state(self, msg: m.WorldState) -> None:
        with self.world_cond:
            # by time, not revision: a restarted mocap counts its revisions from 1 again
            if self.world is None or msg.header.stamp_ns >= self.world.header.stamp_ns:
                self.world = msg
            self.world_cond.notify_all()
        self._wake()

    def on_world_event(self, msg: m.WorldEvent) -> None:
        self.events.put(msg)
        self._wake()

    def _wake(self) -> None:
        """Tell a waiting step the world changed (a few pending wake-ups are as good as many)."""
        if self.feedback.qsize() < WAKE_BACKLOG:
            self.feedback.put(None)

    def on_feedback(self, msg: m.RobotFeedback) -> None:
        self.feedback.put(msg)

    def on_robot_state(self, msg: m.RobotState) -> None:
        """The bridge repeats its latest feedback in every state: recovers one lost in a network outage."""
        last = msg.last_feedback
        if last is not None and last.status in ("succeeded", "failed", "refused", "stopped"):
            key = (last.command_id, last.status)
            if key != self._repeated:
                self._repeated = key
                self.feedback.put(last)

    def on_motion_reply(self, msg: m.MotionReply) -> None:
        with self.replies_cond:
            self.replies[msg.request_id] = msg
            self.replies_cond.notify_all()

    def wait_world(self, timeout_s: float, predicate=lambda w: True) -> m.WorldState | None:
        """The latest world state once ``predicate`` holds for it (None on timeout)."""
        with self.world_cond:
            ok = self.world_cond.wait_for(lambda: self.world is not None and predicate(self.world), timeout_s)
            return self.world if ok else None

    def wait_reply(self, request_id: str, timeout_s: float) -> m.MotionReply | None:
        with self.replies_cond:
            ok = self.replies_cond.wait_for(lambda: request_id in self.replies, timeout_s)
            return self.replies.pop(request_id) if ok else None


def live_scene(scene: Scene, world: m.WorldState) -> Scene:
    """The scene without the objects the world no longer has (removed ones are absent from it)."""
    present = {o.name for o in world.objects}
    return msgspec.structs.replace(scene, objects=[o for o in scene.objects if o.name in present])


def motion_world(scene_dict: dict, world: m.WorldState) -> m.MotionWorld:
    """The motion planner's snapshot of the observed world."""
    return m.MotionWorld(scene=scene_dict, robot=world.robot, arm=world.arm, objects=list(world.objects),
                         held=world.held, held_loc=world.held_loc)


def _handles(step: str, obj: str) -> bool:
    """Whether ``step`` picks up or releases ``obj`` (which then moves, as it should)."""
    name, *args = step.split()
    return name in ("grip", "ungrip") and bool(args) and args[0] == obj


class Executive:
    """Runs one episode of a scene's task to its end."""

    def __init__(self, port: Port, scene: Scene, *, mode: str = "paper", seed: int = 0,
                 planner: Planner | None = None, timeouts: Timeouts | None = None,
                 stop: threading.Event | None = None) -> None:
        self.port = port
        self.scene = scene
        self.mode = mode
        self.seed = seed
        self.planner = planner or Planner()
        self.t = timeouts or Timeouts()
        self.inputs = Inputs()
        self.stop = stop or threading.Event()
        self.episode_id = f"{scene.name}-seed{seed}"
        self.plan_id = -1
        self.plan: list[str] = []
        self._checks = 0
        self._previous: SymbolicState | None = None
        self._planned_at: dict[str, tuple[float, float, float]] = {}

    # -- outputs -------------------------------------------------------------

    def status(self, state: str, *, step_index: int = -1, reason: str = "", goal: bool = False) -> None:
        step = self.plan[step_index] if 0 <= step_index < len(self.plan) else ""
        self.port.publish(m.EPISODE_STATUS, m.EpisodeStatus(
            episode_id=self.episode_id, state=state, step_index=step_index, step=step, plan=list(self.plan),
            reason=reason, goal_holds=goal))

    def _motion(self, request_id: str, step: str, mode: str, seed: int, world: m.MotionWorld) -> m.MotionReply:
        """Ask motion and wait; the request is sent again now and then, so a restarted motion answers it.

        Motion is pure, so a repeated request (same id) gets the same reply; the first one counts.
        """
        request = m.MotionRequest(request_id=request_id, step=step, mode=mode, seed=seed, world=world)
        reply = None
        waited = 0.0
        while reply is None and waited < self.t.motion_s and not self.stop.is_set():
            self.port.publish(m.MOTION_REQUEST, request)
            reply = self.inputs.wait_reply(request_id, self.t.motion_resend_s)
            waited += self.t.motion_resend_s
        if reply is None:
            raise EpisodeEnd("failed", f"no motion reply to {request_id} ({step!r}) within {self.t.motion_s:.0f} s")
        return reply

    def check_step(self, step: str, world: m.MotionWorld, seed: int) -> m.MotionReply:
        """The feasibility loop's motion check, over the bus (simulation mode)."""
        self._checks += 1
        return self._motion(f"{self.episode_id}/p{self.plan_id}/check{self._checks}", step, "simulate",
                            seed, world)

    # -- the episode -----------------------------------------------------------

    def run(self) -> EpisodeEnd:
        """Plan and execute until the goal holds or it cannot; the robot is left stopped."""
        try:
            world = self.inputs.wait_world(self.t.world_s)
            if world is None:
                raise EpisodeEnd("failed", f"no world state from mocap within {self.t.world_s:.0f} s")
            self.port.publish(m.SCENE, m.SceneMsg(episode_id=self.episode_id, scene=scene_to_dict(self.scene)))
            self.port.publish(m.TASK, m.TaskMsg(episode_id=self.episode_id, goal=list(self.scene.task.goal),
                                                constraints=msgspec.to_builtins(self.scene.task.constraints)))
            cause = "initial"
            for _ in range(MAX_REPLANS + 1):
                try:
                    self._plan_and_execute(cause)
                except Replan as why:
                    cause = str(why)
                    continue
                raise AssertionError("unreachable: _plan_and_execute ends by Replan or EpisodeEnd")
            raise EpisodeEnd("failed", f"gave up after {MAX_REPLANS} replans (last cause: {cause})")
        except EpisodeEnd as ended:
            end = ended
        except Exception as exc:  # noqa: BLE001 - e.g. a world state naming unknown objects makes invalid PDDL
            # the episode must still end with a status: a dead thread would leave `tamp up` waiting forever
            log.exception("episode %s: planner error", self.episode_id)
            first_line = (str(exc).splitlines() or [""])[0]
            end = EpisodeEnd("failed", f"planner error: {type(exc).__name__}: {first_line}")
        if end.state != "succeeded":
            self._stop_robot()
        self.status(end.state, reason=end.reason, goal=end.state == "succeeded")
        return end

    def _symbolic(self, world: m.WorldState) -> SymbolicState:
        state = state_from_world(self.scene, world.facts, world.held, world.held_loc, self._previous)
        self._previous = state
        return state

    def _plan_and_execute(self, cause: str) -> None:
        world = self.inputs.wait_world(self.t.world_s)
        assert world is not None
        self._drain_events()
        state = self._symbolic(world)
        if goal_holds(self.scene, state):
            raise EpisodeEnd("succeeded", "goal holds")
        scene = live_scene(self.scene, world)
        missing = sorted(set(self._goal_objects()) - {o.name for o in scene.objects})
        if missing:
            raise EpisodeEnd("infeasible", f"goal object(s) no longer in the world: {', '.join(missing)}")
        self.plan_id += 1
        self.plan = []
        self._planned_at = {o.name: o.pose.position for o in world.objects}
        self.status("planning", reason=cause)
        scene_dict = scene_to_dict(scene)
        seed = self.seed + 1000 * self.plan_id
        result = plan_feasible(scene, self.check_step, mode=self.mode, state=state, seed=seed,
                               planner=self.planner, start=motion_world(scene_dict, world))
        plan = plan_message(result, episode_id=self.episode_id, plan_id=self.plan_id, state=state,
                            cause=cause, world_revision=world.revision)
        plan.mode, plan.seed = self.mode, seed
        self.port.publish(m.PLAN, plan)
        if result.status != "solved":
            raise EpisodeEnd("infeasible", result.reason or "no plan")
        self.plan = list(result.plan)
        for index, step in enumerate(self.plan):
            self._execute(index, step, scene_dict)
        final = self.inputs.wait_world(self.t.effect_s, lambda w: goal_holds(self.scene, self._symbolic(w)))
        if final is None:
            raise Replan("plan finished but the goal is not observed")
        raise EpisodeEnd("succeeded", "goal holds")

    def _execute(self, index: int, step: str, scene_dict: dict) -> None:
        self._check_events(index)
        self.status("executing", step_index=index)
        world = self.inputs.world
        assert world is not None
        reply = self._motion(f"{self.episode_id}/p{self.plan_id}/exec{index}", step, "execute",
                             self.seed + 1000 * self.plan_id + 500 + index, motion_world(scene_dict, world))
        if not reply.feasible:
            raise Replan(f"motion infeasible for {step!r} from the current state: {reply.stage} {reply.reason}")
        command_id = f"{self.episode_id}/p{self.plan_id}/s{index}"
        losses = self.inputs.loss_counts()
        self.port.publish(m.ROBOT_COMMAND, command_for(step, reply.trajectory, command_id))
        done_ns = self._await_feedback(command_id, index, step, losses)
        # The world as mocap saw it once the step had ended; the effect must show in it.
        observed = self.inputs.wait_world(self.t.catch_up_s, lambda w: w.header.stamp_ns >= done_ns)
        if observed is None:
            raise EpisodeEnd("failed",
                             f"mocap showed no world state after {step!r} within {self.t.catch_up_s:.0f} s")
        why = expected_after(step, observed)
        if why:
            observed = self.inputs.wait_world(self.t.effect_s, lambda w: not expected_after(step, w))
            if observed is None:
                raise Replan(f"effect of {step!r} not observed: {why}")

    def _await_feedback(self, command_id: str, index: int, step: str, losses: dict[str, int]) -> int:
        """Wait for the command's outcome; returns the time base stamp of its success.

        losses: the services' loss counts when the command was sent. If the bridge went
        away meanwhile (killed, or the network between us broke) the command may be lost
        with it; if motion went away, a change of the world could not be re-checked. Either
        way the robot is stopped, and once the service is back the rest is replanned from
        wherever the world now is.
        """
        waited = 0.0
        while waited < self.t.step_s:
            if self.stop.is_set():
                raise EpisodeEnd("failed", "planner stopped")
            now_losses = self.inputs.loss_counts()
            for service in WATCHED_SERVICES:
                if now_losses[service] != losses[service]:
                    self._service_lost(service, step)
            try:
                fb = self.inputs.feedback.get(timeout=0.05)
            except queue.Empty:
                waited += 0.05
                fb = None
            if fb is None:  # the world changed (or a quiet 50 ms passed): does the rest still hold?
                try:
                    self._check_events(index, during=True)
                except Replan as why:
                    self._stop_robot()
                    raise Replan(f"{why} (during {step!r})") from None
                continue
            if fb.command_id != command_id:
                continue
            if fb.status == "succeeded":
                return fb.header.stamp_ns
            if fb.status in ("refused", "failed", "stopped"):
                raise Replan(f"step {step!r} {fb.status}: {fb.reason}")
        raise EpisodeEnd("failed", f"no result for {step!r} within {self.t.step_s:.0f} s")

    def _service_lost(self, service: str, step: str) -> None:
        """``service`` vanished during ``step``: stop the robot, wait for the service, replan."""
        if service != "bridge":
            self._stop_robot()  # the bridge is there to hear it; a lost bridge stopped the robot with it
        if not self.inputs.wait_alive(service, self.t.services_s):
            raise EpisodeEnd("failed", f"{service} went away during {step!r} and was not back within "
                             f"{self.t.services_s:.0f} s")
        self._stop_robot()
        raise Replan(f"{service} lost during {step!r}; it is back")

    # -- watching the world -----------------------------------------------------

    def _goal_objects(self) -> list[str]:
        return [a for lit in goal_literals(self.scene) for a in lit.args]

    def _relevant_event(self, index: int) -> m.WorldEvent | None:
        """The first queued event that touches steps index.. of the plan (others are discarded)."""
        touched = set().union(*(step_objects(s) for s in self.plan[index:])) if self.plan else set()
        world = self.inputs.world
        held = world.held if world is not None else None
        while True:
            try:
                event = self.inputs.events.get_nowait()
            except queue.Empty:
                return None
            if event.kind not in RELEVANT_EVENTS or event.object == held:
                continue
            if event.kind == "moved" and index < len(self.plan) and _handles(self.plan[index], event.object):
                continue  # the object this grip/ungrip is handling moves because of it
            if event.kind == "fact_removed" and not event.detail.startswith("has_"):
                continue  # where the gripper is, what is inside what: consequences of our own steps
            if event.object in touched:
                return event

    def _check_events(self, index: int, *, during: bool = False) -> None:
        """Before a step: replan if mocap reported, or the world state shows, a change the rest relies on.

        Both are checked because events and states travel on different keys and may arrive
        in either order; the world state alone decides for objects that moved or vanished.
        """
        event = self._relevant_event(index)
        if event is not None:
            raise Replan(f"world changed: {event.kind} {event.object} {event.detail}".strip())
        world = self.inputs.world
        if world is None:
            return
        now = {o.name: o.pose.position for o in world.objects}
        # objects this plan has picked up by now move because of it
        done = self.plan[: index + 1] if during else self.plan[:index]
        # (a plan made with the tool in hand has no grip of it, but its ungrip drops it all the same)
        handled = {s.split()[1] for s in done if s.split()[0] in ("grip", "ungrip")} | {world.held}
        for name in sorted(set().union(*(step_objects(s) for s in self.plan[index:]))):
            if name in handled or name not in self._planned_at:
                continue
            if name not in now:
                raise Replan(f"world changed: removed {name} no longer present")
            moved = math.dist(now[name], self._planned_at[name])
            if moved > MOVED_REPLAN_M:
                raise Replan(f"world changed: moved {name} {moved:.3f} m")

    def _drain_events(self) -> None:
        while not self.inputs.events.empty():
            self.inputs.events.get_nowait()

    def _stop_robot(self) -> None:
        self.port.publish(m.ROBOT_COMMAND, m.RobotCommand(command_id=f"{self.episode_id}/stop{self.plan_id}",
                                                          kind="stop"))

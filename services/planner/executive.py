"""The executive (paper III-B-3/4): plan from the observed world, check, execute, watch, replan.

It runs as one sequential loop in its own thread of the planner service. Its
inputs arrive in a :class:`~services.planner.mailbox.Mailbox` that bus callbacks
fill (world state and events from mocap, feedback from the bridge, replies from
motion); its outputs go out on the bus through a ``Port`` (plans, motion requests,
robot commands, episode status). Everything it decides depends on those messages,
never on wall-clock time, and every id and seed it makes is derived from the plan
number and step index (:mod:`services.kernel.ids`), so two runs of the same scene ask
the same questions and give the same answers.

It replans from the current state, not the initial one, when a step fails,
when the motion planner cannot execute a step from where the robot now is,
when a step's effect is not observed, and when mocap reports a change that
touches the rest of the plan (an object moved, was removed or lost, or a fact
such as has_liquid(pot) disappeared). A trajectory in progress whose target
moved is stopped first.

How a step or a plan ends is a result, not an exception: :class:`Replan` (with its
cause) or :class:`EpisodeEnd` (with the final state), returned up the loop.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from services.bus.follow import Follower
from services.kernel import messages as m
from services.kernel.errors import TampError
from services.kernel.ids import PlanIds, plan_of
from services.kernel.scene import Scene
from services.kernel.step import Step
from services.planner.deadline_watch import DeadlineWatch
from services.planner.feasibility import plan_feasible
from services.planner.mailbox import WATCHED_SERVICES, Mailbox
from services.planner.plan_message import plan_message
from services.planner.step_commands import command_for, expected_after
from services.planner.swept_area import Sweep
from services.planner.symbolic_planner import Planner
from services.planner.symbolic_state import SymbolicState, goal_holds, goal_literals, state_from_world
from services.planner.world_view import PlanWatch, live_scene, motion_world

log = logging.getLogger(__name__)

REQUIRED_SERVICES = frozenset({"motion", "bridge", "mocap"})
MAX_REPLANS = 8
TERMINAL_FEEDBACK = frozenset({"succeeded", "failed", "stopped"})
FEEDBACK_POLL_S = 0.05
"""A step re-checks the world at least this often while its command runs (world changes wake it at once)."""


class Port(Protocol):
    """Where the executive's messages go (the bus in the service, a recorder in tests)."""

    def publish(self, topic: m.Topic, msg: m.Message, *, key: str | None = None) -> m.Message: ...


FACT_EVENTS = frozenset({"fact_added", "fact_removed"})
"""World events whose replan waits for the world state that shows them (see Executive._world_to_plan_from)."""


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


@dataclass(frozen=True)
class EpisodeEnd:
    """The episode is over: state (succeeded, failed, infeasible) and reason."""

    state: str
    reason: str


STOPPED = EpisodeEnd("failed", "planner stopped")
"""How an episode ends when the planner is told to stop (SIGINT/SIGTERM) in the middle of it."""


@dataclass(frozen=True)
class Replan:
    """The current plan no longer holds; cause says why."""

    cause: str


Ending = EpisodeEnd | Replan
"""How a step, a wait or a plan ended other than by going on."""


def made_after(at_ns: int) -> Callable[[m.WorldState], bool]:
    """Whether a world state is made of frames and a bridge state both stamped at or after ``at_ns``: one
    that shows what the robot did up to then (a step's end, a stop), not a state heard before it.

    Its own stamp is not enough: a state judged on the contents of the truth sample a step ended in shows
    the 240 Hz frames before that sample, interpolated towards it. Two runs of demo 1 whose steps ended at
    another phase of the frame grid planned the next step from a held ladle 0.1 mm apart, and sent
    different commands."""
    return lambda w: (w.header.stamp_ns >= at_ns and w.robot_stamp_ns >= at_ns
                      and (w.frame_stamp_ns or w.header.stamp_ns) >= at_ns)


def world_stamp(world: m.WorldState | None, default_ns: int) -> int:
    """The time base of the latest world state (default_ns before there is one)."""
    return world.header.stamp_ns if world is not None else default_ns


class MotionUnavailable(TampError):
    """Motion did not answer a feasibility check: not a verdict on the step, so the loop must not go on."""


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
        self.inputs = Mailbox()
        self.follow = Follower(port, getattr(port, "service", "planner"))
        """While a command runs, the simulator at --speed 0 waits for this executive to have looked at the
        world (services.bus.follow): a change during a step is judged within the lockstep lead of sim time."""
        self.stop = stop or threading.Event()
        self.episode_id = f"{scene.name}-seed{seed}"
        self.plan_id = -1
        self.watch = PlanWatch()
        self._checks = 0
        self._previous: SymbolicState | None = None
        self._objects = {obj.name: obj for obj in scene.objects}
        self.deadlines = DeadlineWatch(scene)
        self._ran_ns: tuple[int, int, bool] | None = None
        """The running command's first and latest feedback (time base) and whether that ended it; None:
        no feedback yet, or refused (it never ran)."""
        self._durations: list[float] = []  # the current plan's motion durations (s), for deadline forecasts
        self._change_revision = 0
        """The world revision of the last event that made the executive replan (see _world_to_plan_from)."""

    @property
    def plan(self) -> list[Step]:
        return self.watch.plan

    @property
    def ids(self) -> PlanIds:
        return PlanIds(self.episode_id, self.plan_id)

    # -- outputs -------------------------------------------------------------

    def status(self, state: str, *, step_index: int = -1, reason: str = "", goal: bool = False) -> None:
        step = self.plan[step_index] if 0 <= step_index < len(self.plan) else None
        self.port.publish(m.EPISODE_STATUS, m.EpisodeStatus(
            episode_id=self.episode_id, state=state, step_index=step_index, step=step, plan=list(self.plan),
            reason=reason, goal_holds=goal, collisions=self.inputs.collisions,
            deadlines=self.deadlines.statuses()))

    def _motion(self, request_id: str, step: Step, mode: str, seed: int,
                world: m.MotionWorld) -> m.MotionReply | EpisodeEnd:
        """Ask motion and wait; the request is sent again now and then, so a restarted motion answers it.

        Motion is pure, so a repeated request (same id) gets the same reply; the first one counts.
        """
        request = m.MotionRequest(request_id=request_id, step=step, mode=mode, seed=seed, world=world)
        waited = 0.0
        while waited < self.t.motion_s and not self.stop.is_set():
            self.port.publish(m.MOTION_REQUEST, request)
            reply = self.inputs.wait_reply(request_id, self.t.motion_resend_s)
            if reply is not None:
                return reply
            waited += self.t.motion_resend_s
        if self.stop.is_set():
            return STOPPED
        return EpisodeEnd("failed", f"no motion reply to {request_id} ('{step}') within {self.t.motion_s:.0f} s")

    def check_step(self, step: Step, world: m.MotionWorld, seed: int) -> m.MotionReply:
        """The feasibility loop's motion check, over the bus (simulation mode).

        No answer is no verdict: MotionUnavailable unwinds the loop, and the episode fails with why.
        """
        self._checks += 1
        reply = self._motion(self.ids.check(self._checks), step, "simulate", seed, world)
        if isinstance(reply, EpisodeEnd):
            raise MotionUnavailable(reply.reason)
        return reply

    def _stop_robot(self) -> str:
        """Send a stop; its command id."""
        command_id = self.ids.stop()
        self.port.publish(m.ROBOT_COMMAND, m.RobotCommand(command_id=command_id, kind="stop"))
        return command_id

    def _stop_and_wait_at_rest(self) -> None:
        """Stop the robot, then wait for a world state that shows it stopped: the stop's feedback, then
        mocap's frames and the bridge's state it was made of both from after it.

        After a service or the router was gone, the latest world state the planner holds can be from before
        the outage. A router restarted during step 3 of demo 1 (a stress run): the bridge drove on and ended
        the step meanwhile, and the replan, 20 ms of sim time after the stop, was made from the last world
        state heard before the outage, 25 s older, taken mid-drive (its frames behind its arm: the ladle
        0.22 m from the gripper). Every move of the ladle was infeasible from there, and the episode ended
        infeasible with the ladle already in the pot. The same holds, by seconds, for a stop because the
        world changed during a step: at --speed 0 mocap's frames trail the bridge, and the replan of
        test_ladle_moved_at_full_speed started its drive where the robot had been 3 s of sim time before it
        stopped. Without the stop's answer within effect_s, or such a state within catch_up_s, the latest
        state is planned from.
        """
        command_id = self._stop_robot()
        self.follow.release()  # after the stop: waiting for the robot to come to rest needs the ticks it takes
        deadline = time.monotonic() + self.t.effect_s
        while not self.stop.is_set() and (left := deadline - time.monotonic()) > 0:
            fb = self.inputs.next_feedback(left)
            if fb is None or fb.command_id != command_id:
                continue  # a wake-up for a world change, or an older command's feedback: over anyway
            if fb.status in TERMINAL_FEEDBACK:
                self.inputs.wait_world(self.t.catch_up_s, made_after(fb.header.stamp_ns))
            if fb.status != "accepted":
                return

    # -- the episode -----------------------------------------------------------

    def run(self) -> EpisodeEnd:
        """Plan and execute until the goal holds or it cannot; the robot is left stopped."""
        try:
            end = self._episode()
        except Exception as exc:  # noqa: BLE001 - e.g. a world state naming unknown objects makes invalid PDDL
            # the episode must still end with a status: a dead thread would leave `tamp up` waiting forever
            log.exception("episode %s: planner error", self.episode_id)
            first_line = (str(exc).splitlines() or [""])[0]
            end = EpisodeEnd("failed", f"planner error: {type(exc).__name__}: {first_line}")
        if end.state != "succeeded":
            self._stop_robot()
        self.status(end.state, reason=end.reason, goal=end.state == "succeeded")
        return end

    def _episode(self) -> EpisodeEnd:
        first = self.inputs.wait_world(self.t.world_s)
        if self.stop.is_set():
            return STOPPED
        if first is None:
            return EpisodeEnd("failed", f"no world state from mocap within {self.t.world_s:.0f} s")
        self._met(self._symbolic(first))
        self.port.publish(m.SCENE, m.SceneMsg(episode_id=self.episode_id, scene=self.scene))
        self.port.publish(m.TASK, m.TaskMsg(episode_id=self.episode_id, goal=list(self.scene.task.goal),
                                            constraints=m.to_builtins(self.scene.task.constraints)))
        cause = "initial"
        for _ in range(MAX_REPLANS + 1):
            if self.stop.is_set():
                return STOPPED
            ending = self._plan_and_execute(cause)
            if isinstance(ending, EpisodeEnd):
                return ending
            cause = ending.cause
        return EpisodeEnd("failed", f"gave up after {MAX_REPLANS} replans (last cause: {cause})")

    def _symbolic(self, world: m.WorldState) -> SymbolicState:
        state = state_from_world(self.scene, world.facts, world.held, world.held_loc, self._previous)
        self._previous = state
        return state

    def _world_to_plan_from(self) -> m.WorldState:
        """The latest world state, once it shows the change that made the executive replan.

        A world event and the world state of its revision travel on different keys, so the event may
        come first; planned from the state before it, the plan would not know the change (the pot
        spilled, and the plan still scoops from it: seen in `test_pot_spilled_before_the_scoop_ends_
        infeasible`). So planning waits, up to effect_s, for a state of at least the revision of the last
        fact event that mattered (a moved object is judged from the latest state anyway, and a restarted
        mocap's first states may not yet know what the robot holds). A restarted mocap counts its
        revisions from 1 again: after effect_s the latest state is taken.
        """
        world = self.inputs.wait_world(self.t.world_s)
        assert world is not None  # the episode started with one, and the latest is kept
        needed, self._change_revision = self._change_revision, 0  # one replan's wait, not every later one's
        if world.revision < needed:
            world = self.inputs.wait_world(self.t.effect_s, lambda w: w.revision >= needed) or self.inputs.world
            assert world is not None
        return world

    def begin_plan(self) -> None:
        """Number the next plan: one after this planner's last, and after any plan of this episode the
        bridge reports a command of.

        A planner restarted in the middle of an episode starts counting again, and its ids (commands,
        stops, motion requests) would be the dead planner's. The bridge repeats its latest feedback in every
        state, so a planner killed right after step 1 succeeded would hear "p0/s0 succeeded" again and take
        it for the success of its own first command, p0/s0, before that had run. The dead planner's plans
        are numbered on from the bridge's own report, so the numbering still depends only on inputs.
        """
        state = self.inputs.robot_state
        ids = [state.command_id, state.last_feedback.command_id if state.last_feedback else ""] if state else []
        heard = [n for n in (plan_of(c, self.episode_id) for c in ids) if n is not None]
        self.plan_id = max([self.plan_id, *heard]) + 1

    def _plan_and_execute(self, cause: str) -> Ending:
        world = self._world_to_plan_from()
        self.inputs.drain_events()
        state = self._symbolic(world)
        self._met(state)  # a step that failed may still have made a deadline's literal true
        missed = self.deadlines.missed()
        if missed:
            return EpisodeEnd("infeasible", missed)
        if goal_holds(self.scene, state):
            return self._succeeded()
        scene = self.deadlines.remaining(live_scene(self.scene, world))
        missing = sorted(set(self._goal_objects()) - {o.name for o in scene.objects})
        if missing:
            return EpisodeEnd("infeasible", f"goal object(s) no longer in the world: {', '.join(missing)}")
        self.begin_plan()
        self.watch = PlanWatch(planned_at={o.name: o.pose.position for o in world.objects})
        self.status("planning", reason=cause)
        seed = self.seed + 1000 * self.plan_id
        try:
            result = plan_feasible(scene, self.check_step, mode=self.mode, state=state, seed=seed,
                                   planner=self.planner, start=motion_world(scene, world))
        except MotionUnavailable as exc:
            return EpisodeEnd("failed", str(exc))
        plan = plan_message(result, episode_id=self.episode_id, plan_id=self.plan_id, state=state,
                            cause=cause, world_revision=world.revision)
        plan.mode, plan.seed = self.mode, seed
        self.port.publish(m.PLAN, plan)
        if result.status != "solved":
            why = result.reason or "no plan"
            if self.deadlines.deadlines and self.deadlines.steps_done:
                why = f"{why} ({self.deadlines.explain()})"
            return EpisodeEnd("infeasible", why)
        self.watch.plan = list(result.plan)
        self._durations = [r.duration_s for r in result.motions]
        for index, step in enumerate(self.plan):
            if self.stop.is_set():
                return STOPPED
            ending = self._execute(index, step, scene)
            if ending is not None:
                return ending
        final = self.inputs.wait_world(self.t.effect_s, lambda w: goal_holds(self.scene, self._symbolic(w)))
        if final is None:
            return Replan("plan finished but the goal is not observed")
        return self._succeeded()

    def _execute(self, index: int, step: Step, scene: Scene) -> Ending | None:
        """Run one step: its motion from where the robot is, its command, then its effect in the world."""
        changed = self.world_change(index)
        if changed:
            return Replan(changed)
        self.status("executing", step_index=index)
        world = self.inputs.world
        assert world is not None
        reply = self._motion(self.ids.execute(index), step, "execute", self.seed + 1000 * self.plan_id + 500 + index,
                             motion_world(scene, world))
        if isinstance(reply, EpisodeEnd):
            return reply
        if not reply.feasible:
            return Replan(f"motion infeasible for '{step}' from the current state: {reply.stage} {reply.reason}")
        command_id = self.ids.command(index)
        losses = self.inputs.loss_counts()
        self.watch.start_step(Sweep(world.robot, world.arm, reply.trajectory), world, self._objects)
        self._ran_ns = None
        self._hold()  # before the command: the simulator hears the hold first, so no tick of it runs unwatched
        self.port.publish(m.ROBOT_COMMAND, command_for(step, reply.trajectory, command_id))
        try:
            done = self.await_command(command_id, index, step, losses)
        finally:
            self.follow.release()
        self.watch.end_step()
        if self._ran_ns is not None:  # a step stopped by the executive ran until the world last showed it
            start_ns, end_ns, ended = self._ran_ns
            self.deadlines.command_ran(start_ns, end_ns if ended else max(end_ns, world_stamp(self.inputs.world, 0)))
        if not isinstance(done, int):
            return done
        # The world as mocap saw it once the step had ended, the arm's too (the bridge's state of the tick
        # the step ended in; one from before is a few millimetres short: CI saw the next step planned from
        # an arm still 3.4 mm out, and two runs of demo 1 sent different commands); the effect must show in it.
        observed = self.inputs.wait_world(self.t.catch_up_s, made_after(done))
        if observed is None:
            return EpisodeEnd("failed",
                              f"mocap showed no world state after '{step}' within {self.t.catch_up_s:.0f} s")
        why = expected_after(step, observed)
        if why and self.inputs.wait_world(self.t.effect_s, lambda w: not expected_after(step, w)) is None:
            return Replan(f"effect of '{step}' not observed: {why}")
        ending = self._deadlines_after(index, scene)
        if ending is None and step.kind == "push":
            # a push has no fixed outcome: whether the object is now within reach is for the motion check
            # to say from where mocap shows it (push again, or go on), so the rest is planned anew
            return Replan(f"pushed {step.args[2]}: planning from where it lies")
        return ending

    def _succeeded(self) -> EpisodeEnd:
        """The goal holds: the episode succeeded, unless a deadline's literal never held on the way."""
        unmet = [d.literal for d, st in zip(self.deadlines.deadlines, self.deadlines.statuses(), strict=True)
                 if st.state != "met"]
        if unmet:
            return EpisodeEnd("failed", f"goal holds, but deadline(s) {', '.join(unmet)} were never met")
        return EpisodeEnd("succeeded", "goal holds")

    def _met(self, state: SymbolicState) -> None:
        for line in self.deadlines.observe(state):
            log.info("episode %s: %s", self.episode_id, line)

    def _deadlines_after(self, index: int, scene: Scene) -> Ending | None:
        """After step ``index`` succeeded: mark what the world now shows, and judge the rest.

        A deadline past its bound ends the episode; one the rest of the plan would miss
        (a failed grip or a slow step delayed it) makes the executive replan for what is left.
        """
        world = self.inputs.world
        assert world is not None
        state = self._symbolic(world)
        self._met(state)
        if not self.deadlines.deadlines:
            return None
        missed = self.deadlines.missed()
        if missed:
            return EpisodeEnd("infeasible", missed)
        late = self.deadlines.late(scene, state, self.plan[index + 1:], self._durations[index + 1:])
        return Replan(late) if late else None

    def await_command(self, command_id: str, index: int, step: Step, losses: dict[str, int]) -> int | Ending:
        """Wait for the command's outcome: the time base stamp of its success, or how it ended.

        losses: the services' loss counts when the command was sent. If the bridge went
        away meanwhile (killed, or the network between us broke) the command may be lost
        with it; if motion went away, a change of the world could not be re-checked. Either
        way the robot is stopped, and once the service is back the rest is replanned from
        wherever the world now is. A change of the world that touches the rest of the plan
        stops the robot and replans too.
        """
        waited = 0.0
        while waited < self.t.step_s:
            if self.stop.is_set():
                return STOPPED
            now_losses = self.inputs.loss_counts()
            for service in WATCHED_SERVICES:
                if now_losses[service] != losses[service]:
                    return self._service_lost(service, step)
            fb = self.inputs.next_feedback(FEEDBACK_POLL_S)
            if fb is None:  # the world changed (or a quiet poll passed): does the rest still hold?
                waited += FEEDBACK_POLL_S
                through = self.inputs.mocap_through_ns  # read first: what the world below is made of
                changed = self.world_change(index, during=True)
                if changed:
                    self._stop_and_wait_at_rest()
                    return Replan(f"{changed} (during '{step}')")
                self._hold(through)
                continue
            if fb.command_id != command_id:
                continue
            if fb.status != "refused":
                start = self._ran_ns[0] if self._ran_ns else fb.header.stamp_ns
                self._ran_ns = (start, fb.header.stamp_ns, fb.status in TERMINAL_FEEDBACK)
            if fb.status == "succeeded":
                return fb.header.stamp_ns
            if fb.status in ("refused", "failed", "stopped"):
                self.follow.release()  # the world state from after the end needs ticks after it
                # planned from where the robot came to rest, not from frames of before (as after a success)
                self.inputs.wait_world(self.t.catch_up_s, made_after(fb.header.stamp_ns))
                return Replan(f"step '{step}' {fb.status}: {fb.reason}")
        return EpisodeEnd("failed", f"no result for '{step}' within {self.t.step_s:.0f} s")

    def _hold(self, through_ns: int | None = None) -> None:
        """Hold the simulator at what mocap has shown (through_ns, or the latest): see services.bus.follow.

        Without a simulating mocap (the real OptiTrack), or while mocap is gone, there is nothing to hold
        the simulator at: the hold is released.
        """
        through = self.inputs.mocap_through_ns if through_ns is None else through_ns
        if through is None:
            self.follow.release()
        else:
            self.follow.handled(through)

    def _service_lost(self, service: str, step: Step) -> Ending:
        """``service`` vanished during ``step``: stop the robot, wait for the service, replan."""
        if service != "bridge":
            self._stop_robot()  # the bridge is there to hear it; a lost bridge stopped the robot with it
        self.follow.release()  # waiting for the service takes time to pass
        if not self.inputs.wait_alive(service, self.t.services_s):
            return EpisodeEnd("failed", f"{service} went away during '{step}' and was not back within "
                              f"{self.t.services_s:.0f} s")
        # a second stop, now that the service is back: the first (or the bridge's own) may have been lost with
        # the router, and only an answered stop says from which world state the robot is at rest
        self._stop_and_wait_at_rest()
        return Replan(f"{service} lost during '{step}'; it is back")

    # -- watching the world -----------------------------------------------------

    def _goal_objects(self) -> list[str]:
        return [a for lit in goal_literals(self.scene) for a in lit.args]

    def world_change(self, index: int, *, during: bool = False) -> str:
        """Why the rest of the plan from step ``index`` no longer holds ("" if it does).

        Both the queued events and the latest world state are looked at, because they
        travel on different keys and may arrive in either order; the world state alone
        decides for objects that moved or vanished. Events that do not matter are dropped.
        """
        world = self.inputs.world
        held = world.held if world is not None else None
        while (event := self.inputs.next_event()) is not None:
            if self.watch.event_matters(event, index, held):
                if event.kind in FACT_EVENTS:  # a fact shows only in the state; a pose is decided from it anyway
                    self._change_revision = max(self._change_revision, event.revision)
                return f"world changed: {event.kind} {event.object} {event.detail}".strip()
        return self.watch.change_in(world, index, during=during) if world is not None else ""

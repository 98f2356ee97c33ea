"""Deterministic replay: recompute every logged output from its logged inputs and compare.

Each entry of :data:`VERIFIERS` maps a topic key to ``recompute(logged_msg,
context) -> expected_msg | None``; None means "this message cannot be
recomputed" (e.g. a reply that does not echo its request) and is counted as
skipped. Outputs are compared as plain structures with the header removed,
floats exactly: the system is deterministic, so any difference is a bug.

Adding a verifier is a three-line change: write the function (import the
service's core lazily inside it, so verify runs even where that service is
absent) and add it to the table::

    def _recompute_plan(logged: m.PlanMsg, context: VerifyContext) -> m.PlanMsg | None:
        from services.planner.feasibility import plan_from_msg   # lazy
        return plan_from_msg(logged, context.latest)

    VERIFIERS[m.PLAN.key] = _recompute_plan        # or add it to the dict literal below

``context.latest`` holds the latest decoded message of every key seen before
the one being verified (the scene, the world state...), for verifiers whose
inputs travel on other topics.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import msgspec

from services.kernel import messages as m
from services.kernel.ids import execute_request_of
from services.motion.motion_planner import plan_motion
from services.planner.feasibility import motion_check, plan_feasible
from services.planner.plan_message import plan_message
from services.planner.step_commands import command_for
from services.planner.symbolic_state import state_from_world
from services.planner.world_view import live_scene, motion_world
from services.recorder.logfile import LoggedMessage


@dataclass
class VerifyContext:
    """What a verifier may know besides the message.

    latest: the latest message of every key seen so far; worlds: every world state by
    revision (a plan names the revision it was planned from); replies: every motion
    reply by request id (a command carries the trajectory of one).
    """

    latest: dict[str, Any] = field(default_factory=dict)
    worlds: dict[int, m.WorldState] = field(default_factory=dict)
    replies: dict[str, m.MotionReply] = field(default_factory=dict)

    def remember(self, key: str, msg: Any) -> None:
        self.latest[key] = msg
        if isinstance(msg, m.WorldState):
            self.worlds.setdefault(msg.revision, msg)
        elif isinstance(msg, m.MotionReply):
            self.replies[msg.request_id] = msg


Recompute = Callable[[Any, VerifyContext], Any]


def _recompute_motion_reply(logged: m.MotionReply, context: VerifyContext) -> m.MotionReply | None:
    """The motion planner is pure: the echoed request must give the same reply again."""
    if logged.request is None:
        return None
    expected = plan_motion(logged.request)
    if expected.request is None:
        # the echo is the input, added by the service shell; it is not an output to compare
        expected.request = logged.request
    return expected


def _recompute_plan(logged: m.PlanMsg, context: VerifyContext) -> m.PlanMsg | None:
    """Plan again from the logged scene and the world state the plan names, with its mode and seed.

    The motion checks are recomputed with the pure motion planner (not read from the log),
    so the plan is derived from the inputs alone.
    """
    scene_msg = context.latest.get(m.SCENE.key)
    world = context.worlds.get(logged.world_revision)
    if scene_msg is None or world is None:
        return None
    scene = scene_msg.scene
    state = state_from_world(scene, world.facts, world.held, world.held_loc)
    live = live_scene(scene, world)
    result = plan_feasible(live, motion_check(plan_motion), mode=logged.mode, state=state, seed=logged.seed,
                           start=motion_world(live, world))
    expected = plan_message(result, episode_id=logged.episode_id, plan_id=logged.plan_id, state=state,
                            cause=logged.cause, world_revision=logged.world_revision)
    expected.mode, expected.seed = logged.mode, logged.seed
    return expected


def _recompute_command(logged: m.RobotCommand, context: VerifyContext) -> m.RobotCommand | None:
    """A step's command is the executed motion reply's trajectory, turned into a command for the step."""
    request_id = execute_request_of(logged.command_id)  # None for a stop: it has no motion
    reply = context.replies.get(request_id) if request_id is not None else None
    if reply is None:
        return None
    return command_for(reply.step, reply.trajectory, logged.command_id)


VERIFIERS: dict[str, Recompute] = {
    m.MOTION_REPLY.key: _recompute_motion_reply,
    m.PLAN.key: _recompute_plan,
    m.ROBOT_COMMAND.key: _recompute_command,
}


def comparable(msg: Any) -> Any:
    """A message as plain data without its header (the header is transport, not output)."""
    data = m.to_builtins(msg)
    if isinstance(data, dict):
        data.pop("header", None)
    return data


def _same_float(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def first_difference(logged: Any, expected: Any, path: str = "$") -> tuple[str, Any, Any] | None:
    """(key path, logged value, recomputed value) of the first difference, or None if equal."""
    if isinstance(logged, dict) and isinstance(expected, dict):
        for key in sorted(set(logged) | set(expected), key=str):
            if key not in logged or key not in expected:
                return (f"{path}.{key}", logged.get(key, "<absent>"), expected.get(key, "<absent>"))
            diff = first_difference(logged[key], expected[key], f"{path}.{key}")
            if diff:
                return diff
        return None
    if isinstance(logged, (list, tuple)) and isinstance(expected, (list, tuple)):
        for i, (a, b) in enumerate(zip(logged, expected, strict=False)):
            diff = first_difference(a, b, f"{path}[{i}]")
            if diff:
                return diff
        if len(logged) != len(expected):
            return (f"{path}.length", len(logged), len(expected))
        return None
    if isinstance(logged, float) and isinstance(expected, float):
        return None if _same_float(logged, expected) else (path, logged, expected)
    if type(logged) is not type(expected) or logged != expected:
        return (path, logged, expected)
    return None


@dataclass
class Difference:
    """One logged output that the recomputation does not reproduce."""

    topic: str
    sender: str
    seq: int
    publish_time_ns: int
    path: str
    logged: Any
    recomputed: Any

    def describe(self) -> str:
        return (f"{self.topic} seq {self.seq} from {self.sender} at t={self.publish_time_ns / 1e9:.3f} s: "
                f"{self.path}: logged {self.logged!r} vs recomputed {self.recomputed!r}")


@dataclass
class VerifyReport:
    """Counts of the verification and the differences found."""

    compared: int = 0
    identical: int = 0
    skipped: int = 0
    undecodable: int = 0
    differences: list[Difference] = field(default_factory=list)

    @property
    def different(self) -> int:
        return len(self.differences)

    @property
    def passed(self) -> bool:
        return not self.differences and not self.undecodable

    def summary_line(self) -> str:
        line = (f"compared {self.compared}, identical {self.identical}, different {self.different}, "
                f"skipped {self.skipped}")
        if self.undecodable:
            line += f", undecodable {self.undecodable}"
        return line


def verify_messages(messages: Iterable[LoggedMessage], verifiers: dict[str, Recompute] | None = None
                    ) -> VerifyReport:
    """Recompute every message that has a verifier and compare it with the logged one."""
    verifiers = VERIFIERS if verifiers is None else verifiers
    report = VerifyReport()
    context = VerifyContext()
    for logged in messages:
        topic = m.topic_for_key(logged.topic)
        if topic is None or logged.message_encoding != "json":
            continue
        try:
            msg = m.decode(logged.data, topic.type)
        except (msgspec.ValidationError, msgspec.DecodeError):
            report.undecodable += 1
            continue
        recompute = verifiers.get(logged.topic) or verifiers.get(topic.key)
        if recompute is not None:
            _verify_one(logged, msg, recompute, context, report)
        context.remember(logged.topic, msg)
    return report


def _verify_one(logged: LoggedMessage, msg: Any, recompute: Recompute, context: VerifyContext,
                report: VerifyReport) -> None:
    try:
        expected = recompute(msg, context)
    except Exception as exc:  # a recomputation that crashes is a difference, not the end of verify
        report.compared += 1
        report.differences.append(Difference(logged.topic, logged.sender, logged.seq, logged.publish_time_ns,
                                             "$", "<the logged message>",
                                             f"<recompute raised {type(exc).__name__}: {exc}>"))
        return
    if expected is None:
        report.skipped += 1
        return
    report.compared += 1
    diff = first_difference(comparable(msg), comparable(expected))
    if diff is None:
        report.identical += 1
    else:
        report.differences.append(Difference(logged.topic, logged.sender, logged.seq, logged.publish_time_ns,
                                             *diff))

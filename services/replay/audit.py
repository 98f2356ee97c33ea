"""`tamp audit LOG`: recompute contact between the Stretch and the world from a log, with the URDF model.

An independent check of any episode, simulated or real: it needs no simulator and
trusts nothing the episode concluded. At every time stamp with a robot state
(tamp/robot/state: base, lift, extension, gripper, what is held) it poses the
robot's URDF link hulls and checks them, and the held object, against every body
where the log says the bodies were: the simulator's ground truth (tamp/sim/truth),
or, in a log of a real run without truth, what motion capture saw
(tamp/world/state; a body it never reported, such as furniture without markers,
stands where the scene puts it). The allowed contacts are the simulator's own
(services.kernel.allowed_contacts), with the roles read from the log (the held
object from the robot state, the object a command goes for, or pushes when its step is
a push, from tamp/robot/command).

Consecutive samples of one (robot part, object) pair make one overlap, listed with
its time span, deepest penetration and where that was. Exit 0: no overlap; 1: some;
2: a log it cannot audit (one line saying why).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field

import msgspec
import numpy as np

from services.kernel import messages as m
from services.kernel.allowed_contacts import Roles, handled_object, pushed_object
from services.kernel.pose import transform_from_object_pose, transform_from_pose
from services.kernel.robot_contacts import Overlap
from services.kernel.scene import Scene, SceneObject
from services.recorder.logfile import LoggedMessage
from services.robot_bridge.contact import RobotPose, SceneContacts

TRUTH = m.SIM_TRUTH.key
WORLD = m.WORLD_STATE.key


class AuditError(ValueError):
    """The log cannot be audited; the message says why (one line)."""


@dataclass
class OverlapSpan:
    """One overlap: a robot part inside an object from start to end (s of the time base), deepest where."""

    part: str
    object: str
    start_s: float
    end_s: float
    depth_m: float
    position: tuple[float, float, float]
    samples: int = 1
    robot: RobotPose | None = None
    cleared_s: float | None = None
    """The first sample without it (None: it lasted to the end of the log)."""

    def describe(self) -> str:
        span = f"{self.start_s:.2f} s" if self.end_s == self.start_s else f"{self.start_s:.2f}-{self.end_s:.2f} s"
        where = "({:.3f}, {:.3f}, {:.3f})".format(*self.position)
        return (f"{span}: {self.part} with {self.object}, depth {self.depth_m * 1000:.1f} mm at {where} "
                f"({self.samples} sample{'s' if self.samples != 1 else ''})")


@dataclass
class AuditResult:
    """Every overlap of a log, how many robot states were checked, and against which poses."""

    overlaps: list[OverlapSpan] = field(default_factory=list)
    samples: int = 0
    source: str = TRUTH


_UNPLACED = object()


def tool_tip(obj: SceneObject, loc: int | None, pose: np.ndarray) -> np.ndarray | None:
    """World position of the tool tip of ``obj`` held at ``loc`` (manipulation point plus EE)."""
    if not obj.affordances:
        return None
    index = (loc or 1) - 1
    if not 0 <= index < len(obj.affordances):
        return None
    manip = obj.affordances[index].manipulation
    local = np.add(manip.obj_pose, manip.EE)
    return pose[:3, :3] @ local + pose[:3, 3]


def log_scene(messages: Iterable[LoggedMessage]) -> Scene | None:
    """The scene of the log's first valid tamp/scene message."""
    for logged in messages:
        if logged.topic == m.SCENE.key:
            try:
                return m.decode(logged.data, m.SceneMsg).scene
            except (msgspec.ValidationError, msgspec.DecodeError):
                continue
    return None


@dataclass(frozen=True)
class ContactChange:
    """An overlap that began (``opened``) or ended at ``t_s``; ``index`` numbers the overlaps in start order."""

    t_s: float
    opened: bool
    index: int
    span: OverlapSpan


class _Spans:
    """Folds per-sample collisions into spans of consecutive samples of each pair, saying what changed."""

    def __init__(self) -> None:
        self.open: dict[tuple[str, str], OverlapSpan] = {}
        self.done: list[OverlapSpan] = []
        self._index: dict[int, int] = {}  # id(span) -> its number, in the order the spans began

    def add(self, t_s: float, found: list[Overlap], robot: RobotPose) -> list[ContactChange]:
        now = {(o.part, o.object): o for o in found}
        changes: list[ContactChange] = []
        for key in sorted(set(self.open) - set(now)):
            span = self.open.pop(key)
            span.cleared_s = t_s
            self.done.append(span)
            changes.append(ContactChange(t_s, False, self._index[id(span)], span))
        changes.sort(key=lambda c: c.index)
        for key in sorted(now):  # sorted: spans starting together are numbered as finish() orders them
            o = now[key]
            span = self.open.get(key)
            if span is None:
                span = self.open[key] = OverlapSpan(o.part, o.object, t_s, t_s, o.depth_m, o.position, robot=robot)
                self._index[id(span)] = len(self._index)
                changes.append(ContactChange(t_s, True, self._index[id(span)], span))
                continue
            span.end_s, span.samples = t_s, span.samples + 1
            if o.depth_m > span.depth_m:
                span.depth_m, span.position, span.robot = o.depth_m, o.position, robot
        return changes

    def finish(self) -> list[OverlapSpan]:
        self.done += [self.open.pop(key) for key in sorted(self.open)]
        return sorted(self.done, key=lambda s: (s.start_s, s.part, s.object))


AUDITED = (m.ROBOT_STATE.key, TRUTH, WORLD, m.ROBOT_COMMAND.key)
"""The keys the audit reads: where the robot was, where the bodies were, what it was doing."""


class ContactAudit:
    """The audit fed one time stamp at a time, so a live view can run it as the messages come.

    ``source`` is where the bodies are read from (TRUTH or WORLD); messages of the other one
    are ignored. :func:`audit_messages` feeds a whole log through it, stamp by stamp in order.
    """

    def __init__(self, scene: Scene, source: str = TRUTH) -> None:
        self.source = source
        self.contacts = SceneContacts(scene)
        self.objects = {o.name: o for o in scene.objects}
        self.commands: dict[str, m.RobotCommand] = {}
        self.poses: dict[str, np.ndarray | None] = {o.name: transform_from_object_pose(o.pose) for o in scene.objects}
        self._matrices: dict[str, tuple[m.Pose, np.ndarray]] = {}
        self._placed: dict[str, np.ndarray | None] = {}
        self.tracked: set[str] = set()
        self.samples = 0
        self._spans = _Spans()
        self._last_command = ""
        self._last_key: tuple | None = None
        self._last_found: list[Overlap] = []

    def _matrix(self, name: str, pose: m.Pose) -> np.ndarray:
        """transform_from_pose, kept per body while its pose stays the same: most bodies stand still in most
        of a log's samples, and a matrix per body per sample was most of an audit's time."""
        kept = self._matrices.get(name)
        if kept is None or kept[0] != pose:
            kept = self._matrices[name] = (pose, transform_from_pose(pose))
        return kept[1]

    def add_stamp(self, stamp_ns: int, messages: Iterable[LoggedMessage]) -> list[ContactChange]:
        """The messages of one time stamp; the overlaps that began or ended with it."""
        state: m.RobotState | None = None
        objects = self.objects
        for logged in messages:
            if logged.topic not in (m.ROBOT_STATE.key, self.source, m.ROBOT_COMMAND.key) \
                    or logged.message_encoding != "json":
                continue
            try:
                msg = m.decode(logged.data, m.topic_for_key(logged.topic).type)
            except (msgspec.ValidationError, msgspec.DecodeError):
                continue  # one bad message is not the audit's business; the rest still counts
            if isinstance(msg, m.RobotCommand):
                self.commands[msg.command_id] = msg
            elif isinstance(msg, m.RobotState):
                state = msg
            elif isinstance(msg, m.SimTruth):
                self.poses = {b.name: self._matrix(b.name, b.pose) if b.present else None
                              for b in msg.bodies if b.name in objects}
            elif isinstance(msg, m.WorldState):
                # what mocap never reported (furniture without markers) stays where the scene put it;
                # what it reported and then no longer does is gone (removed)
                seen = {o.name: self._matrix(o.name, o.pose) for o in msg.objects if o.name in objects}
                self.tracked |= set(seen)
                self.poses = {name: seen[name] if name in seen else None if name in self.tracked
                              else self.poses.get(name) for name in objects}
        if state is None:
            return []
        poses = self.poses
        for name, pose in poses.items():
            if self._placed.get(name, _UNPLACED) is not pose:  # the kept matrix of a body that stood still
                self.contacts.set_pose(name, pose)
                self._placed[name] = pose
        # like the simulator: a tick is judged under the command running, or while idle the last one
        running = self.commands.get(state.command_id or self._last_command)
        self._last_command = state.command_id or self._last_command
        handling = handled_object(running.kind, running.object, state.held) if running is not None else None
        pushing = pushed_object(running.step, running.object) if running is not None else None
        held_pose = poses.get(state.held) if state.held else None
        tip = tool_tip(objects[state.held], state.held_loc, held_pose) if held_pose is not None else None
        roles = Roles(held=state.held if state.held in objects else None, handling=handling, tip=tip,
                      pushing=pushing)
        robot = RobotPose.of(state.base, state.arm)
        key = (robot, roles.held, roles.handling, roles.pushing,
               tuple((n, None if p is None else p.tobytes()) for n, p in sorted(poses.items())))
        if key != self._last_key:
            self._last_key, self._last_found = key, self.contacts.collisions(robot, roles)
        self.samples += 1
        return self._spans.add(stamp_ns / 1e9, self._last_found, robot)

    def finish(self) -> AuditResult:
        """Every overlap so far, in start order (one still open has no ``cleared_s``)."""
        return AuditResult(overlaps=self._spans.finish(), samples=self.samples, source=self.source)


def audit_messages(messages: list[LoggedMessage], scene: Scene) -> AuditResult:
    """Every overlap the URDF Stretch has with the logged world (see the module docstring)."""
    source = TRUTH if any(x.topic == TRUTH for x in messages) else WORLD
    audit = ContactAudit(scene, source)
    by_stamp: dict[int, list[LoggedMessage]] = {}
    for logged in messages:
        if logged.topic in AUDITED:
            by_stamp.setdefault(logged.publish_time_ns, []).append(logged)
    for stamp in sorted(by_stamp):
        audit.add_stamp(stamp, by_stamp[stamp])
    return audit.finish()


def audit_log(path: str, scene_path: str | None = None) -> AuditResult:
    """Audit the log at ``path`` (AuditError with one line on what is wrong with it)."""
    from services.recorder.logfile import LogError, LogReader

    try:
        reader = LogReader(path, tolerant=True)
        messages = list(reader.messages())
    except LogError as exc:
        raise AuditError(str(exc)) from None
    if scene_path:
        from services.kernel.scene_loader import SceneError, load_scene

        try:
            scene = load_scene(scene_path)
        except SceneError as exc:
            raise AuditError(str(exc)) from None
    else:
        scene = log_scene(messages)
        if scene is None:
            raise AuditError(f"{path}: no tamp/scene message (give the scene with --scene FILE)")
    if not any(x.topic == m.ROBOT_STATE.key for x in messages):
        raise AuditError(f"{path}: no tamp/robot/state message: nothing says where the robot was")
    if not any(x.topic in (TRUTH, WORLD) for x in messages):
        raise AuditError(f"{path}: neither tamp/sim/truth nor tamp/world/state: nothing says where the bodies were")
    try:
        return audit_messages(messages, scene)
    except (OSError, ValueError) as exc:  # a mesh shape the log names but this machine does not have
        raise AuditError(f"{path}: cannot build the scene's solids: {exc}") from None


def run_audit(args: argparse.Namespace) -> int:
    """`tamp audit LOG`: list every overlap; 0 none, 1 some, 2 a bad log."""
    try:
        result = audit_log(args.log, args.scene)
    except AuditError as exc:
        print(f"tamp audit: {exc}", file=sys.stderr)
        return 2
    from services.kernel.stretch_urdf import URDF_VARIANT, stretch_model

    print(f"tamp audit: {args.log}: {result.samples} robot states against {result.source}, "
          f"URDF Stretch {URDF_VARIANT.split('/')[-1]} ({len(stretch_model().links)} links)")
    for span in result.overlaps:
        print(f"  {span.describe()}")
    count = len(result.overlaps)
    print(f"tamp audit: {count} overlap{'s' if count != 1 else ''}" if count else "tamp audit: no overlap")
    return 1 if count else 0


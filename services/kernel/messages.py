"""Every message that crosses the bus, with the key expression it travels on.

This module is the contract between processes. Each message is a msgspec Struct
encoded as JSON (its JSON Schema goes into the MCAP channel) and carries a
:class:`Header` with the sender, a per-publisher sequence number and a stamp in
nanoseconds of the system's one time base (simulated time in simulation).

Pose data for viewers additionally travels as Foxglove protobuf on
``tamp/viz/transforms`` (see :mod:`services.bus.viz`) because Rerun and
Foxglove decode those natively and keep JSON only as raw blobs.

Outputs that replay verification recomputes (plans, motion replies, commands)
carry the inputs they were computed from, so a log alone is enough to check
that the same inputs give the same outputs.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import msgspec

from services.kernel.errors import StepError
from services.kernel.scene import Scene
from services.kernel.step import Step

SCHEMA_VERSION = 2
"""Bumped whenever a message changes incompatibly; logs from other versions are refused.

2: steps are typed (a stop command and a status between steps carry no step: null, not "").
"""

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w


NonNegativeInt64 = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
"""Counters and time stamps: a negative or huge value from a bad publisher is refused at decode,
so one message cannot poison a sequence count or every follower's clock."""


class Header(msgspec.Struct, frozen=True):
    """sender: service name; seq: per-publisher counter from 0; stamp_ns: time base ns."""

    sender: str
    seq: NonNegativeInt64
    stamp_ns: NonNegativeInt64
    version: int = SCHEMA_VERSION


class Message(msgspec.Struct, kw_only=True):
    """Base of all bus messages. ``header`` is filled in by the publisher."""

    header: Header = Header(sender="", seq=0, stamp_ns=0)


# --- geometry -------------------------------------------------------------


class Pose(msgspec.Struct):
    """A 3-D pose in the world frame: position (m), orientation quaternion (x, y, z, w)."""

    position: Vec3
    orientation: Quat = (0.0, 0.0, 0.0, 1.0)


class BaseState(msgspec.Struct):
    """Planar base pose: x, y (m) and theta (rad)."""

    x: float
    y: float
    theta: float


class ArmState(msgspec.Struct):
    """lift_m: lift height; extension_m: telescoping arm; gripper_m: finger aperture."""

    lift_m: float = 0.2
    extension_m: float = 0.0
    gripper_m: float = 0.1


class Trajectory(msgspec.Struct):
    """What one plan step does: base waypoints [x, y, theta], then arm waypoints [z, d].

    gripper_m is the aperture commanded at the end of the step (None: unchanged).
    pre_arm: arm waypoints [z, d] executed BEFORE the base moves (raise/retract out of a
    container so the base never drives with the arm extended); empty when not needed.
    Execution order: pre_arm, base, then gripper_m if gripper_first else arm first:
    gripper_first=True (grip: close, then lift; ungrip: open, then rise) runs
    pre_arm, base, gripper_m, arm; False runs pre_arm, base, arm, gripper_m.
    """

    base: list[tuple[float, float, float]] = msgspec.field(default_factory=list)
    arm: list[tuple[float, float]] = msgspec.field(default_factory=list)
    gripper_m: float | None = None
    pre_arm: list[tuple[float, float]] = msgspec.field(default_factory=list)
    gripper_first: bool = False


# --- scene and task ---------------------------------------------------------


class SceneMsg(Message):
    """The scene an episode runs on (the scene file, validated, mesh paths absolute)."""

    episode_id: str
    scene: Scene


class TaskMsg(Message):
    """The goal and constraints of an episode."""

    episode_id: str
    goal: list[str]
    constraints: dict[str, Any] = msgspec.field(default_factory=dict)


# --- motion capture and world state ----------------------------------------


class RigidBody(msgspec.Struct):
    """One tracked rigid body of a mocap frame."""

    name: str
    id: int
    pose: Pose
    tracked: bool = True
    error_m: float = 0.0


class MocapFrame(Message):
    """One motion-capture frame (240 Hz of the time base)."""

    frame: int
    bodies: list[RigidBody]


class ObjectState(msgspec.Struct):
    """An object as the world state sees it."""

    name: str
    pose: Pose
    tracked: bool = True


class WorldState(Message):
    """The state the planner reasons on: poses plus the symbolic facts geometry gives.

    facts are ground PDDL atoms such as "has_liquid(ladle)" and "inside(ladle,pot)".
    held is the object the robot holds (None when empty), held_loc its grasp location
    index from 1. robot_stamp_ns is the stamp of the bridge's robot state that the arm and the held
    object come from (0: none yet): the frames and the robot state arrive on different keys, so a
    state stamped after a command ended may still carry the arm from before (see Executive._execute).
    frame_stamp_ns is the stamp of the latest mocap frame whose poses it shows (0: its header's stamp,
    as in logs from before the field). A state judged on a truth sample's contents or on a robot state
    is stamped with that input's time, and the 240 Hz frames it shows may be a few milliseconds older:
    interpolated between the last moving truth sample and the first at rest, they put a held ladle up to
    0.1 mm short of where it stopped.
    """

    revision: int
    robot: BaseState
    arm: ArmState
    objects: list[ObjectState]
    facts: list[str]
    held: str | None = None
    held_loc: int | None = None
    robot_stamp_ns: int = 0
    frame_stamp_ns: int = 0


class WorldEvent(Message):
    """A change of the world, with its cause.

    kind: "moved" (beyond threshold), "lost" (untracked past timeout), "found",
    "removed", "fact_added", "fact_removed".
    """

    kind: str
    object: str
    detail: str = ""
    revision: int = 0


# --- planning -------------------------------------------------------------


class PlanIteration(msgspec.Struct):
    """One candidate plan of the feasibility loop and why it was rejected (if it was)."""

    plan: list[Step]
    feasible: bool
    failed_step: int | None = None
    reason: str = ""
    constraint: list[str] | None = None


class StepMotion(msgspec.Struct):
    """The motion computed for one plan step."""

    step: Step
    trajectory: Trajectory


class PlanMsg(Message):
    """A plan the planner decided on, and the inputs it came from.

    status: "solved" | "infeasible". cause: why planning ran ("initial",
    "step_failed", "world_changed", ...). initial_facts are the PDDL facts
    planned from; world_revision the world state revision.
    """

    episode_id: str
    plan_id: int
    status: Literal["solved", "infeasible"]
    cost: int
    steps: list[Step]
    cause: str = "initial"
    reason: str = ""
    iterations: list[PlanIteration] = msgspec.field(default_factory=list)
    motions: list[StepMotion] = msgspec.field(default_factory=list)
    initial_facts: list[str] = msgspec.field(default_factory=list)
    world_revision: int = 0
    domain_pddl: str = ""
    problem_pddl: str = ""
    mode: str = "paper"
    seed: int = 0


class MotionWorld(msgspec.Struct):
    """Everything the motion planner needs to answer one request, self-contained.

    scene: the scene (object geometry, environment; typed on decode, checked by the
    motion planner like a scene file); objects: current poses by name (an object not
    listed is where the scene puts it); robot/arm: current robot state; held,
    held_loc: what is in the gripper and at which location.
    """

    scene: Scene
    robot: BaseState
    arm: ArmState
    objects: list[ObjectState]
    held: str | None = None
    held_loc: int | None = None


class MotionRequest(Message):
    """Ask the motion planner for one primitive's trajectory.

    step: the plan step in the paper's form ("move ladle loc1 pot loc1").
    mode: "simulate" (feasibility check) or "execute". seed makes sampling repeatable.
    """

    request_id: str
    step: Step
    mode: Literal["simulate", "execute"]
    seed: int
    world: MotionWorld


class MotionReply(Message):
    """The motion planner's answer to a MotionRequest (request echoed for replay).

    stage on failure: "base_pose", "arm_collision", "drive" (turning or driving with the arm tucked), "joint_limit",
    "unknown_object", ...
    object: the object the step failed on. end_robot/end_arm: the state after the step.
    """

    request_id: str
    step: Step
    feasible: bool
    trajectory: Trajectory = msgspec.field(default_factory=Trajectory)
    reason: str = ""
    stage: str = ""
    object: str = ""
    end_robot: BaseState | None = None
    end_arm: ArmState | None = None
    request: MotionRequest | None = None
    samples: list[tuple[float, float, float]] = msgspec.field(default_factory=list)
    duration_s: float = 0.0
    """How long the robot takes for the trajectory at the scene's speed profile (0 when infeasible)."""
    moved: list[ObjectState] = msgspec.field(default_factory=list)
    """Objects the motion moves other than the held one, at their end poses (what a push slides)."""


# --- robot ----------------------------------------------------------------


class RobotCommand(Message):
    """A command for the robot bridge.

    kind: "trajectory" (drive then extend), "grip", "ungrip", "stop".
    step: the plan step it executes; object: the step's main object;
    effect: affordance effect to apply when the step ends, e.g.
    {"kind": "do", "affordance": "liquid", "receiver": "ladle", "sender": "pot"}.
    """

    command_id: str
    kind: Literal["trajectory", "grip", "ungrip", "stop"]
    step: Step | None = None
    trajectory: Trajectory = msgspec.field(default_factory=Trajectory)
    object: str = ""
    grasp_loc: int | None = None
    effect: dict[str, str] = msgspec.field(default_factory=dict)
    speeds: dict[str, float] = msgspec.field(default_factory=dict)
    """Optional caps below the robot's limits: base_m_s, base_rad_s, lift_m_s, arm_m_s, gripper_m_s."""


class RobotFeedback(Message):
    """Progress of a command. status: accepted, refused, running, succeeded, failed, stopped."""

    command_id: str
    status: Literal["accepted", "refused", "running", "succeeded", "failed", "stopped"]
    reason: str = ""


class RobotState(Message):
    """What the robot is doing, at the bridge's rate."""

    base: BaseState
    arm: ArmState
    held: str | None = None
    held_loc: int | None = None
    moving: bool = False
    command_id: str = ""
    last_feedback: RobotFeedback | None = None
    """The latest feedback the bridge gave (repeated at its rate, so a lost feedback is recovered)."""


# --- simulation -----------------------------------------------------------


class SimClock(Message):
    """The simulated clock: sim_time_ns and the speed factor it runs at (0: fast as possible)."""

    sim_time_ns: NonNegativeInt64
    speed: float


class SimFollow(Message):
    """A process the simulator should not outrun at --speed 0 (services.bus.follow).

    through_ns: the sim time up to which it has handled what it follows; holding: False lets the
    simulator run on without it (it is waiting for time to pass, not watching it).
    """

    follower: str
    through_ns: NonNegativeInt64
    holding: bool = True


class TruthBody(msgspec.Struct):
    """Ground truth of one body in the simulator; has: affordances it currently has."""

    name: str
    pose: Pose
    has: list[str] = msgspec.field(default_factory=list)
    present: bool = True


class SimTruth(Message):
    """Ground truth of the simulated world, the input of the simulated motion capture."""

    robot: Pose
    bodies: list[TruthBody]


class Collision(Message):
    """The simulated robot touched a body where no allowed contact covers it (services/kernel/allowed_contacts.py).

    link: the URDF link, or the held object's name when ``held``; object: the body it hit;
    depth_m: penetration depth; position: a world point of the contact (m); command_id:
    the command it stopped ("" when none was running); base, arm: the robot at contact.
    """

    link: str
    object: str
    depth_m: float
    position: Vec3
    base: BaseState
    arm: ArmState
    held: bool = False
    command_id: str = ""


# --- episode, logs --------------------------------------------------------


class DeadlineStatus(msgspec.Struct, frozen=True):
    """One ``within`` deadline of the episode: pending, met (at which step and second), or missed."""

    literal: str
    state: Literal["pending", "met", "missed"]
    steps: int | None = None
    seconds: float | None = None
    met_at_step: int | None = None
    met_at_s: float | None = None


class EpisodeStatus(Message):
    """Where the episode is. state: waiting, planning, executing, succeeded, failed, infeasible."""

    episode_id: str
    state: Literal["waiting", "planning", "executing", "succeeded", "failed", "infeasible"]
    step_index: int = -1
    step: Step | None = None
    plan: list[Step] = msgspec.field(default_factory=list)
    reason: str = ""
    goal_holds: bool = False
    collisions: int = 0
    """Collisions the simulator reported during the episode so far (tamp/sim/collision)."""
    deadlines: list[DeadlineStatus] = msgspec.field(default_factory=list)
    """The task's within deadlines on the episode's clock (empty when the task has none)."""


class LogRecord(Message):
    """A service's log line. level: debug, info, warning, error."""

    level: str
    text: str


class DropReport(Message):
    """A service's counters of dropped (malformed or unknown) payloads, by key."""

    dropped: dict[str, int]
    total: int


# --- the key space ----------------------------------------------------------

ROOT = "tamp"


class Topic(msgspec.Struct, frozen=True):
    """A key expression and the message type that travels on it.

    reliable: delivered with congestion control BLOCK (never dropped silently).
    latest: its publisher keeps the last message and answers a get on the key with it
    (services.bus.latest), so a viewer joining mid-episode starts from the current state.
    """

    key: str
    type: type
    reliable: bool = True
    latest: bool = False


SCENE = Topic("tamp/scene", SceneMsg, latest=True)
TASK = Topic("tamp/task", TaskMsg, latest=True)
MOCAP_FRAME = Topic("tamp/mocap/frame", MocapFrame)
WORLD_STATE = Topic("tamp/world/state", WorldState, latest=True)
WORLD_EVENT = Topic("tamp/world/event", WorldEvent)
PLAN = Topic("tamp/plan", PlanMsg, latest=True)
MOTION_REQUEST = Topic("tamp/motion/request", MotionRequest)
MOTION_REPLY = Topic("tamp/motion/reply", MotionReply)
ROBOT_COMMAND = Topic("tamp/robot/command", RobotCommand)
ROBOT_STATE = Topic("tamp/robot/state", RobotState)
ROBOT_FEEDBACK = Topic("tamp/robot/feedback", RobotFeedback)
SIM_CLOCK = Topic("tamp/sim/clock", SimClock)
SIM_TRUTH = Topic("tamp/sim/truth", SimTruth)
SIM_COLLISION = Topic("tamp/sim/collision", Collision)
SIM_FOLLOW = Topic("tamp/sim/follow/*", SimFollow)
"""tamp/sim/follow/<follower>: one key per follower, so the secure profile lets each write only its own."""
EPISODE_STATUS = Topic("tamp/episode/status", EpisodeStatus, latest=True)
LOG = Topic("tamp/log/*", LogRecord)
DROPS = Topic("tamp/drops/*", DropReport)

TOPICS: tuple[Topic, ...] = (
    SCENE,
    TASK,
    MOCAP_FRAME,
    WORLD_STATE,
    WORLD_EVENT,
    PLAN,
    MOTION_REQUEST,
    MOTION_REPLY,
    ROBOT_COMMAND,
    ROBOT_STATE,
    ROBOT_FEEDBACK,
    SIM_CLOCK,
    SIM_TRUTH,
    SIM_COLLISION,
    SIM_FOLLOW,
    EPISODE_STATUS,
    LOG,
    DROPS,
)

VIZ_TRANSFORMS_KEY = f"{ROOT}/viz/transforms"
"""foxglove.FrameTransforms protobuf: robot and object poses for Rerun/Foxglove."""

HEALTH_PREFIX = f"{ROOT}/health"
"""Liveliness tokens: tamp/health/<service>."""


def health_key(service: str) -> str:
    """The liveliness key of a service."""
    return f"{HEALTH_PREFIX}/{service}"


def subtree(*parts: str) -> str:
    """The key expression of everything under tamp/<parts...>, e.g. subtree("sim") is "tamp/sim/**"."""
    return "/".join((ROOT, *parts, "**"))


def log_key(service: str) -> str:
    """The key a service's log lines travel on."""
    return f"{ROOT}/log/{service}"


def follow_key(follower: str) -> str:
    """The key a follower of the simulator reports its progress on (services.bus.follow)."""
    return f"{ROOT}/sim/follow/{follower}"


def drops_key(service: str) -> str:
    """The key a service's drop counters travel on."""
    return f"{ROOT}/drops/{service}"


def topic_for_key(key: str) -> Topic | None:
    """The topic a concrete key belongs to (wildcards of the table matched), or None."""
    for topic in TOPICS:
        if topic.key == key:
            return topic
        if topic.key.endswith("/*"):
            prefix = topic.key[:-1]
            rest = key[len(prefix) :]
            if key.startswith(prefix) and rest and "/" not in rest:
                return topic
    return None


def schema_name(msg_type: type) -> str:
    """The schema name of a message type in logs, e.g. "tamp.RobotState"."""
    return f"tamp.{msg_type.__name__}"


def _schema_hook(type_: type) -> dict[str, Any]:
    if type_ is Step:
        return {"type": "string", "title": "Step", "description": "a plan step, e.g. 'move ladle loc1 pot loc1'"}
    raise NotImplementedError(type_)


def _enc_hook(obj: Any) -> Any:
    if isinstance(obj, Step):
        return str(obj)  # on the wire a step is its text
    raise NotImplementedError(f"{type(obj).__name__} is not a message field type")


def _dec_hook(type_: type, obj: Any) -> Any:
    if type_ is Step:  # msgspec turns a ValueError/TypeError here into a ValidationError with the field path
        if not isinstance(obj, str):
            raise TypeError(f"Expected a step (`str`), got `{type(obj).__name__}`")
        try:
            return Step.parse(obj)
        except StepError as exc:
            raise ValueError(exc.what) from None
    raise NotImplementedError(type_)


def json_schema(msg_type: type) -> dict[str, Any]:
    """The JSON Schema of a message type (what the recorder writes into MCAP)."""
    schema = msgspec.json.schema(msg_type, schema_hook=_schema_hook)
    schema["$id"] = f"{schema_name(msg_type)}/v{SCHEMA_VERSION}"
    return schema


_ENCODER = msgspec.json.Encoder(enc_hook=_enc_hook)


def encode(msg: Message) -> bytes:
    """Serialise a message to its wire form (JSON)."""
    return _ENCODER.encode(msg)


_DECODERS: dict[type, msgspec.json.Decoder] = {}


def to_builtins(msg: Any) -> Any:
    """A message (or part of one) as plain data, steps as their text: what its JSON holds."""
    return msgspec.to_builtins(msg, enc_hook=_enc_hook)


def decode(payload: bytes, msg_type: type) -> Any:
    """Parse and validate a payload; raises msgspec.ValidationError / DecodeError."""
    decoder = _DECODERS.get(msg_type)
    if decoder is None:
        decoder = _DECODERS[msg_type] = msgspec.json.Decoder(msg_type, dec_hook=_dec_hook)
    try:
        msg = decoder.decode(payload)
    except RecursionError:
        # msgspec skips unknown values recursively: deep nesting there overflows the stack
        raise msgspec.DecodeError("JSON is nested too deeply") from None
    if msg.header.version != SCHEMA_VERSION:
        raise msgspec.ValidationError(
            f"schema version {msg.header.version} is not {SCHEMA_VERSION} - at `$.header.version`"
        )
    return msg

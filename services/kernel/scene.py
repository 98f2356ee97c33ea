"""The scene file's data model: what a user writes, as typed structs.

Every other part of the system (planner, motion, bridge, mocap) reads the scene
through these structs, so the file format is defined in exactly one place.
Units are SI: metres, kilograms, radians. Validation beyond types (rotations,
sizes, names) lives in :mod:`services.kernel.scene_loader`.
"""

from __future__ import annotations

from typing import Literal

import msgspec

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

IDENTITY3: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

IDLE = "idle"
"""The pseudo-object where the robot starts (FROM of the first gofromto); reserved, no object may use the name."""


class Struct(msgspec.Struct, forbid_unknown_fields=True, omit_defaults=False):
    """Base for scene structs: unknown fields are a typo the user wants to hear about."""


class BasePose(Struct):
    """A planar pose of the robot base: x_m, y_m in the world frame, theta_rad about +z."""

    x: float
    y: float
    theta: float = 0.0


class SpeedProfile(Struct):
    """Speeds and accelerations the robot moves at; a field left out keeps the planner's value.

    The simulated and the real Stretch both move at this profile, and the bridge computes every
    timeout from it. To match stretch_body's SE3 "default" motion, for example:
    base_m_s 0.12, base_accel_m_s2 0.12, lift_m_s 0.11, lift_accel_m_s2 0.2, arm_m_s 0.14, arm_accel_m_s2 0.14.
    """

    base_m_s: float | None = None
    base_accel_m_s2: float | None = None
    base_rad_s: float | None = None
    base_accel_rad_s2: float | None = None
    lift_m_s: float | None = None
    lift_accel_m_s2: float | None = None
    arm_m_s: float | None = None
    arm_accel_m_s2: float | None = None
    gripper_m_s: float | None = None


class RobotSpec(Struct):
    """The robot entry of a scene. Limits default to the Stretch's (see services.kernel.stretch)."""

    pose: BasePose
    model: Literal["stretch"] = "stretch"
    max_payload_kg: float = 0.5
    gripper_max_aperture_m: float = 0.10
    speed_profile: SpeedProfile | None = None


class Alley(Struct):
    """Free-space alley bounds for the motion planner (metres from object footprints)."""

    min_clearance_m: float = 0.30
    max_clearance_m: float = 0.80


class Environment(Struct):
    """The floor the base may drive on: the outer boundary polygon [[x, y], ...]."""

    boundary: list[tuple[float, float]]
    alley: Alley = msgspec.field(default_factory=Alley)


class ObjectPose(Struct):
    """position: centre of the object's bottom face (m); rpy: roll, pitch, yaw (rad)."""

    position: Vec3
    rpy: Vec3 = (0.0, 0.0, 0.0)


class Properties(Struct):
    """Physical properties of the object's bounding box: length along object x, width along y."""

    length: float
    width: float
    height: float
    mass: float


class MeshShape(Struct):
    """A mesh file, path relative to the scene file (resolved to absolute on load)."""

    mesh: str


Shape = Literal["box", "container"] | MeshShape
"""A "box" is solid; a "container" is an open-top hollow box (a bottom and four walls
CONTAINER_WALL_M thick) that a tool tip can enter from above."""

CONTAINER_WALL_M = 0.01
"""Wall and bottom thickness of a "container" shape (thinner where the container is tiny)."""


class Manipulation(Struct):
    """Where to manipulate the object for an affordance, in the object's frame.

    obj_pose: the grasp (or contact) point; obj_R: its orientation; EE: the new end
    effector (tool tip) position when the object is held at obj_pose.
    """

    obj_pose: Vec3 = (0.0, 0.0, 0.0)
    obj_R: Mat3 = IDENTITY3
    EE: Vec3 = (0.0, 0.0, 0.0)


class Affordance(Struct):
    """The paper's (a, able, has, manipulation) tuple."""

    name: str
    able: bool = True
    has: bool = False
    manipulation: Manipulation = msgspec.field(default_factory=Manipulation)


class SceneObject(Struct):
    """An object of the scene. With no affordances it is a plain obstacle."""

    name: str
    pose: ObjectPose
    properties: Properties
    shape: Shape = "box"
    affordances: list[Affordance] = msgspec.field(default_factory=list)
    can_carry: bool | None = None
    pushable: bool | None = None
    """Whether a tool may push it along its support (None: any carryable object may be pushed)."""
    grip_width_m: float | None = None
    """How wide the fingers close on it (None: across its bounding box's narrower side). For a shape whose
    box is wider than where it is gripped: a hook's handle, whose tine widens its box."""


class Deadline(Struct):
    """A temporal constraint (the paper's future work): ``literal`` (goal syntax) must hold in some state
    the plan reaches within ``steps`` steps from the start, or within ``seconds`` of execution.

    An entry gives ``steps``, ``seconds`` or both (then both must be met).
    """

    literal: str
    steps: int | None = None
    seconds: float | None = None


class Constraints(Struct):
    """User constraints: can_carry overrides, (obj1, obj2) pairs given as man_disable facts, and deadlines."""

    can_carry: dict[str, bool] = msgspec.field(default_factory=dict)
    disable: list[tuple[str, str]] = msgspec.field(default_factory=list)
    within: list[Deadline] = msgspec.field(default_factory=list)


class Task(Struct):
    """Goal literals such as "has_liquid(bowl)" or "not is_robot_carrying", and constraints."""

    goal: list[str]
    constraints: Constraints = msgspec.field(default_factory=Constraints)


class SimFaults(Struct):
    """Failure modes of the simulated Stretch (section IV-C); all off by default."""

    align_error_rad: float = 0.0
    position_error_m: float = 0.0
    rotation_drift_m_per_rad: float = 0.0
    push_slip: float = 0.0
    """Push noise: the pushed object slides up to this fraction less than the tip pushes it (0..1)."""
    push_angle_error_rad: float = 0.0
    """Push noise: the pushed object slides up to this far off the push direction."""
    seed: int = 0


class Scene(Struct):
    """A whole scene file."""

    name: str
    robot: RobotSpec
    environment: Environment
    objects: list[SceneObject]
    task: Task
    sim: SimFaults = msgspec.field(default_factory=SimFaults)

    def object(self, name: str) -> SceneObject:
        """The object called ``name``; KeyError if the scene has none."""
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(name)

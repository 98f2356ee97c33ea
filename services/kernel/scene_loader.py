"""Loading and validating scene files: bad input stops here, with the field that is wrong.

Types, missing and unknown fields are checked by msgspec against
:mod:`services.kernel.scene`; this module adds the semantic checks a type
cannot express (rotations, sizes, names, goal literals, geometry, meshes) and
turns every failure into one :class:`SceneError` line such as
``scenes/x.json: $.objects[2].properties.mass: must be >= 0, got -1``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from services.kernel.errors import GoalError, SceneError
from services.kernel.goal import parse_goal
from services.kernel.scene import IDLE, MeshShape, Scene, SimFaults

NAME_RE = re.compile(r"^[a-z][a-z0-9_\-]*$")
"""Object and affordance names become PDDL symbols, which Fast Downward lower-cases."""

AFFORDANCE_RE = re.compile(r"^[a-z][a-z0-9_]*$")

ROTATION_TOL = 1e-6




def load_scene(path: str | Path) -> Scene:
    """Read, parse and validate a scene file; mesh paths are resolved relative to it."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SceneError(source, "", f"cannot read file: {exc.strerror or exc}") from None
    try:
        scene = msgspec.json.decode(raw, type=Scene)
    except msgspec.ValidationError as exc:  # a subclass of DecodeError: test it first
        raise _from_validation_error(source, exc) from None
    except msgspec.DecodeError as exc:
        raise SceneError(source, "", _describe_json_error(raw, str(exc))) from None
    validate_scene(scene, source=source, base_dir=Path(path).resolve().parent)
    return scene


def checked_scene(scene: Scene, source: str, *, task: bool = True) -> Scene:
    """A scene that arrived typed (in a bus message), checked like a file; mesh paths must be absolute.

    task False checks everything but the task: the motion planner is given the live scene,
    from which objects that left the world are gone though the task may still name them.
    """
    if task:
        validate_scene(scene, source=source, base_dir=Path.cwd())
    else:
        validate_geometry(scene, source=source, base_dir=Path.cwd())
    return scene


def scene_from_dict(data: Any, source: str = "<scene>", base_dir: str | Path | None = None) -> Scene:
    """Validate a scene given as plain data (e.g. from a bus message); base_dir resolves mesh paths."""
    try:
        scene = msgspec.convert(data, Scene)
    except msgspec.ValidationError as exc:
        raise _from_validation_error(source, exc) from None
    validate_scene(scene, source=source, base_dir=Path(base_dir) if base_dir else Path.cwd())
    return scene


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The scene as plain JSON-compatible data (to edit it as a file would be edited)."""
    return msgspec.to_builtins(scene)


def derive_can_carry(scene: Scene) -> dict[str, bool]:
    """Whether the robot can carry each object, by object name.

    Physical rule first (mass within payload, its grip width, else its narrow side, fits the open gripper),
    then the object's own ``can_carry``, then the task's constraint overrides it,
    so a user can always forbid (or allow) an object whatever its properties say.
    """
    robot = scene.robot
    result: dict[str, bool] = {}
    for obj in scene.objects:
        props = obj.properties
        grip = min(props.width, props.length) if obj.grip_width_m is None else obj.grip_width_m
        carry = props.mass <= robot.max_payload_kg and grip <= robot.gripper_max_aperture_m
        if obj.can_carry is not None:
            carry = obj.can_carry
        result[obj.name] = carry
    for name, value in scene.task.constraints.can_carry.items():
        result[name] = value
    return dict(sorted(result.items()))


# --- semantic checks ----------------------------------------------------------


def validate_scene(scene: Scene, *, source: str, base_dir: Path) -> None:
    """Semantic checks a type cannot express; raises the first SceneError found."""
    validate_geometry(scene, source=source, base_dir=base_dir)
    _check_task(scene, source)


FAULT_LIMITS: dict[str, tuple[float, float]] = {
    "align_error_rad": (0.0, math.pi), "position_error_m": (0.0, 1.0), "rotation_drift_m_per_rad": (0.0, 1.0),
    "push_slip": (0.0, 1.0), "push_angle_error_rad": (0.0, math.pi / 4),
}
"""The range of each simulated failure mode (a slip is a fraction of the push; the angle is capped where a
push would no longer be one)."""


def check_faults(faults: SimFaults, source: str, where: str = "$.sim") -> None:
    """A SimFaults (a scene's ``sim`` section or a --faults file) with every field in its range."""
    for name, (lo, hi) in FAULT_LIMITS.items():
        value = getattr(faults, name)
        if not lo <= value <= hi:
            raise SceneError(source, f"{where}.{name}", f"must be in {lo:g}..{hi:g}, got {value:g}")


def validate_geometry(scene: Scene, *, source: str, base_dir: Path) -> None:
    """The checks of everything but the task: numbers, robot, environment, objects, meshes."""
    _check_finite(msgspec.to_builtins(scene), "$", source)
    check_faults(scene.sim, source)
    robot = scene.robot
    if robot.max_payload_kg <= 0:
        raise SceneError(source, "$.robot.max_payload_kg", f"must be > 0, got {robot.max_payload_kg:g}")
    if robot.gripper_max_aperture_m <= 0:
        raise SceneError(
            source, "$.robot.gripper_max_aperture_m", f"must be > 0, got {robot.gripper_max_aperture_m:g}"
        )
    if robot.speed_profile is not None:
        for name, value in msgspec.structs.asdict(robot.speed_profile).items():
            if value is not None and value <= 0:
                raise SceneError(source, f"$.robot.speed_profile.{name}", f"must be > 0, got {value:g}")
    _check_environment(scene, source)
    _check_objects(scene, source, base_dir)


def _check_environment(scene: Scene, source: str) -> None:
    from shapely.geometry import LinearRing, Point, Polygon

    env = scene.environment
    points = env.boundary
    if len(points) < 3:
        raise SceneError(source, "$.environment.boundary", f"needs at least 3 points, got {len(points)}")
    ring = LinearRing(points)
    if not ring.is_simple or Polygon(points).area <= 0:
        raise SceneError(source, "$.environment.boundary", "polygon is not simple (edges cross or touch)")
    alley = env.alley
    if alley.min_clearance_m < 0 or alley.max_clearance_m <= alley.min_clearance_m:
        raise SceneError(
            source,
            "$.environment.alley",
            f"need 0 <= min_clearance_m < max_clearance_m, got {alley.min_clearance_m:g}, "
            f"{alley.max_clearance_m:g}",
        )
    pose = scene.robot.pose
    if not Polygon(points).covers(Point(pose.x, pose.y)):
        raise SceneError(
            source, "$.robot.pose", f"({pose.x:g}, {pose.y:g}) is outside the environment boundary"
        )


def _check_objects(scene: Scene, source: str, base_dir: Path) -> None:
    seen: dict[str, int] = {}
    for i, obj in enumerate(scene.objects):
        where = f"$.objects[{i}]"
        if not NAME_RE.match(obj.name):
            raise SceneError(
                source,
                f"{where}.name",
                f"{obj.name!r} must be lower-case letters, digits, '_' or '-' starting with a letter",
            )
        if obj.name == IDLE:
            raise SceneError(source, f"{where}.name", f"{IDLE!r} is reserved for the robot's start")
        if obj.name in seen:
            first = seen[obj.name]
            what = f"duplicate object name {obj.name!r} (also $.objects[{first}])"
            raise SceneError(source, f"{where}.name", what)
        seen[obj.name] = i
        props = obj.properties
        for field in ("length", "width", "height"):
            value = getattr(props, field)
            if value <= 0:
                raise SceneError(source, f"{where}.properties.{field}", f"must be > 0, got {value:g}")
        if props.mass < 0:
            raise SceneError(source, f"{where}.properties.mass", f"must be >= 0, got {props.mass:g}")
        if obj.grip_width_m is not None and obj.grip_width_m <= 0:
            raise SceneError(source, f"{where}.grip_width_m", f"must be > 0, got {obj.grip_width_m:g}")
        if isinstance(obj.shape, MeshShape):
            obj.shape = MeshShape(mesh=_check_mesh(obj.shape.mesh, base_dir, source, f"{where}.shape.mesh"))
        for k, aff in enumerate(obj.affordances):
            apath = f"{where}.affordances[{k}]"
            if not AFFORDANCE_RE.match(aff.name):
                raise SceneError(
                    source,
                    f"{apath}.name",
                    f"{aff.name!r} must be lower-case letters, digits or '_' starting with a letter",
                )
            _check_rotation(aff.manipulation.obj_R, source, f"{apath}.manipulation.obj_R")


def _check_rotation(matrix: Any, source: str, field_path: str) -> None:
    r = np.asarray(matrix, dtype=float)
    err = float(np.max(np.abs(r @ r.T - np.eye(3))))
    if err > ROTATION_TOL:
        raise SceneError(source, field_path, f"not a rotation: R R^T differs from I by {err:.3g}")
    det = float(np.linalg.det(r))
    if abs(det - 1.0) > ROTATION_TOL:
        raise SceneError(source, field_path, f"not a rotation: determinant is {det:.6g}, must be +1")


def _check_mesh(mesh: str, base_dir: Path, source: str, field_path: str) -> str:
    import trimesh

    path = Path(mesh)
    if not path.is_absolute():
        path = (base_dir / path).resolve()
    if not path.is_file():
        raise SceneError(source, field_path, f"mesh file {str(path)!r} does not exist")
    try:
        loaded = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise SceneError(source, field_path, f"mesh file {str(path)!r} is unreadable: {exc}") from None
    if getattr(loaded, "vertices", None) is None or len(loaded.vertices) == 0:
        raise SceneError(source, field_path, f"mesh file {str(path)!r} has no vertices")
    return str(path)


def _check_task(scene: Scene, source: str) -> None:
    names = {obj.name for obj in scene.objects}
    known = names | {IDLE}
    if not scene.task.goal:
        raise SceneError(source, "$.task.goal", "must list at least one goal literal")
    for i, text in enumerate(scene.task.goal):
        _check_literal(text, f"$.task.goal[{i}]", source, known)
    constraints = scene.task.constraints
    for i, deadline in enumerate(constraints.within):
        where = f"$.task.constraints.within[{i}]"
        _check_literal(deadline.literal, f"{where}.literal", source, known)
        if deadline.steps is None and deadline.seconds is None:
            raise SceneError(source, where, "give steps (N >= 1) or seconds (T > 0), or both")
        if deadline.steps is not None and deadline.steps < 1:
            raise SceneError(source, f"{where}.steps", f"must be >= 1, got {deadline.steps}")
        if deadline.seconds is not None and not deadline.seconds > 0:
            raise SceneError(source, f"{where}.seconds", f"must be > 0, got {deadline.seconds:g}")
    for name in constraints.can_carry:
        if name not in names:
            raise SceneError(source, f"$.task.constraints.can_carry.{name}", f"unknown object {name!r}")
    for i, pair in enumerate(constraints.disable):
        for j, name in enumerate(pair):
            if name not in known:
                raise SceneError(source, f"$.task.constraints.disable[{i}][{j}]", f"unknown object {name!r}")


def _check_literal(text: str, where: str, source: str, known: set[str]) -> None:
    """A literal in the goal language that names only objects of the scene (or locations)."""
    try:
        literal = parse_goal(text)
    except GoalError as exc:
        raise SceneError(source, where, f"{text!r}: {exc}") from None
    for arg in literal.args:
        if arg not in known and not re.fullmatch(r"loc[1-9][0-9]*", arg):
            raise SceneError(source, where, f"{text!r} names unknown object {arg!r}")


def _check_finite(value: Any, where: str, source: str) -> None:
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SceneError(source, where, f"must be a finite number, got {value}")
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_finite(item, f"{where}.{key}", source)
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _check_finite(item, f"{where}[{i}]", source)


# --- msgspec errors into one line -------------------------------------------------


def _from_validation_error(source: str, exc: msgspec.ValidationError) -> SceneError:
    text = str(exc)
    match = re.search(r" - at `(\$[^`]*)`$", text)
    if match:
        what = text[: match.start()]
        if what == "Number out of range":
            what = "number out of range (must be a finite number)"
        return SceneError(source, match.group(1), what)
    if text == "Number out of range":
        return SceneError(source, "", "a number is out of range (must be finite)")
    return SceneError(source, "$", text)


def _describe_json_error(raw: bytes, message: str) -> str:
    match = re.search(r"\(byte (\d+)\)", message)
    if not match:
        return f"invalid JSON: {message}"
    offset = int(match.group(1))
    before = raw[:offset]
    line = before.count(b"\n") + 1
    column = offset - (before.rfind(b"\n") + 1) + 1
    what = message[: match.start()].strip()
    return f"line {line} column {column}: invalid JSON: {what}"

"""What the episode view draws, as plain geometry: object shapes, the Stretch's parts, plan paths.

No Rerun here, so the shapes are tested as numbers. Frames: an object's local
frame has its origin at the centre of its bottom face (the scene's convention);
the robot's frame is ``base_link`` (x forward, y left, z up, the arm extends
along -y). The Stretch's dimensions come from :mod:`services.motion.stretch`
when it is present (the one place for them), otherwise from the defaults below.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from services.bus import messages as m
from services.scene.model import SceneObject

Vec3 = tuple[float, float, float]
Rgba = tuple[int, int, int, int]

WALL_THICKNESS_M = 0.01
BASE_HEIGHT_M = 0.18
MAST_TOP_M = 1.35


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in some local frame: centre and half sizes (m)."""

    center: Vec3
    half_size: Vec3


def box_from_bounds(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float]) -> Box:
    """The box spanning the given (min, max) bounds on each axis."""
    return Box(center=((x[0] + x[1]) / 2, (y[0] + y[1]) / 2, (z[0] + z[1]) / 2),
               half_size=(abs(x[1] - x[0]) / 2, abs(y[1] - y[0]) / 2, abs(z[1] - z[0]) / 2))


def object_boxes(obj: SceneObject) -> list[Box]:
    """A box object as one box; a container open at the top: a bottom and four walls."""
    hx, hy, h = obj.properties.length / 2, obj.properties.width / 2, obj.properties.height
    if obj.shape != "container":
        return [Box((0.0, 0.0, h / 2), (hx, hy, h / 2))]
    t = min(WALL_THICKNESS_M, hx / 5, hy / 5, h / 5)
    return [
        box_from_bounds((-hx, hx), (-hy, hy), (0.0, t)),            # bottom
        box_from_bounds((-hx, -hx + t), (-hy, hy), (0.0, h)),       # wall at -x
        box_from_bounds((hx - t, hx), (-hy, hy), (0.0, h)),         # wall at +x
        box_from_bounds((-hx, hx), (-hy, -hy + t), (0.0, h)),       # wall at -y
        box_from_bounds((-hx, hx), (hy - t, hy), (0.0, h)),         # wall at +y
    ]


def rpy_quaternion(rpy: Vec3) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of roll/pitch/yaw, extrinsic xyz as the scene (and URDF) use."""
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    return (float(x), float(y), float(z), float(w))


def yaw_quaternion(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by theta about +z."""
    return (0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2))


@dataclass(frozen=True)
class StretchDims:
    """The numbers of the Stretch the view needs (base frame, metres)."""

    footprint_x: tuple[float, float] = (-0.279, 0.045)
    footprint_y: tuple[float, float] = (-0.170, 0.170)
    tube_x: tuple[float, float] = (-0.134, -0.075)
    tube_z_offset: tuple[float, float] = (0.165, 0.225)
    tube_front_y: float = 0.172
    tube_back_y: float = 0.10
    gripper_box_x: tuple[float, float] = (-0.066, 0.019)
    gripper_box_y: tuple[float, float] = (0.128, 0.366)
    gripper_box_z_offset: tuple[float, float] = (0.008, 0.164)
    gripper_offset_x: float = -0.021
    gripper_retracted_y: float = 0.350
    gripper_z_offset: float = 0.026


def stretch_dims() -> StretchDims:
    """The dimensions from services.motion.stretch if it is importable, else the defaults."""
    try:
        from services.motion import stretch as s
    except ImportError:
        return StretchDims()
    d = StretchDims()
    return StretchDims(
        footprint_x=getattr(s, "BASE_FOOTPRINT_X_M", d.footprint_x),
        footprint_y=getattr(s, "BASE_FOOTPRINT_Y_M", d.footprint_y),
        tube_x=getattr(s, "ARM_TUBE_X_M", d.tube_x),
        tube_z_offset=getattr(s, "ARM_TUBE_Z_OFFSET_M", d.tube_z_offset),
        tube_front_y=getattr(s, "ARM_TUBE_FRONT_Y_M", d.tube_front_y),
        tube_back_y=getattr(s, "ARM_TUBE_BACK_Y_M", d.tube_back_y),
        gripper_box_x=getattr(s, "GRIPPER_BOX_X_M", d.gripper_box_x),
        gripper_box_y=getattr(s, "GRIPPER_BOX_Y_M", d.gripper_box_y),
        gripper_box_z_offset=getattr(s, "GRIPPER_BOX_Z_OFFSET_M", d.gripper_box_z_offset),
        gripper_offset_x=getattr(s, "GRIPPER_OFFSET_X_M", d.gripper_offset_x),
        gripper_retracted_y=getattr(s, "GRIPPER_RETRACTED_Y_M", d.gripper_retracted_y),
        gripper_z_offset=getattr(s, "GRIPPER_Z_OFFSET_M", d.gripper_z_offset),
    )


def robot_static_boxes(d: StretchDims) -> dict[str, Box]:
    """Parts fixed to the base frame: the base and the mast."""
    mast_x = (d.tube_x[0] - 0.04, d.tube_x[1] + 0.01)
    return {
        "base": box_from_bounds(d.footprint_x, d.footprint_y, (0.0, BASE_HEIGHT_M)),
        "mast": box_from_bounds(mast_x, (-0.06, 0.04), (BASE_HEIGHT_M, MAST_TOP_M)),
    }


def lift_boxes(d: StretchDims, extension_m: float) -> dict[str, Box]:
    """Parts that ride the lift, in the lift frame (base frame raised by the lift height).

    carriage: the block around the mast; arm: the telescoping tube out to the extension;
    gripper: wrist, gripper and fingers at the end of the arm.
    """
    z0, z1 = d.tube_z_offset
    ext = max(0.0, extension_m)
    return {
        "carriage": box_from_bounds((d.tube_x[0] - 0.05, d.tube_x[1] + 0.02), (-0.08, 0.06),
                                    (z0 - 0.04, z1 + 0.04)),
        "arm": box_from_bounds(d.tube_x, (-(d.tube_front_y + ext), -d.tube_back_y), (z0, z1)),
        "gripper": box_from_bounds(d.gripper_box_x,
                                   (-(d.gripper_box_y[1] + ext), -(d.gripper_box_y[0] + ext)),
                                   d.gripper_box_z_offset),
    }


def gripper_point(d: StretchDims, base: m.BaseState, lift_m: float, extension_m: float) -> Vec3:
    """World position of the grasp centre for a base pose, lift and extension."""
    local = np.array([d.gripper_offset_x, -(d.gripper_retracted_y + extension_m),
                      lift_m + d.gripper_z_offset])
    c, s = math.cos(base.theta), math.sin(base.theta)
    x = base.x + c * local[0] - s * local[1]
    y = base.y + s * local[0] + c * local[1]
    return (float(x), float(y), float(local[2]))


@dataclass(frozen=True)
class StepStrips:
    """What one plan step draws: its base path and the gripper's waypoints, in world coordinates.

    ``pre_arm`` are the arm moves made at the base pose before the base drives, ``arm`` those at
    the end of the base path; they are separate strips, as joining them would draw a gripper line
    straight across the room that the gripper never travels.
    """

    step: str
    base: list[Vec3]
    pre_arm: list[Vec3]
    arm: list[Vec3]


def step_strips(motions: Iterable[m.StepMotion], start: m.BaseState, d: StretchDims) -> list[StepStrips]:
    """The strips of each step, the base pose carried from step to step as the bridge executes them."""
    out: list[StepStrips] = []
    base = start
    for motion in motions:
        traj = motion.trajectory
        base_pts = [(float(x), float(y), 0.01) for x, y, _ in traj.base]
        pre_arm = [gripper_point(d, base, z, ext) for z, ext in traj.pre_arm]
        if traj.base:
            x, y, theta = traj.base[-1]
            base = m.BaseState(x, y, theta)
        arm = [gripper_point(d, base, z, ext) for z, ext in traj.arm]
        out.append(StepStrips(motion.step, base_pts, pre_arm, arm))
    return out


def step_paths(motions: Iterable[m.StepMotion], start: m.BaseState, d: StretchDims
               ) -> list[tuple[str, list[Vec3], list[Vec3]]]:
    """(step, base path points, gripper path points) of each step, the base carried from step to step.

    The gripper path runs through the pre-drive arm moves (at the base before it drives),
    then the arm moves at the end of the base path, in the order the bridge executes them.
    """
    return [(s.step, s.base, s.pre_arm + s.arm) for s in step_strips(motions, start, d)]


_FACT = re.compile(r"^has_(\w+)\((\w+)\)$")


def filled_affordances(facts: Iterable[str]) -> dict[str, list[str]]:
    """Object name -> sorted affordances it has, from facts like "has_liquid(bowl)"."""
    out: dict[str, set[str]] = {}
    for fact in facts:
        match = _FACT.match(fact.replace(" ", ""))
        if match:
            out.setdefault(match.group(2), set()).add(match.group(1))
    return {name: sorted(affs) for name, affs in sorted(out.items())}


_PALETTE: dict[str, Rgba] = {
    "liquid": (196, 112, 36, 255),
    "water": (60, 140, 230, 255),
    "powder": (235, 225, 200, 255),
    "sugar": (250, 250, 250, 255),
}
OBSTACLE: Rgba = (150, 150, 150, 255)
TOOL: Rgba = (120, 170, 210, 255)
HELD: Rgba = (240, 200, 40, 255)
CONTENT_FILL = 0.6  # a filled container is drawn filled to this fraction of its height
CONTAINER_ALPHA = 150

ROBOT_COLORS: dict[str, Rgba] = {  # light enough to stand out on the viewer's dark background
    "base": (75, 85, 110, 255),
    "mast": (150, 155, 170, 255),
    "carriage": (175, 180, 195, 255),
    "arm": (205, 210, 220, 255),
    "gripper": (230, 90, 200, 255),  # the colour of the gripper waypoints it follows
}


def affordance_color(name: str) -> Rgba:
    """The colour of a content ("liquid": soup brown); a stable made-up one for others."""
    if name in _PALETTE:
        return _PALETTE[name]
    hue = (sum(map(ord, name)) * 37) % 255
    return (hue, 255 - hue, 140, 255)


def object_color(obj: SceneObject, filled: list[str], held: bool) -> Rgba:
    """The colour of an object's own shape.

    A container keeps its colour, with see-through walls, and shows its content as a box inside
    (:func:`content_box`); any other object takes the colour of what it holds, so a ladle of
    soup is soup-coloured even while it is carried. Otherwise yellow when held, blue for tools,
    grey for obstacles.
    """
    if filled and obj.shape != "container":
        return affordance_color(filled[0])
    color = HELD if held else TOOL if obj.affordances else OBSTACLE
    if obj.shape == "container":  # see-through walls: the content shows from any side
        return (*color[:3], CONTAINER_ALPHA)
    return color


def content_box(obj: SceneObject) -> Box | None:
    """The content of a filled container: a box inside its walls (None for other shapes)."""
    if obj.shape != "container":
        return None
    walls = object_boxes(obj)
    bottom, wall = walls[0], walls[1]
    t = bottom.half_size[2] * 2
    hx, hy, h = obj.properties.length / 2 - t, obj.properties.width / 2 - t, wall.half_size[2] * 2
    return box_from_bounds((-hx, hx), (-hy, hy), (t, max(t, CONTENT_FILL * h)))

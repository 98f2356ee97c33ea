"""What the episode view draws, as plain geometry: object shapes, the Stretch's parts, plan paths.

No Rerun here, so the shapes are tested as numbers. Frames: an object's local
frame has its origin at the centre of its bottom face (the scene's convention);
the robot's frame is ``base_link`` (x forward, y left, z up, the arm extends
along -y). The Stretch's dimensions come from :mod:`services.kernel.stretch`, the
one model every service uses.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.scene import CONTAINER_WALL_M, SceneObject

Vec3 = tuple[float, float, float]
Rgba = tuple[int, int, int, int]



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
    t = min(CONTAINER_WALL_M, hx / 5, hy / 5, h / 5)
    return [
        box_from_bounds((-hx, hx), (-hy, hy), (0.0, t)),            # bottom
        box_from_bounds((-hx, -hx + t), (-hy, hy), (0.0, h)),       # wall at -x
        box_from_bounds((hx - t, hx), (-hy, hy), (0.0, h)),         # wall at +x
        box_from_bounds((-hx, hx), (-hy, -hy + t), (0.0, h)),       # wall at -y
        box_from_bounds((-hx, hx), (hy - t, hy), (0.0, h)),         # wall at +y
    ]


def robot_static_boxes() -> dict[str, Box]:
    """Parts fixed to the base frame: the base and the mast."""
    mast_x = (st.ARM_TUBE_X_M[0] - 0.04, st.ARM_TUBE_X_M[1] + 0.01)
    return {
        "base": box_from_bounds(st.BASE_FOOTPRINT_X_M, st.BASE_FOOTPRINT_Y_M, (0.0, st.BASE_HEIGHT_M)),
        "mast": box_from_bounds(mast_x, (-0.06, 0.04), (st.BASE_HEIGHT_M, st.MAST_TOP_M)),
    }


def lift_boxes(extension_m: float, aperture_m: float = st.GRIPPER_MAX_M) -> dict[str, Box]:
    """Parts that ride the lift, in the lift frame (base frame raised by the lift height).

    carriage: the block around the mast; arm: the telescoping tube out to the extension; wrist: the
    wrist mount at its end; gripper: the gripper with its fingers closed; fingers: the fingers open to
    ``aperture_m`` (the planner's boxes).
    """
    z0, z1 = st.ARM_TUBE_Z_OFFSET_M
    tube_x = st.ARM_TUBE_X_M
    ext = max(0.0, extension_m)
    boxes = {"carriage": box_from_bounds((tube_x[0] - 0.05, tube_x[1] + 0.02), (-0.08, 0.06),
                                         (z0 - 0.04, z1 + 0.04))}
    for part in st.arm_parts(aperture_m):
        far, near = part.y
        boxes[part.name] = box_from_bounds(
            part.x, (-(far + ext), -st.ARM_TUBE_BACK_Y_M if near is None else -(near + ext)), part.z)
    return boxes


def gripper_point(base: m.BaseState, lift_m: float, extension_m: float) -> Vec3:
    """World position of the grasp centre for a base pose, lift and extension."""
    x, y, z = st.gripper_position(base, lift_m, extension_m)
    return (float(x), float(y), float(z))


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


def step_strips(motions: Iterable[m.StepMotion], start: m.BaseState) -> list[StepStrips]:
    """The strips of each step, the base pose carried from step to step as the bridge executes them."""
    out: list[StepStrips] = []
    base = start
    for motion in motions:
        traj = motion.trajectory
        base_pts = [(float(x), float(y), 0.01) for x, y, _ in traj.base]
        pre_arm = [gripper_point(base, z, ext) for z, ext in traj.pre_arm]
        if traj.base:
            x, y, theta = traj.base[-1]
            base = m.BaseState(x, y, theta)
        arm = [gripper_point(base, z, ext) for z, ext in traj.arm]
        out.append(StepStrips(motion.step, base_pts, pre_arm, arm))
    return out


def step_paths(motions: Iterable[m.StepMotion], start: m.BaseState) -> list[tuple[str, list[Vec3], list[Vec3]]]:
    """(step, base path points, gripper path points) of each step, the base carried from step to step.

    The gripper path runs through the pre-drive arm moves (at the base before it drives),
    then the arm moves at the end of the base path, in the order the bridge executes them.
    """
    return [(s.step, s.base, s.pre_arm + s.arm) for s in step_strips(motions, start)]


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
    "wrist": (205, 210, 220, 255),
    "gripper": (230, 90, 200, 255),  # the colour of the gripper waypoints it follows
    "fingers": (230, 90, 200, 255),
}
COLLISION: Rgba = (235, 40, 40, 255)
"""A link in collision, the contact points and the collision lane of the timeline."""
COLLISION_RGBA32 = (COLLISION[0] << 24) | (COLLISION[1] << 16) | (COLLISION[2] << 8) | COLLISION[3]
"""The same colour as Rerun stores it (0xRRGGBBAA)."""

_LINK_PARTS = {  # the URDF links (services.kernel.stretch_urdf) by the part colour they take
    "base": ("base_link", "link_left_wheel", "link_right_wheel", "laser"),
    "mast": ("link_mast", "link_head", "link_head_pan", "link_head_tilt"),
    "carriage": ("link_lift",),
    "arm": ("link_arm_l4", "link_arm_l3", "link_arm_l2", "link_arm_l1", "link_arm_l0"),
}


def link_color(link: str) -> Rgba:
    """The colour of a URDF link: its part's (base, mast, carriage, arm), the gripper's otherwise."""
    for part, links in _LINK_PARTS.items():
        if link in links:
            return ROBOT_COLORS[part]
    return ROBOT_COLORS["gripper"]


def mat3(pose: np.ndarray) -> list[list[float]]:
    """The rotation of a 4x4 pose as nested lists (what a Rerun 3x3 matrix takes)."""
    return [[float(v) for v in row] for row in pose[:3, :3]]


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

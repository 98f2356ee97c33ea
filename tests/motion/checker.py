"""An independent check of a planned trajectory: dense configurations, exact box overlap by separating axes.

Written apart from the planner on purpose: no FCL, no swept volumes, no bloat. It
replays the trajectory in 5 mm steps (pre_arm at the start pose, then the arm at the end
pose), places the arm tube, the wrist mount, the gripper, its fingers (as open as the step has them)
and the held object (as oriented boxes: a mesh as one box per connected piece, from trimesh, not from
the planner's geometry) and tests each against every obstacle slab with the separating axis theorem.
The exemptions are the primitives' contract (see services.motion.primitives), not the
planner's code: the target while the gripper closes around it, the destination for the
held tool (its tip is tested as a point instead), the released object while the fingers
rise off it, the 2 cm lift-off after a grasp, and a push's object while the tool pushes it (on the
way back it is an obstacle where the reply says the push left it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.scene import MeshShape, Scene, SceneObject

STEP_M = 0.005
WALL_M = 0.01


@dataclass
class OBB:
    centre: np.ndarray
    axes: np.ndarray  # columns are the box axes
    half: np.ndarray

    def __post_init__(self) -> None:
        # the quick reject's inputs, as floats: most pairs are far apart, and numpy on 3-vectors cost several
        # times the arithmetic (the fast tier's motion and reference tests took 26 s on one core, now 12 s)
        self.extent = tuple((np.abs(self.axes) @ self.half).tolist())  # world AABB half sizes
        self.point = tuple(np.asarray(self.centre, dtype=float).tolist())


def overlap(a: OBB, b: OBB, eps: float = 1e-9) -> bool:
    """Separating axis test for two oriented boxes (touching counts as apart)."""
    # world AABBs apart: a quick reject (the same float operations numpy did, one axis at a time)
    for ac, bc, ea, eb in zip(a.point, b.point, a.extent, b.extent, strict=True):
        if abs(bc - ac) > ea + eb - eps:
            return False
    axes = [a.axes[:, i] for i in range(3)] + [b.axes[:, j] for j in range(3)]
    for i in range(3):
        for j in range(3):
            c = np.cross(a.axes[:, i], b.axes[:, j])
            n = np.linalg.norm(c)
            if n > 1e-9:
                axes.append(c / n)
    t = b.centre - a.centre
    for axis in axes:
        ra = np.sum(a.half * np.abs(a.axes.T @ axis))
        rb = np.sum(b.half * np.abs(b.axes.T @ axis))
        if abs(t @ axis) > ra + rb - eps:
            return False
    return True


def object_frame(scene: Scene, world: m.MotionWorld, name: str) -> np.ndarray:
    tf = np.eye(4)
    for o in world.objects:
        if o.name == name:
            tf[:3, :3] = Rotation.from_quat(o.pose.orientation).as_matrix()
            tf[:3, 3] = o.pose.position
            return tf
    obj = scene.object(name)
    tf[:3, :3] = Rotation.from_euler("xyz", obj.pose.rpy).as_matrix()
    tf[:3, 3] = obj.pose.position
    return tf


def solid_boxes(obj: SceneObject) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """An object's solid parts as (centre, size) boxes in its frame: a container's bottom and four walls, a
    mesh's connected pieces (each its bounding box: a hook's handle and tine), else its box."""
    length, width, height = obj.properties.length, obj.properties.width, obj.properties.height
    if isinstance(obj.shape, MeshShape):
        import trimesh

        pieces = trimesh.load(obj.shape.mesh, force="mesh").split(only_watertight=False)
        out = []
        for piece in pieces:
            lo, hi = piece.bounds
            out.append((tuple((lo + hi) / 2), tuple(hi - lo)))
        return out
    if obj.shape == "container":
        t = min(WALL_M, length / 4, width / 4, height / 2)
        parts = [
            ((0, 0, t / 2), (length, width, t)),
            ((length / 2 - t / 2, 0, height / 2), (t, width, height)),
            ((-length / 2 + t / 2, 0, height / 2), (t, width, height)),
            ((0, width / 2 - t / 2, height / 2), (length - 2 * t, t, height)),
            ((0, -width / 2 + t / 2, height / 2), (length - 2 * t, t, height)),
        ]
    else:
        parts = [((0, 0, height / 2), (length, width, height))]
    return parts


def slabs(scene: Scene, world: m.MotionWorld, name: str) -> list[OBB]:
    """An object's solid parts as OBBs in the world."""
    tf = object_frame(scene, world, name)
    return [OBB(tf[:3, :3] @ np.array(c) + tf[:3, 3], tf[:3, :3].copy(), np.array(s) / 2)
            for c, s in solid_boxes(scene.object(name))]


def inside_solid(scene: Scene, world: m.MotionWorld, name: str, point: np.ndarray) -> bool:
    for box in slabs(scene, world, name):
        local = box.axes.T @ (point - box.centre)
        if np.all(np.abs(local) < box.half - 1e-9):
            return True
    return False


def base_matrix(base: m.BaseState) -> np.ndarray:
    c, s = math.cos(base.theta), math.sin(base.theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def robot_boxes(base: m.BaseState, z: float, d: float, aperture: float = st.GRIPPER_MAX_M) -> list[OBB]:
    """Arm tube, wrist mount, gripper and fingers boxes (unbloated, the fingers open to ``aperture``) from
    the Stretch model's dimensions."""
    rot = base_matrix(base)
    out = []
    for xs, ys, zs in (
        (
            st.ARM_TUBE_X_M,
            (-(st.ARM_TUBE_FRONT_Y_M + d), -st.ARM_TUBE_BACK_Y_M),
            (z + st.ARM_TUBE_Z_OFFSET_M[0], z + st.ARM_TUBE_Z_OFFSET_M[1]),
        ),
        (
            st.WRIST_BOX_X_M,
            (-(st.WRIST_BOX_Y_M[1] + d), -(st.WRIST_BOX_Y_M[0] + d)),
            (z + st.WRIST_BOX_Z_OFFSET_M[0], z + st.WRIST_BOX_Z_OFFSET_M[1]),
        ),
        (
            st.GRIPPER_BOX_X_M,
            (-(st.GRIPPER_BOX_Y_M[1] + d), -(st.GRIPPER_BOX_Y_M[0] + d)),
            (z + st.GRIPPER_BOX_Z_OFFSET_M[0], z + st.GRIPPER_BOX_Z_OFFSET_M[1]),
        ),
        (
            st.fingers_box_x(aperture),
            (-(st.FINGERS_BOX_Y_M[1] + d), -(st.FINGERS_BOX_Y_M[0] + d)),
            (z + st.FINGERS_BOX_Z_OFFSET_M[0], z + st.FINGERS_BOX_Z_OFFSET_M[1]),
        ),
    ):
        centre_b = np.array([sum(xs) / 2, sum(ys) / 2, sum(zs) / 2])
        half = np.array([xs[1] - xs[0], ys[1] - ys[0], zs[1] - zs[0]]) / 2
        out.append(OBB(rot @ centre_b + np.array([base.x, base.y, 0.0]), rot, half))
    return out


def gripper_world(base: m.BaseState, z: float, d: float) -> np.ndarray:
    return base_matrix(base) @ st.gripper_in_base(z, d) + np.array([base.x, base.y, 0.0])


def densify(start: tuple[float, float], waypoints: list) -> list[tuple[int, float, float]]:
    """(segment index, z, d) every STEP_M along the waypoint segments."""
    out = [(0, start[0], start[1])]
    prev = start
    for k, (z, d) in enumerate(waypoints):
        n = max(1, math.ceil(max(abs(z - prev[0]), abs(d - prev[1])) / STEP_M))
        for i in range(1, n + 1):
            out.append((k, prev[0] + (z - prev[0]) * i / n, prev[1] + (d - prev[1]) * i / n))
        prev = (z, d)
    return out


def check_reply(reply: m.MotionReply) -> list[str]:
    """Problems with a feasible reply's trajectory (empty list: collision-free and within limits)."""
    req = reply.request
    assert req is not None and reply.feasible
    scene = req.world.scene
    world = req.world
    traj = reply.trajectory
    kind, *args = str(req.step).split()  # this checker reads the step text on its own
    problems = []
    for z, d in [*traj.pre_arm, *traj.arm]:
        if not (
            st.LIFT_MIN_M - 1e-6 <= z <= st.LIFT_MAX_M + 1e-6
            and st.ARM_MIN_M - 1e-6 <= d <= st.ARM_MAX_M + 1e-6
        ):
            problems.append(f"waypoint {(z, d)} outside the joint limits")
    # the fingers' aperture while the arm and base move: a gripper that moves first is at its commanded
    # aperture throughout; one that moves last has been at both
    if traj.gripper_m is not None and traj.gripper_first:
        aperture = traj.gripper_m
    else:
        aperture = max(world.arm.gripper_m, traj.gripper_m or 0.0)
    held = world.held  # what moves with the gripper during this step
    if kind == "grip":
        held = args[0]
    elif kind == "ungrip":
        held = None  # released first: it stays where it is, an obstacle once the fingers are off it
    names = sorted(o.name for o in scene.objects)
    obstacles = {n: slabs(scene, world, n) for n in names if n != held}
    held_obbs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (centre, axes, half) in the base frame
    grip0 = gripper_world(world.robot, world.arm.lift_m, world.arm.extension_m)
    if held is not None:
        tf = object_frame(scene, world, held)
        rot_b = base_matrix(world.robot).T
        held_obbs = [(rot_b @ (tf[:3, :3] @ np.array(c) + tf[:3, 3] - grip0), rot_b @ tf[:3, :3], np.array(size) / 2)
                     for c, size in solid_boxes(scene.object(held))]
    # a push slides its object with the tool: while the arm pushes (the step's last but one segment) the tool
    # meets it; on the way back (the last) the object is where the push left it
    pushed_after = None
    if kind == "push":
        moved = {o.name: o.pose for o in reply.moved}
        assert args[2] in moved, "a push reply says where its object ends"
        after = m.MotionWorld(scene=world.scene, robot=world.robot, arm=world.arm, held=world.held,
                              held_loc=world.held_loc,
                              objects=[o for o in world.objects if o.name != args[2]]
                              + [m.ObjectState(name=args[2], pose=moved[args[2]])])
        pushed_after = slabs(scene, after, args[2])
    tip_b = None
    if held is not None and world.held == held and world.held_loc is not None:
        obj = scene.object(world.held)
        man = obj.affordances[world.held_loc - 1].manipulation
        tf = object_frame(scene, world, world.held)
        tip_w = tf[:3, :3] @ (np.array(man.obj_pose) + np.array(man.EE)) + tf[:3, 3]
        tip_b = base_matrix(world.robot).T @ (tip_w - grip0)

    start_tip_container = None
    if kind == "grip":
        obj = scene.object(args[0])
        tf = object_frame(scene, world, args[0])
        centre = tf[:3, :3] @ np.array([0, 0, obj.properties.height / 2]) + tf[:3, 3]
        for n in names:
            if (
                n != args[0]
                and scene.object(n).shape == "container"
                and inside_or_above_floor(scene, world, n, centre)
            ):
                start_tip_container = n
                break
    if tip_b is not None:
        tip_w0 = grip0 + base_matrix(world.robot) @ tip_b
        for n in names:
            if (
                n != held
                and scene.object(n).shape == "container"
                and inside_or_above_floor(scene, world, n, tip_w0)
            ):
                start_tip_container = n

    def check_phase(base: m.BaseState, start: tuple[float, float], waypoints: list, phase: str) -> None:
        if not waypoints:
            return  # the start configuration is the previous step's end, checked there
        last = len(waypoints) - 1
        for seg, z, d in densify(start, waypoints):
            if kind == "grip" and phase == "arm" and seg == 0 and z < start[0] + 0.02 - 1e-9:
                continue  # lift-off
            exempt_robot, exempt_tool = set(), set()
            if kind == "gofromto" and phase == "arm" and seg == last:
                exempt_robot.add(args[2])
            if kind == "ungrip" and phase == "arm" and seg == 0:
                exempt_robot.add(args[0])
            if kind == "move" and phase == "arm" and seg == last:
                exempt_tool.add(args[2])
            pushing = kind == "push" and phase == "arm" and seg >= last - 1
            if pushing:
                exempt_robot.add(args[2])
                exempt_tool.add(args[2])
            rising_out = (phase == "pre" and seg == 0) or (kind == "grip" and seg == 0)
            if start_tip_container and (rising_out or kind.startswith(("do_", "cease_"))):
                exempt_tool.add(start_tip_container)  # rising out of / holding still in the container
            rb = robot_boxes(base, z, d, aperture)
            grip = gripper_world(base, z, d)
            rot = base_matrix(base)
            tools = [OBB(grip + rot @ c, rot @ axes, half) for c, axes, half in held_obbs]
            checked = list(obstacles.items())
            if pushing and seg == last and pushed_after is not None:
                checked.append((f"{args[2]} (where the push left it)", pushed_after))
            for name, parts in checked:
                for part in parts:
                    if name not in exempt_robot and any(overlap(b, part) for b in rb):
                        problems.append(f"{phase} seg {seg} z={z:.3f} d={d:.3f}: arm overlaps {name}")
                        return
                    if name not in exempt_tool and any(overlap(t, part) for t in tools):
                        problems.append(f"{phase} seg {seg} z={z:.3f} d={d:.3f}: held object overlaps {name}")
                        return
                if name in exempt_tool and tip_b is not None and not pushing:  # a push's tip moves its object
                    tip = grip + base_matrix(base) @ tip_b
                    if inside_solid(scene, world, name, tip):
                        problems.append(f"{phase} seg {seg}: tool tip inside {name}'s walls")
                        return

    start = (world.arm.lift_m, world.arm.extension_m)
    check_phase(world.robot, start, list(traj.pre_arm), "pre")
    arm_start = traj.pre_arm[-1] if traj.pre_arm else start
    end = reply.end_robot
    assert end is not None
    check_phase(end, arm_start, list(traj.arm), "arm")
    # the base drives with the arm tucked at its pre_arm height: at each waypoint it turns in place to face
    # it, drives straight, then turns to the waypoint's heading (the robot bridge's controller): on the
    # planner's paths that is the heading it drove in, but for the last waypoint and for a waypoint where
    # the base already stands it is a turn in place (the short way, as the controller turns)
    drive_cfg = traj.pre_arm[-1] if traj.pre_arm else start
    poses = []

    def turn(x: float, y: float, heading: float, want: float) -> float:
        delta = math.atan2(math.sin(want - heading), math.cos(want - heading))
        n = max(1, math.ceil(abs(delta) / math.radians(2)))
        poses.extend(m.BaseState(x, y, heading + delta * i / n) for i in range(n + 1))
        return want

    if traj.base:
        x, y, heading = traj.base[0]
        for qx, qy, qtheta in traj.base[1:]:
            length = math.hypot(qx - x, qy - y)
            if length > 1e-9:
                heading = turn(x, y, heading, math.atan2(qy - y, qx - x))
                n = max(1, math.ceil(length / 0.01))
                poses += [m.BaseState(x + (qx - x) * i / n, y + (qy - y) * i / n, heading) for i in range(n + 1)]
            x, y = qx, qy
            heading = turn(x, y, heading, qtheta)
    for pose in poses:
        grip = gripper_world(pose, *drive_cfg)
        rot = base_matrix(pose)
        tools = [OBB(grip + rot @ c, rot @ axes, half) for c, axes, half in held_obbs]
        rb = robot_boxes(pose, *drive_cfg, aperture)
        for name, parts in obstacles.items():
            for part in parts:
                if any(overlap(b, part) for b in rb) or any(overlap(t, part) for t in tools):
                    problems.append(f"driving at ({pose.x:.2f}, {pose.y:.2f}, {pose.theta:.2f}) hits {name}")
                    return problems
    # the base itself: its disc keeps off every footprint along the path
    for (x0, y0, _), (x1, y1, _) in zip(traj.base, traj.base[1:], strict=False):
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / 0.02))
        for i in range(n + 1):
            x, y = x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n
            for name, parts in obstacles.items():
                for part in parts:
                    disc = OBB(
                        np.array([x, y, part.centre[2]]),
                        np.eye(3),
                        np.array([st.BASE_RADIUS_M * 0.7, st.BASE_RADIUS_M * 0.7, 1e-3]),
                    )
                    if overlap(disc, part):
                        problems.append(f"base at ({x:.2f}, {y:.2f}) overlaps {name}")
                        return problems
    return problems


def inside_or_above_floor(scene: Scene, world: m.MotionWorld, name: str, point: np.ndarray) -> bool:
    """Is the point within the container's outer box (its cavity included)?"""
    obj = scene.object(name)
    tf = object_frame(scene, world, name)
    local = tf[:3, :3].T @ (point - tf[:3, 3])
    p = obj.properties
    return abs(local[0]) <= p.length / 2 and abs(local[1]) <= p.width / 2 and 0 <= local[2] <= p.height

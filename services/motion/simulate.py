"""The world after a planned step: what the feasibility check chains from one step to the next.

The paper's feasibility check runs every step "in a simulated fashion where we keep track
of the location and state as every action completes". ``apply_motion`` is that
bookkeeping for the geometric state: the robot ends where the reply says, a grip makes
the object held, an ungrip leaves it where it is, and a held object moves rigidly with
the gripper. Symbolic effects (has_liquid ...) are the planner's business.
"""

from __future__ import annotations

import msgspec
import numpy as np
from scipy.spatial.transform import Rotation

from services.bus.messages import MotionReply, MotionWorld, ObjectState, Pose
from services.motion import stretch as st
from services.motion.geometry import parse_location, transform_from_object_pose, transform_from_pose
from services.scene.model import Scene


def _base_matrix(base) -> np.ndarray:
    out = np.eye(4)
    c, s = np.cos(base.theta), np.sin(base.theta)
    out[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    out[:3, 3] = (base.x, base.y, 0.0)
    return out


def _gripper_frame(base, lift_m: float, extension_m: float) -> np.ndarray:
    """World transform of a frame at the gripper point, oriented like the base (the wrist is locked)."""
    local = np.eye(4)
    local[:3, 3] = st.gripper_in_base(lift_m, extension_m)
    return _base_matrix(base) @ local


def _object_transform(world: MotionWorld, name: str) -> np.ndarray | None:
    for obj in world.objects:
        if obj.name == name:
            return transform_from_pose(obj.pose)
    try:
        scene = msgspec.convert(world.scene, Scene)
        return transform_from_object_pose(scene.object(name).pose)
    except (msgspec.ValidationError, KeyError):
        return None


def apply_motion(world: MotionWorld, reply: MotionReply) -> MotionWorld:
    """The world snapshot after ``reply``'s step (unchanged if the step was infeasible)."""
    if not reply.feasible or reply.end_robot is None or reply.end_arm is None:
        return world
    tokens = reply.step.split()
    held, held_loc = world.held, world.held_loc
    if tokens and tokens[0] == "grip" and len(tokens) == 3:
        held, held_loc = tokens[1], parse_location(tokens[2])
    elif tokens and tokens[0] == "ungrip":
        held, held_loc = None, None
    objects = list(world.objects)
    if held is not None:
        tf = _object_transform(world, held)
        if tf is not None:
            start = _gripper_frame(world.robot, world.arm.lift_m, world.arm.extension_m)
            end = _gripper_frame(reply.end_robot, reply.end_arm.lift_m, reply.end_arm.extension_m)
            new_tf = end @ np.linalg.inv(start) @ tf
            pose = Pose(
                position=tuple(float(v) for v in new_tf[:3, 3]),  # type: ignore[arg-type]
                orientation=tuple(float(v) for v in Rotation.from_matrix(new_tf[:3, :3]).as_quat()),
            )
            objects = [o for o in objects if o.name != held] + [ObjectState(name=held, pose=pose)]
            objects.sort(key=lambda o: o.name)
    return MotionWorld(
        scene=world.scene,
        robot=reply.end_robot,
        arm=reply.end_arm,
        objects=objects,
        held=held,
        held_loc=held_loc,
    )


def initial_world(scene_dict: dict, scene: Scene) -> MotionWorld:
    """The snapshot at the start of an episode: the scene's robot pose and object poses, arm tucked."""
    from services.bus.messages import ArmState, BaseState

    objects = []
    for obj in sorted(scene.objects, key=lambda o: o.name):
        tf = transform_from_object_pose(obj.pose)
        objects.append(
            ObjectState(
                name=obj.name,
                pose=Pose(
                    position=tuple(float(v) for v in tf[:3, 3]),  # type: ignore[arg-type]
                    orientation=tuple(float(v) for v in Rotation.from_matrix(tf[:3, :3]).as_quat()),
                ),
            )
        )
    return MotionWorld(
        scene=scene_dict,
        robot=BaseState(scene.robot.pose.x, scene.robot.pose.y, scene.robot.pose.theta),
        arm=ArmState(lift_m=0.2, extension_m=0.0, gripper_m=st.GRIPPER_MAX_M),
        objects=objects,
    )

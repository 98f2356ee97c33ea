"""The world carried forward step by step while a plan is checked in "simulate" mode.

Each plan step is checked from the state the previous steps leave behind:
the base and arm where the previous motion ended, the held object moving
rigidly with the gripper (its pose kept relative to the gripper frame from the
moment it is gripped), a released object staying where the arm left it, and
the symbolic facts (location, held object, has-facts) updated like the PDDL
effects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from services.kernel.messages import ArmState, BaseState, MotionReply, MotionWorld, ObjectState, Pose
from services.kernel.pose import QuatRotation, scene_pose
from services.kernel.scene import Scene
from services.kernel.step import Step, loc_index
from services.kernel.stretch import gripper_position
from services.planner.symbolic_state import SymbolicState, initial_state


def _gripper_frame(base: BaseState, arm: ArmState) -> tuple[np.ndarray, QuatRotation]:
    """Gripper frame: origin at the gripper point, oriented like the base (the wrist is locked)."""
    point = np.asarray(gripper_position(base, arm.lift_m, arm.extension_m), dtype=float)
    return point, QuatRotation.from_yaw(base.theta)


@dataclass
class SimState:
    """Robot, arm, object poses, grasp offset and symbolic state after the steps applied so far."""

    symbolic: SymbolicState
    robot: BaseState
    arm: ArmState
    poses: dict[str, Pose]
    grasp_position: tuple[float, float, float] | None = None
    grasp_rotation: tuple[float, float, float, float] | None = None
    near: str | None = None
    history: list[Step] = field(default_factory=list)

    @classmethod
    def initial(cls, scene: Scene, state: SymbolicState | None = None) -> SimState:
        """The scene's start: robot at its pose, arm at defaults, objects where the file puts them."""
        poses = {obj.name: scene_pose(obj.pose) for obj in scene.objects}
        robot = BaseState(scene.robot.pose.x, scene.robot.pose.y, scene.robot.pose.theta)
        sim = cls(symbolic=(state or initial_state(scene)).copy(), robot=robot, arm=ArmState(), poses=poses)
        if sim.symbolic.held is not None:
            sim._attach(sim.symbolic.held)
        return sim

    @classmethod
    def from_motion_world(cls, world: MotionWorld, state: SymbolicState) -> SimState:
        """Start from a live snapshot (replanning): its robot, arm and object poses, held object attached.

        An object the snapshot does not list is where the scene puts it (MotionWorld's rule).
        """
        poses = {obj.name: scene_pose(obj.pose) for obj in world.scene.objects}
        poses.update({o.name: o.pose for o in world.objects})
        sim = cls(symbolic=state.copy(), robot=world.robot, arm=world.arm, poses=poses)
        if sim.symbolic.held is not None and sim.symbolic.held in poses:
            sim._attach(sim.symbolic.held)
        return sim

    @classmethod
    def from_world(cls, world: MotionWorld) -> SimState:
        """Start from a snapshot alone: what it holds is all the symbolic state the geometry needs."""
        held_loc = f"loc{world.held_loc}" if world.held is not None and world.held_loc is not None else None
        return cls.from_motion_world(world, SymbolicState(held=world.held, held_loc=held_loc))

    def copy(self) -> SimState:
        """An independent copy (poses are immutable values, dicts and lists copied)."""
        return SimState(
            symbolic=self.symbolic.copy(),
            robot=self.robot,
            arm=self.arm,
            poses=dict(self.poses),
            grasp_position=self.grasp_position,
            grasp_rotation=self.grasp_rotation,
            near=self.near,
            history=list(self.history),
        )

    def apply(self, step: Step, reply: MotionReply | None = None) -> None:
        """Advance by one step, using the motion reply's end state (None: symbolic only)."""
        held = self.symbolic.held
        if step.kind == "grip":
            held = step.subject
            self._attach(held)
        if reply is not None:
            if reply.end_robot is not None:
                self.robot = reply.end_robot
            if reply.end_arm is not None:
                self.arm = reply.end_arm
            for moved in reply.moved:  # what a push slid
                self.poses[moved.name] = moved.pose
        if step.kind == "ungrip":
            self.grasp_position = self.grasp_rotation = None
        elif held is not None:
            self._carry(held)
        if step.kind in ("gofromto", "move"):
            self.near = step.target
        self.symbolic = self.symbolic.apply(step)
        self.history.append(step)

    def _attach(self, obj: str) -> None:
        """Fix the object's pose relative to the gripper as it is now."""
        origin, rot = _gripper_frame(self.robot, self.arm)
        pose = self.poses[obj]
        rel_pos = rot.inv().apply(np.asarray(pose.position) - origin)
        rel_rot = rot.inv() * QuatRotation.from_quat(pose.orientation)
        self.grasp_position = tuple(float(v) for v in rel_pos)
        self.grasp_rotation = tuple(float(v) for v in rel_rot.as_quat())

    def _carry(self, obj: str) -> None:
        """Move the held object with the gripper to the current robot/arm state."""
        if self.grasp_position is None or self.grasp_rotation is None:
            return
        origin, rot = _gripper_frame(self.robot, self.arm)
        position = origin + rot.apply(np.asarray(self.grasp_position))
        orientation = (rot * QuatRotation.from_quat(self.grasp_rotation)).as_quat()
        self.poses[obj] = Pose(position=tuple(float(v) for v in position),
                               orientation=tuple(float(v) for v in orientation))

    def to_motion_world(self, scene: Scene) -> MotionWorld:
        """The self-contained snapshot a MotionRequest carries."""
        held = self.symbolic.held
        held_loc = loc_index(self.symbolic.held_loc) if held and self.symbolic.held_loc else None
        objects = [ObjectState(name=n, pose=self.poses[n]) for n in sorted(self.poses)]
        return MotionWorld(scene=scene, robot=self.robot, arm=self.arm, objects=objects,
                           held=held, held_loc=held_loc)

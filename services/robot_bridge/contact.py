"""Contact in the simulator: at every tick the Stretch's URDF links and the held object against every body.

The simulated Stretch (sim_backend.py) calls :meth:`ContactMonitor.check` after each
integration tick. The check uses the robot's own geometry (services.kernel:
convex hulls of the URDF meshes), not the motion planner's box model, so the
simulator judges the planner instead of agreeing with it by construction. What the
check reports and no rule of services.kernel.allowed_contacts allows is a
collision: the robot stops, the running command fails with "collision: <link>
with <object>", and the bridge publishes a tamp/sim/collision message.

A collision is reported when it starts, not at every tick it lasts: a robot that
stopped inside an obstacle may back out of it, but one that goes on pushing into it
(deeper by ``DEEPER_M``) collides again. The scene's bodies become FCL solids once;
a body whose pose did not change (the same Frame object) costs nothing per tick,
and a tick where neither the robot nor any body moved is not checked at all.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from services.kernel import messages as m
from services.kernel.allowed_contacts import Roles, collisions, handled_object, pushed_object
from services.kernel.robot_contacts import Overlap, RobotContacts
from services.kernel.scene import MeshShape, Scene, SceneObject
from services.kernel.solids import Solid, box_solid, mesh_solid
from services.kernel.stretch_urdf import StretchUrdf, stretch_model

if TYPE_CHECKING:
    from services.kernel.pose import Frame
    from services.robot_bridge.world import Body, SimWorld

DEEPER_M = 0.005
"""A persisting contact that gets this much deeper is a new collision (the robot pushes on)."""


def scene_solid(obj: SceneObject) -> Solid:
    """The solid of a scene object in its own frame (box, open-top container or mesh)."""
    size = (obj.properties.length, obj.properties.width, obj.properties.height)
    if isinstance(obj.shape, MeshShape):
        import trimesh

        mesh = trimesh.load(obj.shape.mesh, force="mesh")
        return mesh_solid(obj.name, size, np.asarray(mesh.vertices), np.asarray(mesh.faces))
    return box_solid(obj.name, size, container=obj.shape == "container")


def pose_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A 4x4 pose of a rotation and a translation."""
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = t
    return out


@dataclass(frozen=True)
class RobotPose:
    """What the contact check needs of the robot: base (x, y, theta), lift, extension, aperture."""

    base: tuple[float, float, float]
    lift_m: float
    extension_m: float
    gripper_m: float

    @classmethod
    def of(cls, base: m.BaseState, arm: m.ArmState) -> RobotPose:
        return cls((base.x, base.y, base.theta), arm.lift_m, arm.extension_m, arm.gripper_m)


class SceneContacts:
    """The contact check over a scene's bodies: poses in, the collisions (after the allowed rules) out."""

    def __init__(self, scene: Scene, model: StretchUrdf | None = None) -> None:
        self.solids = {obj.name: scene_solid(obj) for obj in scene.objects}
        self.check = RobotContacts(model or stretch_model(), list(self.solids.values()))

    def set_pose(self, name: str, pose: np.ndarray | None) -> None:
        self.check.set_pose(name, pose)

    def overlaps(self, robot: RobotPose, roles: Roles) -> list[Overlap]:
        """Every robot-against-world overlap for the poses set (allowed ones included)."""
        self.check.set_held(roles.held)
        return self.check.overlaps(robot.base, robot.lift_m, robot.extension_m, robot.gripper_m)

    def collisions(self, robot: RobotPose, roles: Roles) -> list[Overlap]:
        """The overlaps that no allowed contact covers."""
        return collisions(self.overlaps(robot, roles), roles, self.solids)


class ContactMonitor:
    """The simulator's per-tick check, reporting each collision once when it starts (or deepens)."""

    def __init__(self, scene: Scene, model: StretchUrdf | None = None) -> None:
        self.contacts = SceneContacts(scene, model)
        self._frames: dict[str, Frame | None] = {}
        self._last: tuple | None = None
        self._touching: dict[tuple[str, str], float] = {}
        self._colliding = False
        self.checks = 0

    @property
    def colliding(self) -> bool:
        """Whether the robot was in collision at the last check (it stopped against something)."""
        return self._colliding

    def check(self, robot: RobotPose, bodies: Mapping[str, Body], roles: Roles) -> list[Overlap]:
        """New collisions at this tick. ``bodies``: name -> world.Body (frame, present).

        Every overlap, allowed or not, sets the baseline of its pair: a contact that began
        allowed (fingers around an object whose grip then failed) is not a new collision when
        the rule stops covering it, only when it gets deeper.
        """
        changed = False
        for name, body in bodies.items():
            frame = body.frame if body.present else None
            if self._frames.get(name, False) is frame:
                continue
            self._frames[name] = frame
            self.contacts.set_pose(name, None if frame is None else pose_matrix(frame.R, frame.t))
            changed = True
        state = (robot, roles.held, roles.handling, roles.pushing)
        if not changed and state == self._last:
            return []
        self._last = state
        self.checks += 1
        overlaps = self.contacts.overlaps(robot, roles)
        faults = {(o.part, o.object) for o in collisions(overlaps, roles, self.contacts.solids)}
        self._colliding = bool(faults)
        new, touching = [], {}
        for o in overlaps:
            key = (o.part, o.object)
            baseline = self._touching.get(key)
            if key in faults and (baseline is None or o.depth_m > baseline + DEEPER_M):
                new.append(o)
                baseline = o.depth_m
            touching[key] = o.depth_m if baseline is None else baseline
        self._touching = touching
        return new


def collision_reason(overlap: Overlap) -> str:
    """The failure reason of the command a collision stopped."""
    return f"collision: {overlap.part} with {overlap.object}"


def collision_message(overlap: Overlap, base: m.BaseState, arm: m.ArmState, command_id: str) -> m.Collision:
    """The tamp/sim/collision message of a collision."""
    return m.Collision(link=overlap.link, object=overlap.object, depth_m=round(overlap.depth_m, 6),
                       position=tuple(round(v, 6) for v in overlap.position), base=base, arm=arm,
                       held=overlap.held, command_id=command_id)


def sim_roles(world: SimWorld, command: m.RobotCommand | None) -> Roles:
    """The roles of the simulated world under the command that moved the robot this tick."""
    held = world.grasp.name if world.grasp is not None else None
    handling = handled_object(command.kind, command.object, held) if command is not None else None
    pushing = pushed_object(command.step, command.object) if command is not None else None
    return Roles(held=held, handling=handling, tip=world.tip_point(), pushing=pushing)

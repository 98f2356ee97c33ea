"""The simulated world's objects: poses, what they have, what the gripper holds, and gravity.

Plain state and geometry, no controllers and no bus: the simulated Stretch moves the
gripper, this module answers where things are and what an affordance step did.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

from services.kernel import messages as m
from services.kernel.contents import initial_has
from services.kernel.pose import Frame
from services.kernel.scene import Manipulation, Scene, SceneObject

CONTAINER_FLOOR_M = 0.0
"""Thickness of a container's floor: a released object rests this far above its bottom face."""
DO_RADIUS_M = 0.05
"""For a non-container sender the tool tip must be this close to its manipulation point."""
REST_TOLERANCE_M = 0.02
"""A surface up to this far above an object's bottom still catches it (it was resting on it)."""


def footprint(obj: SceneObject, frame: Frame) -> Polygon:
    """The object's bounding box seen from above (length along its x, width along its y)."""
    hl, hw = obj.properties.length / 2.0, obj.properties.width / 2.0
    corners = [frame.apply((sx * hl, sy * hw, 0.0))[:2] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return Polygon(corners)


def inside_footprint(obj: SceneObject, frame: Frame, point: np.ndarray) -> bool:
    """Whether a world point lies over the object's footprint (boundary included)."""
    return bool(footprint(obj, frame).buffer(1e-9).covers(shapely.Point(float(point[0]), float(point[1]))))


@dataclass
class Body:
    """One object of the world: its scene entry, where it is, what it has, whether it exists."""

    spec: SceneObject
    frame: Frame
    has: set[str] = field(default_factory=set)
    present: bool = True

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def is_container(self) -> bool:
        return self.spec.shape == "container"

    def bottom_z(self) -> float:
        return float(self.frame.t[2])

    def top_z(self) -> float:
        return self.bottom_z() + self.spec.properties.height


@dataclass
class Grasp:
    """What the gripper holds: the object, its grasp location (from 1) and its pose in the gripper frame."""

    name: str
    loc: int
    in_gripper: Frame


def manipulation(obj: SceneObject, loc: int | None) -> Manipulation:
    """The manipulation of grasp location ``loc`` (affordance index from 1); the origin if it has none."""
    if not obj.affordances:
        return Manipulation()
    index = (loc or 1) - 1
    if not 0 <= index < len(obj.affordances):
        raise IndexError(f"{obj.name} has no grasp location {loc} (it has 1..{len(obj.affordances)})")
    return obj.affordances[index].manipulation


class SimWorld:
    """All bodies of a scene plus the grasp, with the operations the simulated robot needs."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        has = initial_has(scene)
        self.bodies: dict[str, Body] = {
            obj.name: Body(spec=obj, frame=Frame.from_object_pose(obj.pose), has=set(has.get(obj.name, set())))
            for obj in sorted(scene.objects, key=lambda o: o.name)
        }
        self.grasp: Grasp | None = None

    # -- queries ------------------------------------------------------------

    def present(self, name: str) -> bool:
        body = self.bodies.get(name)
        return body is not None and body.present

    def grasp_point(self, name: str, loc: int | None) -> np.ndarray:
        """World position of grasp location ``loc`` of an object: T_world_obj * obj_pose."""
        body = self.bodies[name]
        return body.frame.apply(manipulation(body.spec, loc).obj_pose)

    def grasp_miss_m(self, name: str, loc: int | None, gripper: np.ndarray) -> float:
        """How far the gripper point is from where it can close on grasp location ``loc``.

        The fingers hold an object anywhere over its height above the grasp point (the
        motion planner raises grasps off the table so the fingertips clear it), so the
        distance is to the vertical segment from the grasp point up to the object's top.
        """
        point = self.grasp_point(name, loc)
        top = max(float(point[2]), self.bodies[name].top_z())
        closest = np.array([point[0], point[1], min(max(float(gripper[2]), float(point[2])), top)])
        return float(np.linalg.norm(gripper - closest))

    def tip_point(self) -> np.ndarray | None:
        """World position of the held tool's tip, T_world_obj * (obj_pose + EE), or None if empty."""
        if self.grasp is None:
            return None
        body = self.bodies[self.grasp.name]
        man = manipulation(body.spec, self.grasp.loc)
        return body.frame.apply(np.add(man.obj_pose, man.EE))

    # -- the grasp ------------------------------------------------------------

    def attach(self, name: str, loc: int | None, gripper: Frame) -> None:
        """Hold an object: it keeps the pose relative to the gripper frame it has now."""
        in_gripper = gripper.inverse().compose(self.bodies[name].frame)
        self.grasp = Grasp(name=name, loc=loc or 1, in_gripper=in_gripper)

    def follow(self, gripper: Frame) -> None:
        """Move the held object rigidly with the gripper."""
        if self.grasp is not None:
            self.bodies[self.grasp.name].frame = gripper.compose(self.grasp.in_gripper)

    def release(self) -> str | None:
        """Let go of the held object, which falls onto the surface below it; returns its name."""
        if self.grasp is None:
            return None
        name = self.grasp.name
        self.grasp = None
        self.drop(name)
        return name

    def forget_grasp_of(self, name: str) -> bool:
        """The held object was taken away (teleported, removed): the gripper is empty now."""
        if self.grasp is not None and self.grasp.name == name:
            self.grasp = None
            return True
        return False

    # -- gravity --------------------------------------------------------------

    def surface_below(self, name: str) -> float:
        """Height an object comes to rest at: the highest surface under its origin, else the floor.

        A box offers its top, a container the inside of its bottom; only surfaces not
        above the object's bottom (within REST_TOLERANCE_M) can catch it.
        """
        body = self.bodies[name]
        point = body.frame.t
        best = 0.0
        for other in self.bodies.values():
            if other.name == name or not other.present:
                continue
            if not inside_footprint(other.spec, other.frame, point):
                continue
            surface = other.bottom_z() + CONTAINER_FLOOR_M if other.is_container else other.top_z()
            if surface <= body.bottom_z() + REST_TOLERANCE_M and surface > best:
                best = surface
        return best

    def drop(self, name: str) -> None:
        """Put an object down on the surface below it."""
        body = self.bodies[name]
        t = body.frame.t.copy()
        t[2] = self.surface_below(name)
        body.frame = Frame(body.frame.R, t)

    # -- affordance effects ---------------------------------------------------

    def tip_in_sender(self, tip: np.ndarray, sender: Body, affordance: str) -> str | None:
        """None if the tip is inside the sender's volume, else why not."""
        if sender.is_container:
            inside = inside_footprint(sender.spec, sender.frame, tip)
            if inside and sender.bottom_z() <= tip[2] <= sender.top_z():
                return None
            return f"tool tip {_fmt(tip)} is not inside {sender.name}"
        locs = [a.manipulation for a in sender.spec.affordances if a.name == affordance]
        target = sender.frame.apply(locs[0].obj_pose if locs else (0.0, 0.0, 0.0))
        distance = float(np.linalg.norm(tip - target))
        if distance <= DO_RADIUS_M:
            return None
        return (f"tool tip {_fmt(tip)} is {distance:.3f} m from {sender.name}'s {affordance} point "
                f"(within {DO_RADIUS_M} m needed)")

    def apply_effect(self, effect: dict[str, str]) -> str | None:
        """Apply a do/cease affordance effect if the held tool's tip is in place; None or why not.

        do: the receiver gains the affordance, the sender keeps it (a pot of soup is a source).
        cease: the receiver gains it and the sender loses it.
        """
        kind, aff = effect.get("kind", ""), effect.get("affordance", "")
        receiver = self.bodies.get(effect.get("receiver", ""))
        sender = self.bodies.get(effect.get("sender", ""))
        if kind not in ("do", "cease") or not aff or receiver is None or sender is None:
            return f"effect {effect} is not a do/cease effect on known objects"
        tip = self.tip_point()
        if tip is None:
            return f"{kind}_{aff} needs a held tool but the gripper is empty"
        if aff not in sender.has:
            return f"{sender.name} does not have {aff}"
        if kind == "do":
            reason = self.tip_in_sender(tip, sender, aff)
            if reason:
                return f"do_{aff}: {reason}"
            receiver.has.add(aff)
            return None
        if not (inside_footprint(receiver.spec, receiver.frame, tip) and tip[2] >= receiver.bottom_z()):
            return f"cease_{aff}: tool tip {_fmt(tip)} is not over {receiver.name}"
        receiver.has.add(aff)
        sender.has.discard(aff)
        return None

    # -- ground truth ---------------------------------------------------------

    def truth_bodies(self) -> list[m.TruthBody]:
        """Every body's pose, sorted affordances it has, and presence (sorted by name)."""
        return [m.TruthBody(name=b.name, pose=b.frame.pose(), has=sorted(b.has), present=b.present)
                for b in self.bodies.values()]


def _fmt(point: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in point) + ")"

"""The simulated world's objects: poses, what they have, what the gripper holds, and gravity.

Plain state and geometry, no controllers and no bus: the simulated Stretch moves the
gripper, this module answers where things are, what an affordance step did and what a
push moved (the push model: push_model.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon

from services.kernel import messages as m
from services.kernel.contents import initial_has
from services.kernel.pose import Frame
from services.kernel.push import PUSH_TIP_RADIUS_M
from services.kernel.scene import Manipulation, Scene, SceneObject
from services.robot_bridge.push_model import (
    Pushed,
    PushRun,
    polygon_distance,
    push_distance,
    push_length_m,
    slide_off_shift,
)

CONTAINER_FLOOR_M = 0.0
"""Thickness of a container's floor: a released object rests this far above its bottom face."""
DO_RADIUS_M = 0.05
"""For a non-container sender the tool tip must be this close to its manipulation point."""
REST_TOLERANCE_M = 0.02
"""A surface up to this far above an object's bottom still catches it (it was resting on it)."""
OVERLAP_AREA_M2 = 1e-9
"""Footprints sharing less area than this only touch: a pushed body may slide along a neighbour."""


def footprint(obj: SceneObject, frame: Frame) -> Polygon:
    """The object's bounding box seen from above (length along its x, width along its y)."""
    return Polygon(footprint_corners(obj, frame))


def footprint_corners(obj: SceneObject, frame: Frame) -> np.ndarray:
    """The corners (4, 2) of the footprint: (-x, -y), (+x, -y), (+x, +y), (-x, +y) of the object's frame."""
    hl, hw = obj.properties.length / 2.0, obj.properties.width / 2.0
    local = [(sx * hl, sy * hw, 0.0) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return frame.apply(local)[:, :2]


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

    def tip_in_gripper(self) -> np.ndarray | None:
        """The held tool's tip in the gripper frame (where it is for any gripper pose), or None if empty."""
        if self.grasp is None:
            return None
        man = manipulation(self.bodies[self.grasp.name].spec, self.grasp.loc)
        return self.grasp.in_gripper.apply(np.add(man.obj_pose, man.EE))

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

    def surface_below(self, name: str, at: np.ndarray | None = None) -> float:
        """Height an object comes to rest at: the highest surface under its origin, else the floor.

        A box offers its top, a container the inside of its bottom; only surfaces not
        above the object's bottom (within REST_TOLERANCE_M) can catch it. ``at``: the
        object's origin were it there (where a push would put it), else where it is.
        """
        body = self.bodies[name]
        point = body.frame.t if at is None else np.asarray(at, dtype=float)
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

    # -- pushing --------------------------------------------------------------

    def push(self, name: str, tip_before: np.ndarray, tip_after: np.ndarray,
             run: PushRun | None = None) -> Pushed | None:
        """Slide body ``name`` as the held tool's tip moves from ``tip_before`` to ``tip_after`` (one tick).

        The tip (a vertical cylinder of PUSH_TIP_RADIUS_M) pushes when it is at the body's
        height, ends the tick overlapping its footprint, and moved closer to it. The body then
        translates along the tip's horizontal motion (turned by the run's noise angle), z and
        orientation unchanged, the least that keeps the tip out of it: it moves while the tip
        pushes and stops when the tip stops. A move that would overlap another body standing on
        its support (see :meth:`blocked_by`) is not made: the body stays put, the tool goes into
        it and the contact check reports that. Pushed past its support's edge it falls. ``run``
        carries one command's noise and progress (push_model.py); None: noise-free. Returns what
        moved, or None.
        """
        body = self.bodies.get(name)
        held = self.grasp.name if self.grasp is not None else None
        if body is None or not body.present or name == held:
            return None
        if not body.bottom_z() - 1e-9 <= float(tip_after[2]) <= body.top_z() + 1e-9:
            return None
        corners = footprint_corners(body.spec, body.frame)
        start, end = np.asarray(tip_before, dtype=float)[:2], np.asarray(tip_after, dtype=float)[:2]
        before, after = polygon_distance(corners, start), polygon_distance(corners, end)
        if after >= PUSH_TIP_RADIUS_M or after >= before - 1e-12:
            return None
        run = run if run is not None else PushRun()
        along = (end - start) / float(np.linalg.norm(end - start))
        left = np.array([-along[1], along[0]])
        velocity = along + np.tan(run.noise.angle_rad) * left
        step = push_distance(corners, end, velocity, PUSH_TIP_RADIUS_M)
        if run.length_m is None:
            length = push_length_m(run.tip_ends, start, along)
            gap = max(0.0, before - PUSH_TIP_RADIUS_M)
            run.length_m = None if length is None else max(0.0, length - gap)
        slid = self._slide_off(body, run, corners, end, along, velocity, step)
        if slid is not None:
            return slid
        delta = np.array([step * velocity[0], step * velocity[1], 0.0])
        frame = Frame(body.frame.R, body.frame.t + delta)
        if self.blocked_by(name, frame) is not None:
            return None
        body.frame = frame
        run.travelled_m += step
        fell = self.surface_below(name) < body.bottom_z() - REST_TOLERANCE_M
        if fell:
            self.drop(name)
        return Pushed(name=name, delta=delta, fell=fell)

    def _slide_off(self, body: Body, run: PushRun, corners: np.ndarray, tip: np.ndarray, along: np.ndarray,
                   velocity: np.ndarray, step: float) -> Pushed | None:
        """The slip of a noisy push: at (1 - slip) of the push's length the body leaves the tip's path.

        It is pushed on to exactly that distance, then moves sideways (to the side the noise
        angle points, left of the push when 0) until the tip's line passes beside it. None:
        no slip now, or the slide-off would hit another body or leave the support (it is then
        pushed normally and tried again next tick).
        """
        slip = run.noise.slip
        if slip <= 0.0 or run.slid_off or run.length_m is None:
            return None
        still = (1.0 - slip) * run.length_m - run.travelled_m
        if step < still:
            return None
        pushed = max(0.0, still)
        side = np.array([-along[1], along[0]]) * (1.0 if run.noise.angle_rad >= 0.0 else -1.0)
        shift = slide_off_shift(corners + pushed * velocity, tip, side, PUSH_TIP_RADIUS_M)
        moved = pushed * velocity + shift * side
        delta = np.array([moved[0], moved[1], 0.0])
        frame = Frame(body.frame.R, body.frame.t + delta)
        if self.blocked_by(body.name, frame) is not None:
            return None
        if self.surface_below(body.name, at=frame.t) < body.bottom_z() - REST_TOLERANCE_M:
            return None
        body.frame = frame
        run.travelled_m += pushed
        run.slid_off = True
        return Pushed(name=body.name, delta=delta, slid_off=True)

    def blocked_by(self, name: str, frame: Frame) -> str | None:
        """The body that body ``name`` moved to ``frame`` would go into (first by name), or None.

        It goes into another present body when their footprints overlap more than they do now
        (sliding along a neighbour it touches is fine) and the other stands on its support: its
        top is above the body's bottom (beyond REST_TOLERANCE_M: not the support itself, nor
        anything below) and its bottom below the body's top (not a shelf over it, nor what rests
        on it, which a push does not carry along). The held tool is the robot's, not the world's.
        """
        body = self.bodies[name]
        held = self.grasp.name if self.grasp is not None else None
        moved, now = footprint(body.spec, frame), footprint(body.spec, body.frame)
        for other in self.bodies.values():
            if other.name in (name, held) or not other.present:
                continue
            if other.top_z() <= body.bottom_z() + REST_TOLERANCE_M or other.bottom_z() >= body.top_z():
                continue
            there = footprint(other.spec, other.frame)
            if not moved.intersects(there):
                continue
            if moved.intersection(there).area > now.intersection(there).area + OVERLAP_AREA_M2:
                return other.name
        return None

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

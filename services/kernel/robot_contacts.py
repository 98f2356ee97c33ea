"""Which links of the Stretch (and what it holds) overlap which bodies of the world, with FCL.

Two FCL broad phases (DynamicAABBTreeCollisionManager): one of the world's bodies,
built once and updated only for a body whose pose changed, and one of the robot's
link hulls plus the held object, where only the links that moved are re-posed.
Colliding one manager with the other tests only robot-against-world pairs whose
bounding boxes meet. Before any of that, the bounding box of the whole robot (its
links' hull boxes, posed in one numpy product) is compared with the bodies' boxes:
a robot in free space costs that product and nothing in FCL.
Touching between two world bodies (a pot on its table) and between the robot and
what it holds are not checked here: the first is no robot contact, the second is
what holding means. Which of the reported overlaps are allowed is decided in
services.kernel.allowed_contacts, not here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import fcl
import numpy as np

from services.kernel.solids import Solid
from services.kernel.stretch_urdf import StretchUrdf, base_matrix, fcl_transform


@dataclass(frozen=True)
class Overlap:
    """One robot part inside one body.

    link: the URDF link, or the held object's name when ``held``; object: the body it
    overlaps; depth_m: penetration depth (FCL's, the deepest part pair); position: a
    world point of the contact.
    """

    link: str
    object: str
    depth_m: float
    position: tuple[float, float, float]
    held: bool = False

    @property
    def part(self) -> str:
        """How the robot part is named in reports: a link, or "<object> (held)"."""
        return f"{self.link} (held)" if self.held else self.link


@dataclass
class _Entry:
    """A body's FCL objects, the manager they are in (None: not registered, absent), its world box."""

    solid: Solid
    objects: list[fcl.CollisionObject]
    locals_: list[np.ndarray]
    where: str | None = None
    lo: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hi: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def update_box(self) -> None:
        vertices = self.solid.world_vertices()
        self.lo, self.hi = vertices.min(axis=0), vertices.max(axis=0)


def _box_corners(vertices: np.ndarray) -> np.ndarray:
    """The 8 corners of the axis-aligned box of vertices (in their frame)."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _geometries(solid: Solid) -> tuple[list[fcl.CollisionGeometry], list[np.ndarray]]:
    if solid.mesh_vertices is not None and solid.mesh_faces is not None:
        model = fcl.BVHModel()
        model.beginModel(len(solid.mesh_vertices), len(solid.mesh_faces))
        model.addSubModel(np.ascontiguousarray(solid.mesh_vertices), np.ascontiguousarray(solid.mesh_faces))
        model.endModel()
        return [model], [np.eye(4)]
    return [fcl.Box(*map(float, p.extents_m)) for p in solid.parts], [p.local for p in solid.parts]


class RobotContacts:
    """The contact check of one robot model against a set of bodies."""

    def __init__(self, model: StretchUrdf, solids: list[Solid]) -> None:
        self.model = model
        self._owner: dict[int, tuple[str, bool]] = {}  # id(geometry) -> (link or body name, is a body)
        self._links: dict[str, fcl.CollisionObject] = {}
        for link in model.links:
            geom = model.convex(link)
            self._owner[id(geom)] = (link, False)
            self._links[link] = fcl.CollisionObject(geom, fcl.Transform())
        index = {name: i for i, name in enumerate(model.pose_names)}
        self._link_rows = np.array([index[link] for link in model.links])
        self._corners = np.stack([_box_corners(model.hulls[link].vertices) for link in model.links])
        self._last_poses: np.ndarray | None = None
        self._local_box: tuple[np.ndarray, np.ndarray] | None = None
        self._boxes: tuple[np.ndarray, np.ndarray] | None = None
        self.robot = fcl.DynamicAABBTreeCollisionManager()
        self.robot.registerObjects(list(self._links.values()))
        self.robot.setup()
        self.world = fcl.DynamicAABBTreeCollisionManager()
        self.bodies: dict[str, _Entry] = {}
        for solid in sorted(solids, key=lambda s: s.name):
            geoms, locals_ = _geometries(solid)
            objects = []
            for geom, local in zip(geoms, locals_, strict=True):
                self._owner[id(geom)] = (solid.name, True)
                objects.append(fcl.CollisionObject(geom, fcl_transform(solid.pose @ local)))
            self.bodies[solid.name] = _Entry(solid, objects, locals_)
            self.bodies[solid.name].update_box()
        self._held: str | None = None
        for name in self.bodies:
            self._place(name, "world")
        self.world.setup()
        self._request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)

    # -- the world ----------------------------------------------------------------------------

    def _place(self, name: str, where: str | None) -> None:
        entry = self.bodies[name]
        if entry.where == where:
            return
        if entry.where is not None:
            manager = self.world if entry.where == "world" else self.robot
            for obj in entry.objects:
                manager.unregisterObject(obj)
        if where is not None:
            manager = self.world if where == "world" else self.robot
            for obj in entry.objects:
                manager.registerObject(obj)
        entry.where = where
        self._boxes = None

    def set_pose(self, name: str, pose: np.ndarray | None) -> None:
        """Move a body (None: it is gone); only a changed pose touches the broad phase."""
        entry = self.bodies[name]
        if pose is None:
            self._place(name, None)
            return
        if entry.where is None:
            self._place(name, "robot" if name == self._held else "world")
        elif np.array_equal(pose, entry.solid.pose):
            return
        entry.solid.pose = np.array(pose, dtype=float)
        entry.update_box()
        if entry.where == "world":
            self._boxes = None
        for obj, local in zip(entry.objects, entry.locals_, strict=True):
            obj.setTransform(fcl_transform(entry.solid.pose @ local))
        # the broad phase keeps each object's box from its last update: the held object moves with the
        # robot's manager, and without this it would be checked where it was gripped
        (self.world if entry.where == "world" else self.robot).update(entry.objects)

    def set_held(self, name: str | None) -> None:
        """The object in the gripper moves with the robot's parts (and is not checked against them)."""
        if name == self._held:
            return
        if self._held is not None and self.bodies[self._held].where is not None:
            self._place(self._held, "world")
            self.world.update(self.bodies[self._held].objects)
        self._held = name if name in self.bodies else None
        if self._held is not None and self.bodies[self._held].where is not None:
            self._place(self._held, "robot")

    # -- the check ----------------------------------------------------------------------------

    def _near_anything(self, base: np.ndarray, local: np.ndarray) -> bool:
        """Whether the box around the whole robot (and the held object) meets the box of any world body.

        The robot's box in its own frame depends on the joints only, so it is computed once per
        joint configuration (every tick of a drive shares it); per tick, 8 corners are posed.
        """
        if self._local_box is None or self._local_box[0] is not local:
            rows = local[self._link_rows]
            corners = np.einsum("lij,lkj->lki", rows[:, :3, :3], self._corners) + rows[:, None, :3, 3]
            self._local_box = (local, _box_corners(corners.reshape(-1, 3)))
        world = self._local_box[1] @ base[:3, :3].T + base[:3, 3]
        lo, hi = world.min(axis=0), world.max(axis=0)
        held = self.bodies.get(self._held) if self._held is not None else None
        if held is not None and held.where is not None:
            lo, hi = np.minimum(lo, held.lo), np.maximum(hi, held.hi)
        if self._boxes is None:
            in_world = [e for e in self.bodies.values() if e.where == "world"]
            self._boxes = (np.array([e.lo for e in in_world]).reshape(-1, 3),
                           np.array([e.hi for e in in_world]).reshape(-1, 3))
        body_lo, body_hi = self._boxes
        return bool(np.any(np.all(body_lo <= hi, axis=1) & np.all(body_hi >= lo, axis=1)))

    def overlaps(self, base_xy_theta: tuple[float, float, float], lift_m: float, extension_m: float,
                 aperture_m: float) -> list[Overlap]:
        """Every (robot part, body) pair in contact for this robot state, sorted by part then body."""
        _, local = self.model.base_poses(lift_m, extension_m, aperture_m)
        base = base_matrix(base_xy_theta)
        if not self._near_anything(base, local):
            return []
        poses = (base @ local)[self._link_rows]
        changed = (range(len(poses)) if self._last_poses is None
                   else np.flatnonzero(np.any(poses != self._last_poses, axis=(1, 2))))
        moved = []
        for i in changed:
            obj = self._links[self.model.links[i]]
            obj.setTransform(fcl_transform(poses[i]))
            moved.append(obj)
        self._last_poses = poses
        if moved:
            self.robot.update(moved)
        found: dict[tuple[str, str], Overlap] = {}

        def on_pair(o1: fcl.CollisionObject, o2: fcl.CollisionObject, _data: object) -> bool:
            result = fcl.CollisionResult()
            if not fcl.collide(o1, o2, self._request, result) or not result.contacts:
                return False
            contact = result.contacts[0]
            first, second = self._owner[id(contact.o1)], self._owner[id(contact.o2)]
            robot_part, body = (first, second) if not first[1] or first[0] == self._held else (second, first)
            key = (robot_part[0], body[0])
            depth = float(contact.penetration_depth)
            if key not in found or depth > found[key].depth_m:
                pos = tuple(float(v) for v in contact.pos)
                found[key] = Overlap(robot_part[0], body[0], depth, pos, held=robot_part[1])
            return False

        self.robot.collide(self.world, None, on_pair)
        return [found[k] for k in sorted(found)]

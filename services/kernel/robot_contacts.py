"""Which links of the Stretch (and what it holds) overlap which bodies of the world, with FCL.

Each robot part (a link's hull, the held object) is first boxed: a link hull's own box, posed by the
joints, gives a box in the base frame (once per joint configuration: every tick of a drive shares
them), turned by the base into a world box that holds the link (one numpy product for all links per
tick); the held object's box comes from its posed vertices. Only a part whose box meets a
body's box is posed in FCL and tested against that body's solids, pair by pair, so a robot in free
space costs the boxes and nothing in FCL, and a robot reaching over a counter costs the few links near
it. FCL's own broad phase (a DynamicAABBTreeCollisionManager of each side, updated every tick) did the
same with every link re-posed and re-boxed at every tick, and that was most of the simulator's contact
check (benchmarks/bench_contact.py: a demo-1 check 186-190 -> 157-160 us, clutter30's 190-196 -> 183-186).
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
    """A body's FCL objects, where it is ("world", "robot": held, None: gone) and its world box."""

    solid: Solid
    objects: list[fcl.CollisionObject]
    locals_: list[np.ndarray]
    where: str | None = None
    lo: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hi: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def update_box(self) -> None:
        vertices = self.solid.world_vertices()
        self.lo, self.hi = vertices.min(axis=0), vertices.max(axis=0)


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
        self._links = [fcl.CollisionObject(model.convex(link), fcl.Transform()) for link in model.links]
        index = {name: i for i, name in enumerate(model.pose_names)}
        self._link_rows = np.array([index[link] for link in model.links])
        lo = np.stack([model.hulls[link].vertices.min(axis=0) for link in model.links])
        hi = np.stack([model.hulls[link].vertices.max(axis=0) for link in model.links])
        self._centres, self._halves = (lo + hi) / 2, (hi - lo) / 2
        """Each link hull's own box (in the link frame): centre and half sizes, (L, 3) each."""
        self._base_boxes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._boxes: tuple[list[_Entry], np.ndarray, np.ndarray] | None = None
        self.bodies: dict[str, _Entry] = {}
        for solid in sorted(solids, key=lambda s: s.name):
            geoms, locals_ = _geometries(solid)
            objects = [fcl.CollisionObject(geom, fcl_transform(solid.pose @ local))
                       for geom, local in zip(geoms, locals_, strict=True)]
            self.bodies[solid.name] = _Entry(solid, objects, locals_, where="world")
            self.bodies[solid.name].update_box()
        self._held: str | None = None
        self._request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)

    # -- the world ----------------------------------------------------------------------------

    def _place(self, name: str, where: str | None) -> None:
        """Where a body is: "world" (a body the robot may touch), "robot" (held) or None (gone)."""
        entry = self.bodies[name]
        if entry.where != where:
            entry.where = where
            self._boxes = None

    def set_pose(self, name: str, pose: np.ndarray | None) -> None:
        """Move a body (None: it is gone); an unchanged pose costs a comparison."""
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

    def set_held(self, name: str | None) -> None:
        """The object in the gripper moves with the robot's parts (and is not checked against them)."""
        if name == self._held:
            return
        if self._held is not None and self.bodies[self._held].where is not None:
            self._place(self._held, "world")
        self._held = name if name in self.bodies else None
        if self._held is not None and self.bodies[self._held].where is not None:
            self._place(self._held, "robot")

    # -- the check ----------------------------------------------------------------------------

    def _world_boxes(self) -> tuple[list[_Entry], np.ndarray, np.ndarray]:
        """The bodies the robot may touch and their world boxes (kept until one moves, comes or goes)."""
        if self._boxes is None:
            entries = [e for e in self.bodies.values() if e.where == "world"]
            self._boxes = (entries, np.array([e.lo for e in entries]).reshape(-1, 3),
                           np.array([e.hi for e in entries]).reshape(-1, 3))
        return self._boxes

    def _link_boxes(self, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every link's box in the base frame, as centres and half sizes (L, 3) each: its hull's own box posed
        by the joints (centre turned, half sizes spread by |R|). Kept per joint configuration."""
        if self._base_boxes is None or self._base_boxes[0] is not local:
            rows = local[self._link_rows]
            centres = np.einsum("lij,lj->li", rows[:, :3, :3], self._centres) + rows[:, :3, 3]
            halves = np.einsum("lij,lj->li", np.abs(rows[:, :3, :3]), self._halves)
            self._base_boxes = (local, centres, halves)
        return self._base_boxes[1], self._base_boxes[2]

    def overlaps(self, base_xy_theta: tuple[float, float, float], lift_m: float, extension_m: float,
                 aperture_m: float) -> list[Overlap]:
        """Every (robot part, body) pair in contact for this robot state, sorted by part then body."""
        entries, body_lo, body_hi = self._world_boxes()
        if not entries:
            return []
        _, local = self.model.base_poses(lift_m, extension_m, aperture_m)
        base = base_matrix(base_xy_theta)
        centres, halves = self._link_boxes(local)
        # a box turned by the base's yaw: its centre turns, its half sizes spread by |R| (a box that holds it)
        centres = centres @ base[:3, :3].T + base[:3, 3]
        halves = halves @ np.abs(base[:3, :3]).T
        lo, hi = centres - halves, centres + halves
        held = self.bodies.get(self._held) if self._held is not None else None
        if held is not None and held.where is not None:
            lo, hi = np.vstack([lo, held.lo]), np.vstack([hi, held.hi])
        meets = np.all((lo[:, None, :] <= body_hi[None]) & (hi[:, None, :] >= body_lo[None]), axis=2)
        parts, bodies = np.nonzero(meets)
        if not len(parts):
            return []
        found: dict[tuple[str, str], Overlap] = {}
        posed: set[int] = set()
        links = self.model.links
        for i, j in zip(parts.tolist(), bodies.tolist(), strict=True):
            if i < len(links):
                if i not in posed:
                    self._links[i].setTransform(fcl_transform(base @ local[self._link_rows[i]]))
                    posed.add(i)
                part, objects, is_held = links[i], (self._links[i],), False
            else:
                part, objects, is_held = held.solid.name, held.objects, True
            body = entries[j]
            for robot_obj in objects:
                for body_obj in body.objects:
                    result = fcl.CollisionResult()
                    if not fcl.collide(robot_obj, body_obj, self._request, result) or not result.contacts:
                        continue
                    contact = result.contacts[0]
                    key = (part, body.solid.name)
                    depth = float(contact.penetration_depth)
                    if key not in found or depth > found[key].depth_m:
                        found[key] = Overlap(part, body.solid.name, depth, tuple(float(v) for v in contact.pos),
                                             held=is_held)
        return [found[k] for k in sorted(found)]

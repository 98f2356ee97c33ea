"""Collision checks of the arm (and what it holds) against the scene's objects, with python-fcl.

Obstacles are FCL primitives (a box per solid part, five per open container) or BVH
meshes; a numpy AABB broad phase picks candidates and FCL decides. Queries are the
*swept* volumes of an axis-aligned arm motion, so one query checks a whole segment:
a box translated along a base axis sweeps exactly the box spanning its two ends, a
convex tool sweeps the convex hull of its two copies, a point sweeps a capsule.
Candidates are tried in name order, so the reported obstacle is deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import fcl
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from services.motion.geometry import ObjectGeometry

_REQUEST = fcl.CollisionRequest()


class Query:
    """One volume to test: its world AABB, and the FCL object, built on first use.

    Most queries of a base-pose search overlap no obstacle's AABB, and building the FCL object
    (geometry, transform, collision object) cost more than the broad phase that rules them out:
    a third of a long search's time (profile of corpus seed 1005). So the object is made only when
    the broad phase finds a candidate.
    """

    __slots__ = ("lo", "hi", "_make", "_obj")

    def __init__(self, lo: np.ndarray, hi: np.ndarray, make: Callable[[], fcl.CollisionObject]) -> None:
        self.lo = lo
        self.hi = hi
        self._make = make
        self._obj: fcl.CollisionObject | None = None

    @property
    def obj(self) -> fcl.CollisionObject:
        if self._obj is None:
            self._obj = self._make()
        return self._obj


def _transform(tf: np.ndarray) -> fcl.Transform:
    return fcl.Transform(np.ascontiguousarray(tf[:3, :3]), np.ascontiguousarray(tf[:3, 3]))


def box_query(extents: np.ndarray, tf: np.ndarray) -> Query:
    """A solid box of ``extents`` centred at the 4x4 transform ``tf`` (both copied: the object is built later)."""
    ext = tuple(float(v) for v in extents)
    tf = np.array(tf, dtype=float)
    half = np.abs(tf[:3, :3]) @ (np.asarray(ext) / 2)
    centre = tf[:3, 3]
    return Query(centre - half, centre + half, lambda: fcl.CollisionObject(fcl.Box(*ext), _transform(tf)))


@dataclass
class Hull:
    """A solid convex hull in its own frame, placed into the world per query."""

    geom: fcl.Convex
    verts: np.ndarray


def convex_hull(points: np.ndarray) -> Hull | None:
    """The solid convex hull of points (None if they are degenerate even after joggling)."""
    shape = hull_shape(points)
    return None if shape is None else hull_of(shape, points)


@dataclass(frozen=True)
class HullShape:
    """Which of a point set's points are a hull's vertices, and its outward faces over them."""

    vertices: np.ndarray
    n_faces: int
    faces: list[int]


def hull_shape(points: np.ndarray) -> HullShape | None:
    """The hull of points as a shape to reuse (None if they are degenerate even after joggling)."""
    pts = np.asarray(points, dtype=float)
    try:
        hull = ConvexHull(pts)
    except QhullError:
        try:
            hull = ConvexHull(pts, qhull_options="QJ")
        except QhullError:
            return None
    verts = pts[hull.vertices]
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    tri = remap[hull.simplices]
    normals = np.cross(verts[tri[:, 1]] - verts[tri[:, 0]], verts[tri[:, 2]] - verts[tri[:, 0]])
    flip = np.einsum("ij,ij->i", normals, hull.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]  # outward winding
    faces = np.column_stack([np.full(len(tri), 3), tri]).ravel().tolist()
    return HullShape(np.asarray(hull.vertices), len(hull.simplices), faces)


def hull_of(shape: HullShape, points: np.ndarray) -> Hull:
    """The hull of ``points`` whose vertices and faces ``shape`` names (computed for other points of
    the same combinatorial type, see arm.Carried.sweep)."""
    verts = np.asarray(points, dtype=float)[shape.vertices]
    return Hull(fcl.Convex(verts, shape.n_faces, shape.faces), verts)


def hull_at(hull: Hull, tf: np.ndarray) -> Query:
    """The hull placed at the 4x4 transform ``tf``."""
    tf = np.array(tf, dtype=float)
    world = apply_tf(tf, hull.verts)
    return Query(world.min(axis=0), world.max(axis=0), lambda: fcl.CollisionObject(hull.geom, _transform(tf)))


def apply_tf(tf: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ tf[:3, :3].T + tf[:3, 3]


def hull_query(points: np.ndarray) -> Query | None:
    """The solid convex hull of world points (None if they are degenerate)."""
    hull = convex_hull(points)
    return None if hull is None else hull_at(hull, np.eye(4))


def capsule_query(p0: np.ndarray, p1: np.ndarray, radius_m: float) -> Query:
    """The volume a sphere of ``radius_m`` sweeps from p0 to p1."""
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    tf = np.eye(4)
    tf[:3, 3] = (p0 + p1) / 2
    if length < 1e-9:
        geom: fcl.CollisionGeometry = fcl.Sphere(radius_m)
    else:
        z = axis / length
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        tf[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        geom = fcl.Capsule(radius_m, length)
    lo = np.minimum(p0, p1) - radius_m
    hi = np.maximum(p0, p1) + radius_m
    return Query(lo, hi, lambda: fcl.CollisionObject(geom, _transform(tf)))


class CollisionWorld:
    """The scene's objects as FCL obstacles, built once per world snapshot (and cached by the caller)."""

    def __init__(self, geometries: list[ObjectGeometry]) -> None:
        self.names: list[str] = []
        self._objects: list[fcl.CollisionObject] = []
        self.convex: list[bool] = []
        """Per part: whether it is convex (a box; a mesh's BVH need not be), see arm.clear_height."""
        los, his = [], []
        upright: list[tuple[int, np.ndarray, np.ndarray]] = []
        for geom in sorted(geometries, key=lambda g: g.name):
            for obj, lo, hi, box in _obstacle_parts(geom):
                if box is not None and abs(box[1][2, 2] - 1.0) < 1e-12:
                    upright.append((len(self.names), *box))
                self.names.append(geom.name)
                self._objects.append(obj)
                self.convex.append(geom.mesh_world is None)
                los.append(lo)
                his.append(hi)
        self._lo = np.array(los).reshape(-1, 3)
        self._hi = np.array(his).reshape(-1, 3)
        self._names = np.array(self.names, dtype=object)
        self.upright = UprightBoxes.of(upright)
        """The box parts standing upright (turned about z only), for tests without FCL (arm.extension_blocked)."""

    def any_near(self, lo: np.ndarray, hi: np.ndarray, exclude: frozenset[str] = frozenset()) -> bool:
        """Whether any obstacle not in ``exclude`` has its AABB overlapping the box lo..hi (a cheap test
        before many exact queries inside that box)."""
        if not self._objects:
            return False
        overlap = ((self._lo <= hi) & (self._hi >= lo)).all(axis=1)
        return any(self.names[i] not in exclude for i in np.flatnonzero(overlap))

    def first_hit(
        self, queries: list[Query], exclude: frozenset[str] = frozenset(), only: str | None = None
    ) -> str | None:
        """The name of the first obstacle (in name order) any query touches, or None if all are clear.

        exclude: obstacles to ignore; only: if given, test that obstacle alone.
        """
        if not self._objects or not queries:
            return None
        los = np.array([q.lo for q in queries])
        his = np.array([q.hi for q in queries])
        overlap = ((self._lo[None] <= his[:, None]) & (self._hi[None] >= los[:, None])).all(axis=2)
        if not overlap.any():
            return None
        hits: list[str] = []
        for query, row in zip(queries, overlap, strict=True):
            for i in np.flatnonzero(row):
                name = self.names[i]
                if name in exclude or (only is not None and name != only) or (hits and name >= min(hits)):
                    continue
                result = fcl.CollisionResult()
                if fcl.collide(query.obj, self._objects[i], _REQUEST, result):
                    hits.append(name)
                    break
        return min(hits) if hits else None


    def contacts(self, queries: list[tuple[Query, frozenset[str]]]) -> list[tuple[int, int]]:
        """Every (query index, part index) pair that touches, each query with what it ignores."""
        out = []
        for qi, (query, exclude) in enumerate(queries):
            overlap = ((self._lo <= query.hi) & (self._hi >= query.lo)).all(axis=1)
            for i in np.flatnonzero(overlap):
                if self.names[i] not in exclude and self._collides(query, int(i)):
                    out.append((qi, int(i)))
        return out

    def touches(self, query: Query, part: int) -> bool:
        """Whether one query touches one obstacle part (broad phase, then FCL)."""
        if not (np.all(self._lo[part] <= query.hi) and np.all(self._hi[part] >= query.lo)):
            return False
        return self._collides(query, part)

    def _collides(self, query: Query, part: int) -> bool:
        """FCL's word on a pair whose AABBs overlap."""
        return bool(fcl.collide(query.obj, self._objects[part], _REQUEST, fcl.CollisionResult()))

    def bounds(self, parts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The AABBs (lo, hi) of these parts, (n, 3) each."""
        return self._lo[parts], self._hi[parts]

    def top_of(self, part: int) -> float:
        """The top of an obstacle part's AABB."""
        return float(self._hi[part, 2])


@dataclass(frozen=True)
class UprightBoxes:
    """Box parts whose rotation is about z alone: part index, footprint centre (x, y), heading's cos and sin,
    half length and width, and bottom and top, one array each (one row per part)."""

    part: np.ndarray
    centre: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    half: np.ndarray
    z: np.ndarray

    @staticmethod
    def of(boxes: list[tuple[int, np.ndarray, np.ndarray]]) -> UprightBoxes:
        """From (part index, extents, 4x4 transform of the box's centre) of each upright box."""
        return UprightBoxes(
            np.array([i for i, _, _ in boxes], dtype=np.int64),
            np.array([tf[:2, 3] for _, _, tf in boxes]).reshape(-1, 2),
            np.array([tf[0, 0] for _, _, tf in boxes]),
            np.array([tf[1, 0] for _, _, tf in boxes]),
            np.array([ext[:2] / 2 for _, ext, _ in boxes]).reshape(-1, 2),
            np.array([(tf[2, 3] - ext[2] / 2, tf[2, 3] + ext[2] / 2) for _, ext, tf in boxes]).reshape(-1, 2))


def _obstacle_parts(geom: ObjectGeometry) -> list[tuple[fcl.CollisionObject, np.ndarray, np.ndarray,
                                                         tuple[np.ndarray, np.ndarray] | None]]:
    """Each solid part of an object: its FCL object, its AABB, and (extents, transform) if it is a box."""
    if geom.mesh_world is not None:
        mesh = geom.mesh_world
        model = fcl.BVHModel()
        model.beginModel(len(mesh.vertices), len(mesh.faces))
        model.addSubModel(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64))
        model.endModel()
        return [(fcl.CollisionObject(model, fcl.Transform()), mesh.bounds[0].copy(), mesh.bounds[1].copy(), None)]
    parts = []
    for extents, tf in geom.boxes:
        q = box_query(extents, tf)
        parts.append((q.obj, q.lo, q.hi, (np.asarray(extents, dtype=float), np.asarray(tf, dtype=float))))
    return parts

"""Object geometry in the world: poses, solid parts, footprints, manipulation points.

Conventions (shared with the rest of the system): an object's pose is the centre of its
bottom face; length runs along object x, width along y, height along z. A "box" is
solid; a "container" is an open-top hollow box (bottom and four walls, 1 cm thick) so a
tool tip can enter from above; a mesh shape is a file in the object's frame, z = 0 at
the bottom. Everything here is pure geometry, no planning.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import shapely

if TYPE_CHECKING:
    import trimesh

from services.kernel.scene import CONTAINER_WALL_M, MeshShape, SceneObject

TIP_ABOVE_BOTTOM_M = 0.02
"""A tool tip aimed into a container stops this far above its inside bottom."""


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Transform an (N, 3) or (3,) array of points."""
    pts = np.asarray(points, dtype=float)
    return pts @ transform[:3, :3].T + transform[:3, 3]


@functools.lru_cache(maxsize=64)
def _load_mesh(path: str) -> trimesh.Trimesh:
    # imported here, not at the top: importing trimesh was a third of the motion service's start-up (it went
    # 1.6 -> 1.1 CPU-s without it), paid by every episode although only mesh-shaped objects need it
    import trimesh

    mesh = trimesh.load(path, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {path} holds no triangles")
    return mesh


@functools.lru_cache(maxsize=64)
def _mesh_pieces(path: str) -> tuple[np.ndarray, ...]:
    """The vertex indices of each connected piece of a mesh file (faces joined by shared edges)."""
    import trimesh

    mesh = _load_mesh(path)
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    return tuple(np.unique(mesh.faces[labels == label]) for label in np.unique(labels))


@dataclass
class ObjectGeometry:
    """One object placed in the world.

    boxes: solid parts as (extents (3,), 4x4 world transform of the box centre); a mesh
    object has none and carries ``mesh_world`` instead, with ``mesh_pieces`` the vertex indices
    of each of its connected pieces.
    """

    obj: SceneObject
    transform: np.ndarray
    boxes: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    mesh_world: trimesh.Trimesh | None = None
    mesh_pieces: tuple[np.ndarray, ...] = ()

    @property
    def name(self) -> str:
        return self.obj.name

    @property
    def is_container(self) -> bool:
        return self.obj.shape == "container"

    def vertices(self) -> np.ndarray:
        """World vertices of the object's solid parts (N, 3), for hulls and footprints."""
        if self.mesh_world is not None:
            return np.asarray(self.mesh_world.vertices)
        corners = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])
        return np.vstack([apply(tf, corners * ext) for ext, tf in self.boxes])

    def pieces(self) -> list[np.ndarray]:
        """World vertices of each piece the object is made of, for holding it as one hull per piece:
        a mesh's connected pieces (a hook modelled as a handle and a tine, two bodies in its file),
        else all its vertices as one piece (a container held is its hull: nothing enters it then)."""
        if self.mesh_world is not None and len(self.mesh_pieces) > 1:
            vertices = np.asarray(self.mesh_world.vertices)
            return [vertices[index] for index in self.mesh_pieces]
        return [self.vertices()]

    def footprint(self) -> shapely.Polygon:
        """The object's shadow on the floor (convex hull of its vertices)."""
        hull = shapely.MultiPoint(self.vertices()[:, :2]).convex_hull
        return hull if isinstance(hull, shapely.Polygon) else hull.buffer(1e-3)

    def top_z(self) -> float:
        return float(self.vertices()[:, 2].max())

    def bottom_z(self) -> float:
        return float(self.transform[2, 3])

    def to_world(self, local: tuple[float, float, float] | np.ndarray) -> np.ndarray:
        """An object-frame point in the world."""
        return apply(self.transform, np.asarray(local, dtype=float))


def _box_at(
    transform: np.ndarray, extents: tuple[float, float, float], centre_local: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    local = np.eye(4)
    local[:3, 3] = centre_local
    return np.asarray(extents, dtype=float), transform @ local


def build_geometry(obj: SceneObject, transform: np.ndarray) -> ObjectGeometry:
    """Solid parts of an object at a world transform (boxes, the container's five slabs, or its mesh)."""
    length, width, height = obj.properties.length, obj.properties.width, obj.properties.height
    geom = ObjectGeometry(obj=obj, transform=transform)
    if isinstance(obj.shape, MeshShape):
        mesh = _load_mesh(obj.shape.mesh).copy()
        mesh.apply_transform(transform)
        geom.mesh_world = mesh
        geom.mesh_pieces = _mesh_pieces(obj.shape.mesh)
    elif obj.shape == "container":
        t = min(CONTAINER_WALL_M, length / 4, width / 4, height / 2)
        geom.boxes = [
            _box_at(transform, (length, width, t), (0.0, 0.0, t / 2)),
            _box_at(transform, (t, width, height), (length / 2 - t / 2, 0.0, height / 2)),
            _box_at(transform, (t, width, height), (-length / 2 + t / 2, 0.0, height / 2)),
            _box_at(transform, (length - 2 * t, t, height), (0.0, width / 2 - t / 2, height / 2)),
            _box_at(transform, (length - 2 * t, t, height), (0.0, -width / 2 + t / 2, height / 2)),
        ]
    else:
        geom.boxes = [_box_at(transform, (length, width, height), (0.0, 0.0, height / 2))]
    return geom


def parse_location(loc: str) -> int | None:
    """The affordance index k (from 1) of a location name "loc<k>", or None if malformed."""
    if not loc.startswith("loc") or not (loc[3:].isascii() and loc[3:].isdigit()):  # "loc²" is no int
        return None
    k = int(loc[3:])
    return k if k >= 1 else None


def manipulation_point(geom: ObjectGeometry, loc_index: int) -> np.ndarray:
    """World position of affordance ``loc_index``'s manipulation point (obj_pose)."""
    manip = geom.obj.affordances[loc_index - 1].manipulation
    return geom.to_world(manip.obj_pose)


def tool_tip_local(obj: SceneObject, loc_index: int) -> np.ndarray:
    """The tool tip of ``obj`` held at ``loc_index``, in the object's frame (obj_pose + EE)."""
    manip = obj.affordances[loc_index - 1].manipulation
    return np.asarray(manip.obj_pose, dtype=float) + np.asarray(manip.EE, dtype=float)


def target_point(geom: ObjectGeometry, loc_index: int) -> np.ndarray:
    """Where an end effector aims for ``loc_index``: the manipulation point, inside a container
    raised to TIP_ABOVE_BOTTOM_M above its inside bottom."""
    point = manipulation_point(geom, loc_index)
    if geom.is_container:
        floor = geom.bottom_z() + CONTAINER_WALL_M + TIP_ABOVE_BOTTOM_M
        point[2] = max(point[2], floor)
    return point

"""The world's bodies as solids the contact check can use: boxes, open-top containers and meshes.

Plain numbers in, plain numbers out (no scene model here, so this lower layer imports
nothing above it): a body is its kind, its size and its pose (4x4, the frame at the
centre of its bottom face, as scene poses are). A container is an open-top hollow box,
a bottom and four walls ``WALL_THICKNESS_M`` thick, the shape the motion planner and
the viewer give it too, so a tool tip can enter from above.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

WALL_THICKNESS_M = 0.01
"""Wall and bottom thickness of a container (the scene convention, services/motion/geometry.py)."""

Kind = Literal["box", "container", "mesh"]


@dataclass(frozen=True)
class BoxPart:
    """One solid box of a body: full extents (3,) and its centre's pose in the body frame (4x4)."""

    extents_m: np.ndarray
    local: np.ndarray


@dataclass
class Solid:
    """A body: name, kind, length/width/height (m), parts or mesh in its frame, and its world pose."""

    name: str
    kind: Kind
    size_m: tuple[float, float, float]
    parts: list[BoxPart] = field(default_factory=list)
    mesh_vertices: np.ndarray | None = None
    mesh_faces: np.ndarray | None = None
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))

    def corners_local(self) -> np.ndarray:
        """Vertices of the body's parts (or mesh) in its frame."""
        if self.mesh_vertices is not None:
            return self.mesh_vertices
        signs = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])
        return np.vstack([(signs * p.extents_m) @ p.local[:3, :3].T + p.local[:3, 3] for p in self.parts])

    def world_vertices(self) -> np.ndarray:
        return self.corners_local() @ self.pose[:3, :3].T + self.pose[:3, 3]

    def bottom_z(self) -> float:
        """The lowest world height of the body."""
        return float(self.world_vertices()[:, 2].min())

    def top_z(self) -> float:
        """The highest world height of the body (a container's rim)."""
        return float(self.world_vertices()[:, 2].max())

    def support_z(self) -> float:
        """Where something put on or into the body comes to rest: a box's top, a container's inside floor."""
        if self.kind == "container":
            return float(self.pose[2, 3]) + container_wall_m(self.size_m)
        return self.top_z()

    def contains(self, point: np.ndarray, above_rim_m: float = 0.0) -> bool:
        """Whether a world point lies inside the container's open volume (up to ``above_rim_m`` over its rim)."""
        if self.kind != "container":
            return False
        local = self.pose[:3, :3].T @ (np.asarray(point, dtype=float) - self.pose[:3, 3])
        length, width, height = self.size_m
        return bool(abs(local[0]) <= length / 2 and abs(local[1]) <= width / 2
                    and 0.0 <= local[2] <= height + above_rim_m)


def container_wall_m(size_m: tuple[float, float, float]) -> float:
    """The wall thickness of a container of this size (thin containers get thinner walls)."""
    length, width, height = size_m
    return min(WALL_THICKNESS_M, length / 4, width / 4, height / 2)


def _part(extents: tuple[float, float, float], centre: tuple[float, float, float]) -> BoxPart:
    local = np.eye(4)
    local[:3, 3] = centre
    return BoxPart(np.asarray(extents, dtype=float), local)


def box_solid(name: str, size_m: tuple[float, float, float], container: bool = False) -> Solid:
    """A solid box, or an open-top container (bottom and four walls), standing on its bottom face."""
    length, width, height = size_m
    if not container:
        return Solid(name, "box", size_m, [_part((length, width, height), (0.0, 0.0, height / 2))])
    t = container_wall_m(size_m)
    parts = [
        _part((length, width, t), (0.0, 0.0, t / 2)),
        _part((t, width, height), (length / 2 - t / 2, 0.0, height / 2)),
        _part((t, width, height), (-length / 2 + t / 2, 0.0, height / 2)),
        _part((length - 2 * t, t, height), (0.0, width / 2 - t / 2, height / 2)),
        _part((length - 2 * t, t, height), (0.0, -width / 2 + t / 2, height / 2)),
    ]
    return Solid(name, "container", size_m, parts)


def mesh_solid(name: str, size_m: tuple[float, float, float], vertices: np.ndarray, faces: np.ndarray) -> Solid:
    """A body given as a triangle mesh in its frame."""
    return Solid(name, "mesh", size_m, mesh_vertices=np.asarray(vertices, dtype=float),
                 mesh_faces=np.asarray(faces, dtype=np.int64))

"""Where an end effector must end up for a step: a point, or a container's open volume.

A grasp is a point: the fingers close where ``obj_pose`` says. A tool's tip dipped into
(or poured into) a container is not: the soup is anywhere inside the walls, so the tip may
be anywhere in the container's open volume - inside the walls, below the rim, above the
bottom, with a margin from each. ``obj_pose`` is then the *preferred* point: where to aim
first, and how deep to dip (it is moved into the volume if it lies outside). The motion
planner tries the preferred point first and searches the volume when the arm, the gripper
or the tool cannot get there (a short tool's gripper would end up inside the wall).

The empty gripper going to a container it cannot carry goes to a point above it (over the
preferred point, the gripper's boxes clear of the rim), never into it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.kernel import stretch as st
from services.kernel.scene import CONTAINER_WALL_M
from services.motion.arm import ARM_CLEARANCE_M
from services.motion.geometry import TIP_ABOVE_BOTTOM_M, ObjectGeometry, apply, manipulation_point

WALL_MARGIN_M = 0.03
"""The tip stays this far inside a container's inner walls."""
BELOW_RIM_M = 0.03
"""The tip goes at least this far below a container's rim to be in it."""
ABOVE_RIM_M = 0.02
"""The empty gripper above a container keeps its boxes (bloated) this far above the rim."""
REGION_STEP_M = 0.02
"""Spacing of the points the exhaustive search tries across a container's opening."""


@dataclass(frozen=True)
class Region:
    """A container's open volume as a box in its own frame: x, y, z ranges (m) and the frame (4x4)."""

    transform: np.ndarray
    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]

    def local(self, point: np.ndarray) -> np.ndarray:
        inv = np.linalg.inv(self.transform)
        return apply(inv, np.asarray(point, dtype=float))

    def contains(self, point: np.ndarray, tol_m: float = 1e-6) -> bool:
        """Whether a world point lies in the volume (within ``tol_m``)."""
        p = self.local(point)
        return all(lo - tol_m <= v <= hi + tol_m for v, (lo, hi) in zip(p, (self.x, self.y, self.z), strict=True))

    def clamp(self, point: np.ndarray) -> np.ndarray:
        """The point of the volume nearest to a world point (in the container's frame)."""
        p = self.local(point)
        p = np.array([min(max(v, lo), hi) for v, (lo, hi) in zip(p, (self.x, self.y, self.z), strict=True)])
        return apply(self.transform, p)

    def layer(self, z_local: float, step_m: float = REGION_STEP_M) -> np.ndarray:
        """World points (N, 3) across the opening at one height of the container's frame, centre first."""
        xs = _axis(self.x, step_m)
        ys = _axis(self.y, step_m)
        grid = np.array([(x, y, z_local) for x in xs for y in ys])
        order = np.lexsort((grid[:, 1], grid[:, 0], np.hypot(grid[:, 0], grid[:, 1])))
        return apply(self.transform, grid[order])

    def top_z(self) -> float:
        """The shallowest depth of the volume, in the container's frame."""
        return self.z[1]

    def world_z(self, z_local: float) -> float:
        """The world height of a depth of the container's frame (at its axis)."""
        return float(apply(self.transform, np.array([0.0, 0.0, z_local]))[2])

    def at_top(self, point: np.ndarray) -> np.ndarray:
        """A world point moved to the volume's shallowest depth (same place across the opening)."""
        p = self.local(point)
        p[2] = self.z[1]
        return apply(self.transform, p)

    def radius_m(self) -> float:
        """Half the diagonal of the opening: how far from its centre a point of the volume may be."""
        return float(np.hypot(self.x[1] - self.x[0], self.y[1] - self.y[0]) / 2)

    def exit_along(self, point: np.ndarray, direction: np.ndarray) -> float:
        """How far from ``point`` (in the volume) along a world ``direction`` the volume goes (slab clipping)."""
        p = self.local(point)
        d = np.linalg.inv(self.transform)[:3, :3] @ np.asarray(direction, dtype=float)
        s_max = np.inf
        for v, dv, (lo, hi) in zip(p, d, (self.x, self.y, self.z), strict=True):
            if abs(dv) > 1e-12:
                s_max = min(s_max, ((hi if dv > 0 else lo) - v) / dv)
        return float(max(s_max, 0.0)) if np.isfinite(s_max) else 0.0


def _axis(span: tuple[float, float], step_m: float) -> list[float]:
    """Lattice values of the container frame within span (multiples of step_m, and the span itself if none)."""
    lo, hi = span
    k0, k1 = int(np.ceil(lo / step_m - 1e-9)), int(np.floor(hi / step_m + 1e-9))
    values = [round(k * step_m, 9) for k in range(k0, k1 + 1)]
    return values or [round((lo + hi) / 2, 9)]


@dataclass(frozen=True)
class Target:
    """Where the end effector goes: a preferred point, and the container volume it may use instead."""

    name: str
    preferred: np.ndarray
    region: Region | None = None

    def reached(self, point: np.ndarray, tol_m: float) -> float:
        """How far a world point is from the target (0 inside the region, within ``tol_m`` of it)."""
        if self.region is not None and self.region.contains(point, tol_m):
            return 0.0
        return float(np.linalg.norm(np.asarray(point) - self.preferred))


def container_region(geom: ObjectGeometry) -> Region:
    """The open volume a tip may be in: inside the walls by WALL_MARGIN_M, above the bottom by
    TIP_ABOVE_BOTTOM_M, below the rim by BELOW_RIM_M (a range too small collapses to its middle)."""
    props = geom.obj.properties
    t = min(CONTAINER_WALL_M, props.length / 4, props.width / 4, props.height / 2)
    half_x = max(props.length / 2 - t - WALL_MARGIN_M, 0.0)
    half_y = max(props.width / 2 - t - WALL_MARGIN_M, 0.0)
    z_lo, z_hi = t + TIP_ABOVE_BOTTOM_M, props.height - BELOW_RIM_M
    if z_hi < z_lo:
        z_lo = z_hi = (z_lo + z_hi) / 2
    return Region(geom.transform, (-half_x, half_x), (-half_y, half_y), (z_lo, z_hi))


def tip_target(geom: ObjectGeometry, loc_index: int) -> Target:
    """Where a held tool's tip goes for ``loc_index`` of ``geom``: a container's volume, else the point."""
    point = manipulation_point(geom, loc_index)
    if not geom.is_container:
        return Target(geom.name, point)
    region = container_region(geom)
    return Target(geom.name, region.clamp(point), region)


def above_target(geom: ObjectGeometry, loc_index: int) -> Target:
    """Where the empty gripper goes over a container: above its preferred point, the gripper box
    (bloated by the arm clearance) ABOVE_RIM_M over the rim."""
    point = tip_target(geom, loc_index).preferred.copy()
    box_bottom = st.GRIPPER_BOX_Z_OFFSET_M[0] - ARM_CLEARANCE_M - st.GRIPPER_Z_OFFSET_M
    point[2] = geom.top_z() + ABOVE_RIM_M - box_bottom
    return Target(geom.name, point)

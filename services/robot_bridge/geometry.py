"""Rigid transforms and object volumes the simulator reasons with (numpy, no bus).

An object's frame has its origin at the centre of its bottom face (the scene's
``pose.position``) and axes from its roll/pitch/yaw; manipulation points are given
in that frame. The gripper frame sits at the gripper point, turned with the base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from services.bus import messages as m
from services.scene.model import SceneObject


@dataclass(frozen=True)
class Frame:
    """A rigid transform: rotation R (3x3) and translation t (3), mapping local points to world."""

    R: np.ndarray
    t: np.ndarray

    def apply(self, point: tuple[float, float, float] | np.ndarray) -> np.ndarray:
        """A local point in world coordinates."""
        return self.R @ np.asarray(point, dtype=float) + self.t

    def compose(self, other: Frame) -> Frame:
        """self * other: ``other`` is expressed in this frame."""
        return Frame(self.R @ other.R, self.R @ other.t + self.t)

    def inverse(self) -> Frame:
        """The transform mapping world points back to local ones."""
        return Frame(self.R.T, -self.R.T @ self.t)

    def local(self, point: tuple[float, float, float] | np.ndarray) -> np.ndarray:
        """A world point in this frame's coordinates."""
        return self.R.T @ (np.asarray(point, dtype=float) - self.t)


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation of roll about x, then pitch about y, then yaw about z (R = Rz Ry Rx)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation about +z."""
    return rpy_matrix(0.0, 0.0, yaw)


def matrix_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation matrix, w >= 0 for a unique answer."""
    tr = float(R[0, 0] + R[1, 1] + R[2, 2])
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    return (float(x), float(y), float(z), float(w))


def frame_pose(frame: Frame) -> m.Pose:
    """A bus Pose of a frame."""
    return m.Pose(position=(float(frame.t[0]), float(frame.t[1]), float(frame.t[2])),
                  orientation=matrix_quaternion(frame.R))


def object_frame(obj: SceneObject) -> Frame:
    """The frame of a scene object at its scene pose."""
    return Frame(rpy_matrix(*obj.pose.rpy), np.asarray(obj.pose.position, dtype=float))


def base_frame(base: m.BaseState) -> Frame:
    """The robot base frame on the floor."""
    return Frame(yaw_matrix(base.theta), np.array([base.x, base.y, 0.0]))


def wrap_angle(angle_rad: float) -> float:
    """An angle in (-pi, pi]."""
    wrapped = math.atan2(math.sin(angle_rad), math.cos(angle_rad))
    return math.pi if wrapped == -math.pi else wrapped


def footprint(obj: SceneObject, frame: Frame) -> Polygon:
    """The object's bounding box seen from above (length along its x, width along its y)."""
    hl, hw = obj.properties.length / 2.0, obj.properties.width / 2.0
    corners = [frame.apply((sx * hl, sy * hw, 0.0))[:2] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return Polygon(corners)


def inside_footprint(obj: SceneObject, frame: Frame, point: np.ndarray) -> bool:
    """Whether a world point lies over the object's footprint (boundary included)."""
    return bool(footprint(obj, frame).buffer(1e-9).covers(shapely.Point(float(point[0]), float(point[1]))))

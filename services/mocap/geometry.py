"""Rigid-body geometry the world state needs: quaternions, pose composition, container interiors.

Quaternions are (x, y, z, w) like :class:`services.bus.messages.Pose`. Plain numpy,
no scipy, because these run per body per frame at 240 Hz and the arrays are tiny.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from services.bus import messages as m

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

IDENTITY_QUAT: Quat = (0.0, 0.0, 0.0, 1.0)


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> Quat:
    """The quaternion of fixed-axis roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)), as scene files give."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def quat_from_yaw(yaw: float) -> Quat:
    """The quaternion of a rotation about +z (the robot base's heading)."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def yaw_of(q: Sequence[float]) -> float:
    """The heading (rotation about +z) of a quaternion, in radians."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rotation_matrix(q: Sequence[float]) -> np.ndarray:
    """The 3x3 rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def transform_point(pose: m.Pose, point: Sequence[float]) -> np.ndarray:
    """A point given in the pose's frame, expressed in the world frame."""
    offset = rotation_matrix(pose.orientation) @ np.asarray(point, float)
    return np.asarray(pose.position, dtype=float) + offset


def to_local(pose: m.Pose, point: Sequence[float]) -> np.ndarray:
    """A world point expressed in the pose's frame."""
    return rotation_matrix(pose.orientation).T @ (np.asarray(point, float) - np.asarray(pose.position, float))


def quat_norm(q: Sequence[float]) -> float:
    """The Euclidean norm of a quaternion (1 for a valid orientation).

    Unrolled (the same sum in the same order as ``sum(c * c for c in q)``): it runs per body per frame.
    """
    x, y, z, w = q
    return math.sqrt(x * x + y * y + z * z + w * w)


def angle_between(q1: Sequence[float], q2: Sequence[float]) -> float:
    """The rotation angle (rad, in [0, pi]) that takes one orientation to the other."""
    dot = abs(sum(a * b for a, b in zip(q1, q2, strict=True)))
    return 2.0 * math.acos(min(1.0, dot))


def distance(p1: Sequence[float], p2: Sequence[float]) -> float:
    """Euclidean distance between two points (m)."""
    return math.dist(p1, p2)


def slerp(q1: Sequence[float], q2: Sequence[float], alpha: float) -> Quat:
    """Spherical linear interpolation from q1 (alpha 0) to q2 (alpha 1) along the short arc."""
    a = np.asarray(q1, float)
    b = np.asarray(q2, float)
    dot = float(a @ b)
    if dot < 0.0:  # q and -q are the same rotation; take the short way round
        b, dot = -b, -dot
    # the angle between the unit 4-vectors, robust where acos(dot) loses digits near 1
    theta = 2.0 * math.atan2(float(np.linalg.norm(a - b)), float(np.linalg.norm(a + b)))
    if theta < 1e-9:  # the same orientation: nothing to interpolate, and sin(theta) would be ~0
        out = a + alpha * (b - a)
    else:
        out = (math.sin((1 - alpha) * theta) * a + math.sin(alpha * theta) * b) / math.sin(theta)
    out = out / np.linalg.norm(out)
    return (float(out[0]), float(out[1]), float(out[2]), float(out[3]))


def interpolate_pose(p1: m.Pose, p2: m.Pose, alpha: float) -> m.Pose:
    """The pose a fraction alpha of the way from p1 to p2 (linear position, slerp orientation).

    Between equal poses it is that pose, returned as is: most bodies of a scene stand still,
    and the slerp costs tens of microseconds per body per 240 Hz frame.
    """
    if p1 == p2:
        return p2
    pos = tuple(a + alpha * (b - a) for a, b in zip(p1.position, p2.position, strict=True))
    return m.Pose(position=pos, orientation=slerp(p1.orientation, p2.orientation, alpha))  # type: ignore[arg-type]


def inside_open_box(box_pose: m.Pose, length_m: float, width_m: float, height_m: float,
                    point: Sequence[float], margin_m: float = 0.0) -> bool:
    """Whether a world point lies in the interior of an open-top box.

    The box's pose is the centre of its bottom face (the scene convention); its
    interior spans x in +-length/2, y in +-width/2 and z from the floor to the rim.
    ``margin_m`` grows the volume (positive) or shrinks it (negative) on every side.
    """
    local = to_local(box_pose, point)
    return bool(abs(local[0]) <= length_m / 2 + margin_m
                and abs(local[1]) <= width_m / 2 + margin_m
                and -margin_m <= local[2] <= height_m + margin_m)


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """The Hamilton product a * b of two (x, y, z, w) quaternions (b applied first)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


_Y_UP_TO_Z_UP: Quat = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))  # +90 deg about x


def y_up_to_z_up(position: Sequence[float], orientation: Sequence[float]) -> tuple[Vec3, Quat]:
    """A pose from a Y-up frame (Motive's default) in the Z-up world: (x, y, z) -> (x, -z, y).

    The orientation is conjugated (R q R^-1), so a body at identity in Motive is at identity here.
    """
    x, y, z = position
    r = _Y_UP_TO_Z_UP
    r_inv = (-r[0], -r[1], -r[2], r[3])
    return (float(x), float(-z), float(y)), quat_multiply(quat_multiply(r, orientation), r_inv)

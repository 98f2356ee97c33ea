"""Poses and frames, one module for every service, on ``scipy.spatial.transform``.

Conventions, shared by the scene files, the bus and every core:

- A quaternion is ``(x, y, z, w)`` (scipy's and the bus's order); orientations that
  leave this module are canonical (``w >= 0``), so equal rotations compare equal.
- Scene files give roll, pitch, yaw as fixed-axis rotations ``R = Rz(yaw) Ry(pitch)
  Rx(roll)`` (scipy's extrinsic ``"xyz"``, the URDF convention).
- An object's frame has its origin at the centre of its bottom face.
- The robot base frame is ``base_link`` on the floor, turned by the base's theta about +z.

The rotation maths is scipy's; what is here is the project's conventions on top of
it, and a :class:`Frame` type that the simulator and the checkpoint carry around.

The functions that run per body at 240 Hz (mocap) and per simulator tick do scipy's
arithmetic themselves, on Python floats: normalising a quaternion, its matrix,
composition, rotation vectors, slerp, the quaternion of a matrix, roll-pitch-yaw (every
process loads a scene, so scipy itself is imported only where something still needs it:
the Y-up conversion of OptiTrack and a matrix that must be orthogonalised). scipy's Rotation
object costs 20-100 us per call in its array-API wrapper, where these cost a few us,
and the profile of `tamp up` had them as the largest cost of mocap and the bridge.
They repeat scipy's operations in scipy's order, so the results are the same floats
bit for bit (tests/kernel/test_pose.py checks each against scipy); applying a rotation
to a vector goes through numpy's matmul like scipy's does, for the same reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from services.kernel import messages as m
from services.kernel.scene import ObjectPose

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

IDENTITY_QUAT: Quat = (0.0, 0.0, 0.0, 1.0)


if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation


def _rotation() -> type[Rotation]:
    """scipy's Rotation, imported on first use: what runs per frame and per scene load does without it,
    and importing it costs every process a few tenths of a second of start-up."""
    from scipy.spatial.transform import Rotation

    return Rotation


def _quat(rotation: Rotation) -> Quat:
    x, y, z, w = rotation.as_quat(canonical=True)
    return (float(x), float(y), float(z), float(w))


# -- scipy's arithmetic on Python floats (see the module docstring) -------------------------


def _unit(q: Sequence[float]) -> Quat:
    """The quaternion scaled to norm 1 (what Rotation.from_quat stores)."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0:  # zero (or NaN): scipy refuses it with this error, and callers name the bad pose from it
        raise ValueError("Found zero norm quaternions in `quat`.")
    return (x / n, y / n, z / n, w / n)


def _canonical(q: Quat) -> Quat:
    """The one of q and -q scipy calls canonical: w > 0, else the first non-zero component positive."""
    x, y, z, w = q
    if w < 0 or (w == 0 and (x < 0 or (x == 0 and (y < 0 or (y == 0 and z < 0))))):
        return (-x, -y, -z, -w)
    return q


def _matrix_rows(q: Quat) -> tuple[Vec3, Vec3, Vec3]:
    """The rotation matrix of a unit quaternion, row by row (Rotation.as_matrix's formula)."""
    x, y, z, w = q
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return ((x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)),
            (2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)),
            (2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2))


def _compose(p: Quat, q: Quat) -> Quat:
    """p * q (q first, then p), as scipy composes, before normalising."""
    c0 = p[1] * q[2] - p[2] * q[1]
    c1 = p[2] * q[0] - p[0] * q[2]
    c2 = p[0] * q[1] - p[1] * q[0]
    return (p[3] * q[0] + q[3] * p[0] + c0, p[3] * q[1] + q[3] * p[1] + c1, p[3] * q[2] + q[3] * p[2] + c2,
            p[3] * q[3] - p[0] * q[0] - p[1] * q[1] - p[2] * q[2])


def _inverse(q: Quat) -> Quat:
    return (-q[0], -q[1], -q[2], q[3])


def _norm3(a: float, b: float, c: float) -> float:
    return math.sqrt(a * a + b * b + c * c)


def _magnitude(q: Quat) -> float:
    """The rotation angle of a unit quaternion, in [0, pi]."""
    return 2 * math.atan2(_norm3(q[0], q[1], q[2]), abs(q[3]))


def _as_rotvec(q: Quat) -> Vec3:
    if q[3] < 0:
        q = (-q[0], -q[1], -q[2], -q[3])
    angle = 2 * math.atan2(_norm3(q[0], q[1], q[2]), q[3])
    if angle <= 1e-3:  # small angle: Taylor series, as scipy
        angle2 = angle * angle
        scale = 2 + angle2 / 12 + 7 * angle2 * angle2 / 2880
    else:
        scale = angle / math.sin(angle / 2)
    return (scale * q[0], scale * q[1], scale * q[2])


def _from_rotvec(r: Vec3) -> Quat:
    angle = _norm3(*r)
    if angle <= 1e-3:
        angle2 = angle * angle
        scale = 0.5 - angle2 / 48 + angle2 * angle2 / 3840
    else:
        scale = math.sin(angle / 2) / angle
    return (scale * r[0], scale * r[1], scale * r[2], math.cos(angle / 2))


def _slerp(q1: Sequence[float], q2: Sequence[float], alpha: float) -> Quat:
    """Slerp([0, 1], [q1, q2])(alpha), canonical."""
    a, b = _unit(q1), _unit(q2)
    rx, ry, rz = _as_rotvec(_unit(_compose(_inverse(a), b)))
    step = _from_rotvec((rx * alpha, ry * alpha, rz * alpha))
    return _canonical(_unit(_compose(a, step)))


ORTHOGONAL_TOLERANCE = 1e-12
"""A matrix this close to orthogonal takes the quaternion formula directly (scipy would too)."""


def _quat_of_matrix(R: np.ndarray) -> Quat | None:
    """Rotation.from_matrix(R).as_quat(canonical=True), or None for a matrix scipy must orthogonalise first."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    rows = ((a, b, c), (d, e, f), (g, h, i))
    for r in range(3):
        for k in range(r, 3):
            dot = rows[r][0] * rows[k][0] + rows[r][1] * rows[k][1] + rows[r][2] * rows[k][2]
            if abs(dot - (1.0 if r == k else 0.0)) > ORTHOGONAL_TOLERANCE:
                return None
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) <= 0:
        return None
    trace = a + e + i
    decision = (a, e, i, trace)
    choice = 0
    for index in (1, 2, 3):
        if decision[index] > decision[choice]:
            choice = index
    q = [0.0, 0.0, 0.0, 0.0]
    if choice != 3:
        j, k = (choice + 1) % 3, (choice + 2) % 3
        q[choice] = 1 - trace + 2 * rows[choice][choice]
        q[j] = rows[j][choice] + rows[choice][j]
        q[k] = rows[k][choice] + rows[choice][k]
        q[3] = rows[k][j] - rows[j][k]
    else:
        q[0] = h - f
        q[1] = c - g
        q[2] = d - b
        q[3] = 1 + trace
    return _canonical(_unit(q))


def _axis_quat(axis: int, angle: float) -> Quat:
    """The quaternion of a rotation by ``angle`` about the x (0), y (1) or z (2) axis."""
    s, c = math.sin(angle / 2), math.cos(angle / 2)
    return (s, 0.0, 0.0, c) if axis == 0 else (0.0, s, 0.0, c) if axis == 1 else (0.0, 0.0, s, c)


def _rpy_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """Rotation.from_euler("xyz", (roll, pitch, yaw))'s quaternion: x first, then y, then z (extrinsic)."""
    return _compose(_axis_quat(2, yaw), _compose(_axis_quat(1, pitch), _axis_quat(0, roll)))


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> Quat:
    """The quaternion of the scene's roll-pitch-yaw (fixed axes: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    return _canonical(_rpy_quat(roll, pitch, yaw))


def _yaw_quat(yaw: float) -> Quat:
    """Rotation.from_euler("z", yaw)'s quaternion."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def quat_from_yaw(yaw: float) -> Quat:
    """The quaternion of a rotation about +z (the robot base's heading)."""
    return _canonical(_yaw_quat(yaw))


def yaw_of(q: Sequence[float]) -> float:
    """The heading of an orientation: the angle its x axis makes with world x, seen from above (rad)."""
    (r00, r01, r02), (r10, r11, r12), _ = _matrix_rows(_unit(q))
    # the matrix's first column, summed as the product with (1, 0, 0) is, from a dot product's +0.0 start:
    # the zero terms and the start give a zero the sign that product gives it (atan2 tells -0.0 from 0.0;
    # without the start, q = (1, -0, -0, 0.5) gave -0.0 where scipy gives 0.0), without numpy for one
    # heading per 240 Hz frame
    return math.atan2(0.0 + r10 + r11 * 0.0 + r12 * 0.0, 0.0 + r00 + r01 * 0.0 + r02 * 0.0)


def rotation_matrix(q: Sequence[float]) -> np.ndarray:
    """The 3x3 rotation matrix of a quaternion (x, y, z, w)."""
    return np.array(_matrix_rows(_unit(q)))


def yaw_matrix(yaw: float) -> np.ndarray:
    """The 3x3 rotation about +z by ``yaw``."""
    return np.array(_matrix_rows(_yaw_quat(yaw)))


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The 3x3 rotation of the scene's roll-pitch-yaw."""
    return np.array(_matrix_rows(_rpy_quat(roll, pitch, yaw)))


def quat_norm(q: Sequence[float]) -> float:
    """The Euclidean norm of a quaternion (1 for a valid orientation; bad mocap input is not)."""
    x, y, z, w = q
    return math.sqrt(x * x + y * y + z * z + w * w)


def angle_between(q1: Sequence[float], q2: Sequence[float]) -> float:
    """The rotation angle (rad, in [0, pi]) that takes one orientation to the other."""
    return _magnitude(_unit(_compose(_inverse(_unit(q1)), _unit(q2))))


def transform_point(pose: m.Pose, point: Sequence[float]) -> np.ndarray:
    """A point given in the pose's frame, expressed in the world frame."""
    return np.array(_matrix_rows(_unit(pose.orientation))) @ np.asarray(point, float) \
        + np.asarray(pose.position, float)


def to_local(pose: m.Pose, point: Sequence[float]) -> np.ndarray:
    """A world point expressed in the pose's frame."""
    offset = np.asarray(point, float) - np.asarray(pose.position, float)
    return np.array(_matrix_rows(_inverse(_unit(pose.orientation)))) @ offset


def interpolate_pose(p1: m.Pose, p2: m.Pose, alpha: float) -> m.Pose:
    """The pose a fraction alpha of the way from p1 to p2 (linear position, slerp orientation).

    Between equal poses it is that pose, returned as is: most bodies of a scene stand still,
    and a slerp per body per 240 Hz frame is the mocap pipeline's largest cost.
    """
    if p1 == p2:
        return p2
    pos = tuple(a + alpha * (b - a) for a, b in zip(p1.position, p2.position, strict=True))
    if p1.orientation == p2.orientation:
        return m.Pose(position=pos, orientation=p2.orientation)  # type: ignore[arg-type]
    return m.Pose(position=pos, orientation=_slerp(p1.orientation, p2.orientation, alpha))  # type: ignore[arg-type]


def y_up_to_z_up(position: Sequence[float], orientation: Sequence[float]) -> tuple[Vec3, Quat]:
    """A pose from a Y-up frame (Motive's default) in the Z-up world: (x, y, z) -> (x, -z, y).

    The orientation is conjugated (R q R^-1), so a body at identity in Motive is at identity here.
    """
    x, y, z = position
    rotation = _rotation()
    y_up_to_z_up = rotation.from_euler("x", math.pi / 2)
    rotated = y_up_to_z_up * rotation.from_quat(orientation) * y_up_to_z_up.inv()
    return (float(x), float(-z), float(y)), _quat(rotated)


@dataclass(frozen=True)
class QuatRotation:
    """A rotation held as scipy's Rotation holds it (its quaternion, normalised by ``from_quat``, not made
    canonical), with the four operations the planner's simulated state uses, on Python floats.

    Why: the planner carries a held object with the gripper through every checked step, and importing
    scipy for that cost each planner process a third of a second of start-up. Each operation repeats
    scipy's, so the results are its floats bit for bit (tests/kernel/test_pose.py).
    """

    q: Quat

    @classmethod
    def from_quat(cls, q: Sequence[float]) -> QuatRotation:
        """Rotation.from_quat(q)."""
        return cls(_unit(q))

    @classmethod
    def from_yaw(cls, yaw: float) -> QuatRotation:
        """Rotation.from_euler("z", yaw)."""
        return cls(_yaw_quat(yaw))

    def inv(self) -> QuatRotation:
        """Rotation.inv()."""
        return QuatRotation(_inverse(self.q))

    def __mul__(self, other: QuatRotation) -> QuatRotation:
        """self * other: ``other`` first, then self (Rotation.__mul__)."""
        return QuatRotation(_unit(_compose(self.q, other.q)))

    def apply(self, vector: Sequence[float] | np.ndarray) -> np.ndarray:
        """Rotation.apply(vector) for one vector (the matrix times it, through numpy's matmul as scipy's)."""
        return np.array(_matrix_rows(self.q)) @ np.asarray(vector, dtype=float)

    def as_quat(self) -> Quat:
        """Rotation.as_quat() (not made canonical)."""
        return self.q


def wrap_angle(angle_rad: float) -> float:
    """An angle in (-pi, pi]."""
    wrapped = math.atan2(math.sin(angle_rad), math.cos(angle_rad))
    return math.pi if wrapped == -math.pi else wrapped


@dataclass(frozen=True)
class Frame:
    """A rigid transform: rotation R (3x3) and translation t (3,), mapping local points to world."""

    R: np.ndarray
    t: np.ndarray

    @classmethod
    def from_pose(cls, pose: m.Pose) -> Frame:
        """The frame of a bus pose."""
        return cls(rotation_matrix(pose.orientation), np.asarray(pose.position, dtype=float))

    @classmethod
    def from_object_pose(cls, pose: ObjectPose) -> Frame:
        """The frame of a scene pose (position and roll/pitch/yaw)."""
        return cls(rpy_matrix(*pose.rpy), np.asarray(pose.position, dtype=float))

    @classmethod
    def from_base(cls, base: m.BaseState) -> Frame:
        """The robot base frame on the floor."""
        return cls(yaw_matrix(base.theta), np.array([base.x, base.y, 0.0]))

    def apply(self, point: Sequence[float] | np.ndarray) -> np.ndarray:
        """A local point (or an (N, 3) array of them) in world coordinates."""
        return np.asarray(point, dtype=float) @ self.R.T + self.t

    def local(self, point: Sequence[float] | np.ndarray) -> np.ndarray:
        """A world point (or an (N, 3) array of them) in this frame's coordinates."""
        return (np.asarray(point, dtype=float) - self.t) @ self.R

    def compose(self, other: Frame) -> Frame:
        """self * other: ``other`` is expressed in this frame."""
        return Frame(self.R @ other.R, self.R @ other.t + self.t)

    def inverse(self) -> Frame:
        """The transform mapping world points back to local ones."""
        return Frame(self.R.T, -self.R.T @ self.t)

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous matrix (what FCL and trimesh take)."""
        out = np.eye(4)
        out[:3, :3] = self.R
        out[:3, 3] = self.t
        return out

    def pose(self) -> m.Pose:
        """The bus pose of this frame (canonical quaternion).

        Kept with the frame, which is never changed in place: the simulator publishes every
        body's pose at every tick, and most bodies stand still.
        """
        cached = self.__dict__.get("_pose")
        if cached is None:
            orientation = _quat_of_matrix(self.R)
            if orientation is None:
                orientation = _quat(_rotation().from_matrix(self.R))
            cached = ((float(self.t[0]), float(self.t[1]), float(self.t[2])), orientation)
            object.__setattr__(self, "_pose", cached)
        return m.Pose(position=cached[0], orientation=cached[1])


def transform_from_pose(pose: m.Pose) -> np.ndarray:
    """4x4 world transform of a bus pose."""
    return Frame.from_pose(pose).matrix()


def transform_from_object_pose(pose: ObjectPose) -> np.ndarray:
    """4x4 world transform of a scene pose."""
    return Frame.from_object_pose(pose).matrix()


def scene_pose(pose: ObjectPose) -> m.Pose:
    """The bus pose of a scene pose."""
    return m.Pose(position=(float(pose.position[0]), float(pose.position[1]), float(pose.position[2])),
                  orientation=quat_from_rpy(*pose.rpy))

"""The Hello Robot Stretch from its own URDF and meshes: convex hulls of its links, posed by forward kinematics.

A second model of the robot, independent of the motion planner's boxes
(services/motion/stretch.py): the simulator and `tamp audit` judge the planner's
motions against it, and `tamp view` draws it. The file is the one the planner's
numbers cite, hello-robot-stretch-urdf's
``RE1V0/stretch_description_RE1V0_tool_stretch_gripper.urdf``, so a disagreement
between the two models is the box model's approximation, not a different robot.

The URDF is read as XML (no ROS). Joint values come from the four numbers the
rest of the system knows: lift, extension, gripper aperture and the base pose.
The extension is split evenly over the four telescoping joints joint_arm_l0..l3
(the real arm's segments slide out together); the wrist yaw and the head stay at
0, as the planner assumes; the two finger joints open by the angle whose fingertip
gap is the aperture (a table computed from the fingertip hulls, so it too comes
from the URDF). Hulls are computed from the visual meshes (about 5 MB for the checked
links) and only the hulls are kept; they are also kept on disk (:func:`hull_cache_dir`),
keyed by the mesh bytes and the versions that compute them, because computing them cost
the simulator about a second of CPU at every start. The meshes as the viewer draws them
(:meth:`StretchUrdf.display_mesh`) are kept there too.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import fcl

URDF_VARIANT = "RE1V0/stretch_description_RE1V0_tool_stretch_gripper.urdf"
"""The URDF inside the stretch_urdf package (the planner's model cites the same file)."""

ARM_JOINTS = ("joint_arm_l0", "joint_arm_l1", "joint_arm_l2", "joint_arm_l3")
"""The telescoping joints; each takes a quarter of the extension."""
FINGER_JOINTS = ("joint_gripper_finger_left", "joint_gripper_finger_right")

BASE_LINKS = ("base_link", "link_left_wheel", "link_right_wheel", "laser")
MAST_LINKS = ("link_mast", "link_head", "link_head_pan", "link_head_tilt")
LIFT_LINKS = ("link_lift",)
ARM_LINKS = ("link_arm_l4", "link_arm_l3", "link_arm_l2", "link_arm_l1", "link_arm_l0")
WRIST_LINKS = ("link_wrist_yaw", "link_gripper", "link_puller")
FINGER_LINKS = ("link_gripper_finger_left", "link_gripper_fingertip_left",
                "link_gripper_finger_right", "link_gripper_fingertip_right")
CHECKED_LINKS = BASE_LINKS + MAST_LINKS + LIFT_LINKS + ARM_LINKS + WRIST_LINKS + FINGER_LINKS
"""Every link with a body worth checking. Left out: the caster (inside the base's footprint, 1 cm
lower; 1348 hull vertices for nothing), the IMU, microphone and ArUco markers (flat parts inside
other links' hulls) and the D435 camera (a 15 MB COLLADA file inside the head tilt link's bounds)."""
GRIPPER_LINKS = ("link_gripper", "link_puller") + FINGER_LINKS
"""The links that hold an object: the gripper body and the fingers (the wrist and arm do not)."""
GRASP_LINK = "link_grasp_center"
"""The point between the fingertips the planner calls the gripper point."""

APERTURE_TABLE_STEP_RAD = 0.01


HULL_CACHE_FORMAT = 1
"""Bumped when what a cached hull file holds changes."""


def hull_cache_dir() -> Path:
    """Where computed link hulls (and drawn meshes) are kept: $TAMP_CACHE_DIR, else $XDG_CACHE_HOME/tamp, else
    ~/.cache/tamp."""
    root = os.environ.get("TAMP_CACHE_DIR")
    if root:
        return Path(root) / "stretch_hulls"
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "tamp" / "stretch_hulls"


@functools.lru_cache(maxsize=1)
def _versions() -> str:
    """The versions of what computes a hull (a new trimesh or numpy may compute it differently); read once
    per process: each read parses a package's METADATA, and 21 links x 3 packages were most of a model's
    start."""
    from importlib.metadata import PackageNotFoundError, version

    out = []
    for package in ("trimesh", "numpy", "scipy"):
        try:
            out.append(f"{package}={version(package)}")
        except PackageNotFoundError:
            out.append(f"{package}=?")
    return ";".join(out)


def urdf_path() -> Path:
    """The installed URDF file (hello-robot-stretch-urdf)."""
    import stretch_urdf

    return Path(stretch_urdf.__file__).parent / URDF_VARIANT


def _floats(text: str | None, default: str) -> np.ndarray:
    return np.array([float(v) for v in (text or default).split()])


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF rpy: roll about x, then pitch about y, then yaw about z (fixed axes), R = Rz Ry Rx."""
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _origin(element: ET.Element | None) -> np.ndarray:
    tf = np.eye(4)
    if element is not None:
        tf[:3, :3] = rpy_matrix(_floats(element.get("rpy"), "0 0 0"))
        tf[:3, 3] = _floats(element.get("xyz"), "0 0 0")
    return tf


def axis_rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    x, y, z = axis
    c, s, v = math.cos(angle_rad), math.sin(angle_rad), 1.0 - math.cos(angle_rad)
    return np.array([[c + x * x * v, x * y * v - z * s, x * z * v + y * s],
                     [y * x * v + z * s, c + y * y * v, y * z * v - x * s],
                     [z * x * v - y * s, z * y * v + x * s, c + z * z * v]])


@dataclass(frozen=True)
class UrdfJoint:
    """One joint: its type, parent and child links, origin (4x4) and unit axis."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray

    def transform(self, value: float) -> np.ndarray:
        """Parent-link frame to child-link frame at joint value ``value`` (m or rad)."""
        if self.kind == "prismatic" and value:
            move = np.eye(4)
            move[:3, 3] = self.axis * value
            return self.origin @ move
        if self.kind in ("revolute", "continuous") and value:
            move = np.eye(4)
            move[:3, :3] = axis_rotation(self.axis, value)
            return self.origin @ move
        return self.origin


@dataclass(frozen=True)
class LinkHull:
    """The convex hull of a link's visual mesh in the link frame: vertices (N, 3), triangles (M, 3)."""

    link: str
    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class DisplayMesh:
    """A link's visual mesh as Rerun takes it: vertices (N, 3) and their normals (N, 3) as float32,
    triangles (M, 3) as uint32."""

    link: str
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray


@dataclass(frozen=True)
class LinkMesh:
    """A link's visual mesh in the link frame (for drawing): vertices (N, 3), triangles (M, 3)."""

    link: str
    vertices: np.ndarray
    faces: np.ndarray


class StretchUrdf:
    """The kinematic tree of the URDF and the hulls of the checked links."""

    def __init__(self, path: Path, links: tuple[str, ...] = CHECKED_LINKS) -> None:
        self.path = path
        root = ET.parse(path).getroot()
        self.joints: dict[str, UrdfJoint] = {}
        for joint in root.findall("joint"):
            axis = _floats(joint.find("axis").get("xyz") if joint.find("axis") is not None else None, "1 0 0")
            norm = float(np.linalg.norm(axis))
            child = joint.find("child").get("link")
            self.joints[child] = UrdfJoint(
                name=joint.get("name"), kind=joint.get("type"), parent=joint.find("parent").get("link"),
                child=child, origin=_origin(joint.find("origin")), axis=axis / norm if norm > 0 else axis)
        self._visuals = {link.get("name"): link.find("visual") for link in root.findall("link")}
        self.links = tuple(name for name in links if self._visual_file(name) is not None)
        self._order = self._topological(tuple(dict.fromkeys((*self.links, GRASP_LINK))))
        self.pose_names: tuple[str, ...] = ("base_link", *self._order)
        self._base_cache: tuple[tuple[float, float, float], np.ndarray] | None = None
        self._cache_keys: dict[str, str] = {}
        self.hulls: dict[str, LinkHull] = {name: self._hull(name) for name in self.links}
        self._convex: dict[str, fcl.Convex] = {}
        self._aperture_rad, self._aperture_m = self._aperture_table()

    def convex(self, link: str) -> fcl.Convex:
        """The FCL geometry of a link's hull, made once per model and shared by every contact check.

        Building one costs FCL about a millisecond (21 links: 27 ms per check set up, as often as a
        simulator is made). Sharing is safe: FCL only reads a geometry during a query, each
        fcl.CollisionObject keeps its own transform, and a check that tells parts apart by geometry
        (services.kernel.robot_contacts) holds each link's once. A race makes two, which is harmless.
        """
        geom = self._convex.get(link)
        if geom is None:
            geom = self._convex[link] = fcl_convex(self.hulls[link])
        return geom

    # -- the tree ---------------------------------------------------------------------------

    def _chain(self, link: str) -> list[str]:
        out = []
        while link in self.joints:
            out.append(link)
            link = self.joints[link].parent
        return out[::-1]

    def _topological(self, links: tuple[str, ...]) -> list[str]:
        """Every link on the way from base_link to ``links``, parents first."""
        order: list[str] = []
        for link in links:
            for name in self._chain(link):
                if name not in order:
                    order.append(name)
        return order

    def joint_values(self, lift_m: float, extension_m: float, aperture_m: float) -> dict[str, float]:
        """URDF joint values for the system's lift, extension and gripper aperture."""
        values = {"joint_lift": lift_m}
        for name in ARM_JOINTS:
            values[name] = extension_m / len(ARM_JOINTS)
        angle = self.finger_angle_rad(aperture_m)
        for name in FINGER_JOINTS:
            values[name] = angle
        return values

    def link_poses(self, base_xy_theta: tuple[float, float, float], lift_m: float, extension_m: float,
                   aperture_m: float) -> dict[str, np.ndarray]:
        """World 4x4 transform of every checked link (and link_grasp_center) for a robot state."""
        names, stacked = self.world_poses(base_xy_theta, lift_m, extension_m, aperture_m)
        return dict(zip(names, stacked, strict=True))

    def world_poses(self, base_xy_theta: tuple[float, float, float], lift_m: float, extension_m: float,
                    aperture_m: float) -> tuple[tuple[str, ...], np.ndarray]:
        """(link names, their world poses stacked (L, 4, 4)): base_link, the checked links, link_grasp_center."""
        names, local = self.base_poses(lift_m, extension_m, aperture_m)
        return names, base_matrix(base_xy_theta) @ local

    def base_poses(self, lift_m: float, extension_m: float, aperture_m: float
                   ) -> tuple[tuple[str, ...], np.ndarray]:
        """The links' poses in the base frame, stacked (L, 4, 4); the last joint values' are kept, since
        they stay the same for every tick the base drives or turns."""
        key = (lift_m, extension_m, aperture_m)
        cached = self._base_cache  # one read: another thread may replace it, never half of it
        if cached is None or cached[0] != key:
            values = self.joint_values(lift_m, extension_m, aperture_m)
            poses = {"base_link": np.eye(4)}
            for link in self._order:
                joint = self.joints[link]
                poses[link] = poses[joint.parent] @ joint.transform(values.get(joint.name, 0.0))
            cached = self._base_cache = (key, np.stack([poses[name] for name in self.pose_names]))
        return self.pose_names, cached[1]

    # -- geometry ------------------------------------------------------------------------------

    def _visual_file(self, link: str) -> tuple[Path, np.ndarray, np.ndarray] | None:
        """(mesh file, scale, visual origin) of a link's visual mesh, or None if it has none."""
        visual = self._visuals.get(link)
        mesh = visual.find("geometry/mesh") if visual is not None else None
        if mesh is None:
            return None
        return (self.path.parent / mesh.get("filename"), _floats(mesh.get("scale"), "1 1 1"),
                _origin(visual.find("origin")))

    def visual_mesh(self, link: str) -> LinkMesh:
        """The link's visual mesh in its frame (scale and visual origin applied)."""
        import trimesh

        found = self._visual_file(link)
        if found is None:
            raise KeyError(f"{link} has no visual mesh in {self.path.name}")
        path, scale, origin = found
        mesh = trimesh.load(path, force="mesh")
        vertices = (np.asarray(mesh.vertices) * scale) @ origin[:3, :3].T + origin[:3, 3]
        return LinkMesh(link, vertices, np.asarray(mesh.faces, dtype=np.int64))

    def _cache_file(self, link: str, kind: str) -> Path:
        """The disk cache's file for what is computed of a link's mesh (``kind``: "hull" or "display"), keyed
        by the mesh bytes, its scale and origin, and the versions of what computes it. The key is computed
        once per link (reading and hashing the meshes is 9 MB; the hull and the drawn mesh share it)."""
        key = self._cache_keys.get(link)
        if key is None:
            found = self._visual_file(link)
            if found is None:
                raise KeyError(f"{link} has no visual mesh in {self.path.name}")
            path, scale, origin = found
            digest = hashlib.sha256()
            for part in (str(HULL_CACHE_FORMAT).encode(), _versions().encode(), path.read_bytes(),
                         np.asarray(scale, dtype=float).tobytes(), np.asarray(origin, dtype=float).tobytes()):
                digest.update(len(part).to_bytes(8, "little"))
                digest.update(part)
            key = self._cache_keys[link] = digest.hexdigest()[:24]
        name = link if kind == "hull" else f"{link}-{kind}"  # hull files keep the names they had
        return hull_cache_dir() / f"{name}-{key}.npz"

    def _hull(self, link: str) -> LinkHull:
        """The link's hull: from the disk cache if it holds this mesh's, else computed (and kept there)."""
        cached = self._cache_file(link, "hull")
        data = _cached(cached, ("vertices", "faces"))
        if data is not None:
            return LinkHull(link, data["vertices"].astype(float), data["faces"].astype(np.int64))
        hull = self._computed_hull(link)
        _keep(cached, {"vertices": hull.vertices, "faces": hull.faces})
        return hull

    def display_mesh(self, link: str) -> DisplayMesh:
        """The link's visual mesh as the viewer draws it, from the disk cache if it holds it, else computed
        (and kept there): importing trimesh, loading the 21 meshes and their normals were a second of CPU
        at every `tamp view`'s start."""
        cached = self._cache_file(link, "display")
        data = _cached(cached, ("vertices", "faces", "normals"))
        if data is not None:
            return DisplayMesh(link, data["vertices"], data["faces"], data["normals"])
        import trimesh

        mesh = self.visual_mesh(link)
        normals = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).vertex_normals
        shown = DisplayMesh(link, mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32),
                            np.asarray(normals).astype(np.float32))
        _keep(cached, {"vertices": shown.vertices, "faces": shown.faces, "normals": shown.normals})
        return shown

    def _computed_hull(self, link: str) -> LinkHull:
        import trimesh

        mesh = self.visual_mesh(link)
        hull = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).convex_hull
        return LinkHull(link, np.asarray(hull.vertices, dtype=float), np.asarray(hull.faces, dtype=np.int64))

    def world_vertices(self, link: str, pose: np.ndarray) -> np.ndarray:
        """The hull vertices of a link at a world pose."""
        return self.hulls[link].vertices @ pose[:3, :3].T + pose[:3, 3]

    # -- the gripper ----------------------------------------------------------------------------

    def _aperture_table(self) -> tuple[np.ndarray, np.ndarray]:
        """Finger angle -> gap between the fingertip hulls, over the joints' range, from the URDF."""
        import fcl

        left, right = "link_gripper_fingertip_left", "link_gripper_fingertip_right"
        if left not in self.hulls or right not in self.hulls:
            return np.array([0.0, 1.0]), np.array([0.0, 1.0])
        upper = min(self._limit(name) for name in FINGER_JOINTS)
        angles = np.arange(0.0, upper + 1e-9, APERTURE_TABLE_STEP_RAD)
        geoms = {name: self.convex(name) for name in (left, right)}
        gaps = []
        for angle in angles:
            poses = self._finger_poses(float(angle))
            objects = [fcl.CollisionObject(geoms[name], fcl_transform(poses[name])) for name in (left, right)]
            result = fcl.DistanceResult()
            gap = fcl.distance(objects[0], objects[1], fcl.DistanceRequest(), result)
            gaps.append(max(0.0, float(gap)))
        return angles, np.maximum.accumulate(np.array(gaps))

    def _finger_poses(self, angle_rad: float) -> dict[str, np.ndarray]:
        poses = {"base_link": np.eye(4)}
        values = {name: angle_rad for name in FINGER_JOINTS}
        for link in self._order:
            joint = self.joints[link]
            poses[link] = poses[joint.parent] @ joint.transform(values.get(joint.name, 0.0))
        return poses

    def _limit(self, joint_name: str) -> float:
        root = ET.parse(self.path).getroot()
        for joint in root.findall("joint"):
            if joint.get("name") == joint_name and joint.find("limit") is not None:
                return float(joint.find("limit").get("upper"))
        return 0.6

    def finger_angle_rad(self, aperture_m: float) -> float:
        """The finger joint angle whose fingertip gap is ``aperture_m`` (clamped to the joints' range)."""
        return float(np.interp(aperture_m, self._aperture_m, self._aperture_rad))

    def aperture_m(self, finger_angle_rad: float) -> float:
        """The fingertip gap at a finger joint angle."""
        return float(np.interp(finger_angle_rad, self._aperture_rad, self._aperture_m))


def _cached(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    """The named arrays of a cache file, or None if it is not there (or unreadable: it is computed again)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in names}
    except (OSError, KeyError, ValueError):
        return None


def _keep(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write arrays to the cache, whole or not at all (a parallel process may be writing the file too)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass  # a read-only home: the hull is computed again next time, nothing else changes


def base_matrix(base_xy_theta: tuple[float, float, float]) -> np.ndarray:
    """The 4x4 world pose of base_link for a base pose (x, y, theta) on the floor."""
    x, y, theta = base_xy_theta
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def fcl_transform(pose: np.ndarray) -> fcl.Transform:
    """An FCL transform of a 4x4 pose (fcl is imported here, not at the top: drawing needs no FCL)."""
    import fcl

    return fcl.Transform(np.ascontiguousarray(pose[:3, :3]), np.ascontiguousarray(pose[:3, 3]))


def fcl_convex(hull: LinkHull) -> fcl.Convex:
    """An FCL convex geometry of a link hull, a new object each call (StretchUrdf.convex keeps one per link)."""
    import fcl

    faces = np.column_stack([np.full(len(hull.faces), 3), hull.faces]).ravel()
    return fcl.Convex(np.ascontiguousarray(hull.vertices), len(hull.faces), faces.tolist())


@functools.lru_cache(maxsize=1)
def stretch_model() -> StretchUrdf:
    """The Stretch of the installed URDF, parsed and hulled once per process."""
    return StretchUrdf(urdf_path())

"""The motion planner's view of one world snapshot, and the cache of what is expensive to derive.

Object geometry, FCL obstacles, the free-space alley and its roadmap depend only on the
scene and the objects' poses, so they are computed once per distinct snapshot (keyed by
a hash of exactly those inputs) and reused by every request on the same world. The
cache only saves time: a hit returns what a miss would compute.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import msgspec
import numpy as np
from shapely.geometry.base import BaseGeometry

from services.kernel import stretch as st
from services.kernel.errors import SceneError, WorldError
from services.kernel.messages import MotionWorld
from services.kernel.pose import transform_from_object_pose, transform_from_pose
from services.kernel.scene import Scene
from services.kernel.scene_loader import checked_scene
from services.motion.collision import CollisionWorld
from services.motion.free_space import free_space_alley
from services.motion.geometry import ObjectGeometry, build_geometry
from services.motion.roadmap import Roadmap, visibility_roadmap

CACHE_SIZE = 32


@dataclass
class DerivedWorld:
    """Everything derived from a scene + object poses."""

    scene: Scene
    geoms: dict[str, ObjectGeometry]
    collision: CollisionWorld
    free_space: BaseGeometry
    roadmap: Roadmap


_cache: OrderedDict[str, DerivedWorld] = OrderedDict()
_lock = threading.Lock()
_ENCODER = msgspec.json.Encoder(order="deterministic")


def world_key(world: MotionWorld) -> str:
    """Hash of the inputs derived data depends on: the scene, the objects' poses, what is held."""
    payload = _ENCODER.encode([world.scene, sorted(world.objects, key=lambda o: o.name), world.held])
    return hashlib.sha256(payload).hexdigest()


def derive_world(world: MotionWorld) -> DerivedWorld:
    """Build the derived world (uncached)."""
    try:
        scene = checked_scene(world.scene, source="world.scene", task=False)
    except SceneError as exc:
        raise WorldError(str(exc)) from None
    poses = {o.name: o.pose for o in world.objects}
    geoms: dict[str, ObjectGeometry] = {}
    for obj in sorted(scene.objects, key=lambda o: o.name):
        where = "world.objects" if obj.name in poses else "world.scene.objects"
        try:
            tf = (
                transform_from_pose(poses[obj.name])
                if obj.name in poses
                else transform_from_object_pose(obj.pose)
            )
            if not np.all(np.isfinite(tf)):
                raise ValueError("pose is not finite")
        except ValueError as exc:
            raise WorldError(f"{where}[{obj.name!r}].pose: {exc}") from exc
        try:
            geoms[obj.name] = build_geometry(obj, tf)
        except (OSError, ValueError) as exc:
            raise WorldError(f"object {obj.name!r}: {exc}") from exc
    alley = scene.environment.alley
    # the held object travels with the robot: it is no floor obstacle (nor an arm obstacle, see arm.py)
    footprints = [g.footprint() for name, g in geoms.items() if name != world.held]
    free = free_space_alley(
        scene.environment, footprints, st.BASE_RADIUS_M, alley.min_clearance_m, alley.max_clearance_m
    )
    return DerivedWorld(scene, geoms, CollisionWorld(list(geoms.values())), free, visibility_roadmap(free))


def _check_finite(world: MotionWorld) -> None:
    """NaN or infinite robot/arm numbers would poison every geometric test: refuse them by name."""
    for path, value in (
        ("world.robot.x", world.robot.x),
        ("world.robot.y", world.robot.y),
        ("world.robot.theta", world.robot.theta),
        ("world.arm.lift_m", world.arm.lift_m),
        ("world.arm.extension_m", world.arm.extension_m),
        ("world.arm.gripper_m", world.arm.gripper_m),
    ):
        if not math.isfinite(value):
            raise WorldError(f"{path} is {value}, not a finite number")


def cached_world(world: MotionWorld) -> DerivedWorld:
    """The derived world for a snapshot, from the cache when the same snapshot was seen before.

    The robot's and the arm's numbers are checked on every call: they are not part of the key, so a cached
    world must not let a request with a NaN or infinite heading through (the fuzz test found one).
    """
    _check_finite(world)
    key = world_key(world)
    with _lock:
        hit = _cache.get(key)
        if hit is not None:
            _cache.move_to_end(key)
            return hit
    derived = derive_world(world)
    with _lock:
        _cache[key] = derived
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return derived


def clear_cache() -> None:
    """Forget every derived world (benchmarks measure cold calls with it)."""
    with _lock:
        _cache.clear()

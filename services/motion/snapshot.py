"""One motion request as the planner sees it: the derived world plus the robot's state, and lookups.

Everything a step form or the navigation controller asks of "the world now" goes
through a :class:`Snapshot`: which object a name is, which location a step means,
what the gripper carries (as part of the arm), where a grasp or a container is. A
lookup that fails is an infeasible step (StepInfeasible with its stage), never a
crash.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from services.kernel import stretch as st
from services.kernel.errors import StepInfeasible, WorldError
from services.kernel.messages import BaseState, MotionRequest, ObjectState, Trajectory
from services.kernel.scene_loader import derive_can_carry
from services.kernel.step import loc_index, loc_name
from services.motion.arm import Carried, tip_world
from services.motion.geometry import ObjectGeometry, target_point, tool_tip_local
from services.motion.world_model import DerivedWorld

FINGER_CLEARANCE_M = 0.03
"""A grasp point is raised to at least this above the object's bottom so the fingers
(1.8 cm below the grasp centre) stay above the surface the object rests on."""


@dataclass
class Motion:
    """A primitive's result before it becomes a reply."""

    trajectory: Trajectory
    end_base: BaseState
    end_arm: tuple[float, float]
    gripper_m: float
    samples: list[tuple[float, float, float]] = field(default_factory=list)
    moved: list[ObjectState] = field(default_factory=list)
    """Objects the motion slides (a push), at their end poses."""


class Snapshot:
    """One request being planned: the derived world plus the robot's state."""

    def __init__(self, request: MotionRequest, derived: DerivedWorld) -> None:
        self.request = request
        self.world = request.world
        self.derived = derived
        self.base = self.world.robot
        self.arm = (self.world.arm.lift_m, self.world.arm.extension_m)
        self.gripper_m = self.world.arm.gripper_m
        if request.seed < 0:  # numpy refuses negative seeds with a bare ValueError
            raise WorldError(f"seed {request.seed} must be >= 0")
        self.rng = np.random.default_rng(request.seed)
        self.samples: list[tuple[float, float, float]] = []

    @property
    def held(self) -> str | None:
        return self.world.held

    def can_carry(self, name: str) -> bool:
        """Whether the robot can carry the object (the scene's rule: mass, width, overrides)."""
        return bool(derive_can_carry(self.derived.scene).get(name))

    def geom(self, name: str) -> ObjectGeometry:
        geom = self.derived.geoms.get(name)
        if geom is None:
            raise StepInfeasible("unknown_object", f"no object {name!r} in the scene", name)
        return geom

    def loc(self, geom: ObjectGeometry, loc: str) -> int:
        """The affordance index a location of ``geom`` names (the step parsed, so it is loc<k>)."""
        k = loc_index(loc)
        if k > len(geom.obj.affordances):
            raise StepInfeasible(
                "unknown_object",
                f"{geom.name} has no location {loc} ({len(geom.obj.affordances)} affordances)",
                geom.name,
            )
        return k

    def carried_as(self, geom: ObjectGeometry, k: int | None) -> Carried:
        """``geom`` held in the gripper as it is now, at grasp location k (None: no tip offset)."""
        grip = st.gripper_in_base(*self.arm)

        def held(points: np.ndarray) -> np.ndarray:
            return np.array([st.world_to_base(self.base, v) for v in points]) - grip

        verts = held(geom.vertices())
        pieces = geom.pieces()
        parts = tuple(held(p) for p in pieces) if len(pieces) > 1 else ()
        aperture = st.grip_width_m(geom.obj)
        tip = np.zeros(3) if k is None else held(geom.to_world(tool_tip_local(geom.obj, k))[None])[0]
        return Carried(geom.name, verts, tip, aperture, parts)

    def carried(self) -> Carried | None:
        """The held object as part of the arm, from the snapshot (None when nothing is held)."""
        if self.world.held is None:
            return None
        geom = self.geom(self.world.held)
        k = self.world.held_loc
        if k is not None and k < 1:
            raise StepInfeasible("bad_step", f"world.held_loc {k} is not a location (they count from 1)", geom.name)
        if k is not None:
            self.loc(geom, loc_name(k))
        return self.carried_as(geom, k)

    def grasp_point(self, geom: ObjectGeometry, k: int) -> np.ndarray:
        """Where the gripper closes on ``geom`` for location k (above the surface it rests on)."""
        point = target_point(geom, k)
        if not geom.is_container:
            point[2] = max(
                point[2], geom.bottom_z() + min(FINGER_CLEARANCE_M, geom.top_z() - geom.bottom_z())
            )
        return point

    def grasp_axis(self, geom: ObjectGeometry) -> np.ndarray | None:
        """World direction of the object's long side if the gripper cannot close across it, else None."""
        props = geom.obj.properties
        if max(props.length, props.width) <= st.GRIPPER_MAX_M:
            return None
        axis = geom.transform[:2, 0] if props.length >= props.width else geom.transform[:2, 1]
        norm = float(np.linalg.norm(axis))
        return None if norm < 1e-6 else axis / norm

    def container_of_tip(self, carried: Carried | None) -> str | None:
        """The container the end effector is in now (entered by the tip only), if any."""
        return self.container_at(tip_world(self.base, carried, self.arm), self.world.held)

    def container_at(self, point: np.ndarray, ignore: str | None) -> str | None:
        """The (first by name) container whose outer box holds ``point``, other than ``ignore``."""
        for name, geom in sorted(self.derived.geoms.items()):
            if (
                geom.is_container
                and name != ignore
                and geom.bottom_z() <= point[2] <= geom.top_z()
                and geom.footprint().covers(shapely.Point(point[0], point[1]))
            ):
                return name
        return None

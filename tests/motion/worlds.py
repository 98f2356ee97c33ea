"""Small hand-made worlds for the motion planner's tests (built from dicts, no scene files needed)."""

from __future__ import annotations

from typing import Any

import msgspec
import numpy as np

from services.kernel import messages as m
from services.kernel.scene import Scene
from services.kernel.step import Step
from services.motion.arm import Carried
from services.planner.sim_state import SimState

IDENTITY = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]


def _block(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float]) -> np.ndarray:
    return np.array([[sx, sy, sz] for sx in x for sy in y for sz in z])


STICK = Carried("stick", _block((0.0, 0.4), (-0.015, 0.015), (-0.03, 0.0)), np.array([0.4, 0.0, -0.015]))
"""A 0.4 m stick held along base +x from the gripper point (its tip at the far end)."""
HOOK = Carried("hook", np.vstack([_block((0.0, 0.4), (-0.015, 0.015), (-0.03, 0.0)),
                                  _block((0.38, 0.4), (0.015, 0.2), (-0.03, 0.0))]),
               np.array([0.39, 0.19, -0.015]),
               pieces_m=(_block((0.0, 0.4), (-0.015, 0.015), (-0.03, 0.0)),
                         _block((0.38, 0.4), (0.015, 0.2), (-0.03, 0.0))))
"""The stick with a tine at its end: two pieces, so the space in its bend is free."""


def box(
    name: str,
    x: float,
    y: float,
    size: tuple[float, float, float],
    z: float = 0.0,
    yaw: float = 0.0,
    shape: str = "box",
    affordances: list[dict] | None = None,
    mass: float = 20.0,
) -> dict[str, Any]:
    """An object dict; size is (length, width, height)."""
    length, width, height = size
    return {
        "name": name,
        "pose": {"position": [x, y, z], "rpy": [0.0, 0.0, yaw]},
        "properties": {"length": length, "width": width, "height": height, "mass": mass},
        "shape": shape,
        "affordances": affordances or [],
    }


def affordance(obj_pose=(0.0, 0.0, 0.0), ee=(0.0, 0.0, 0.0), name: str = "liquid", has: bool = False) -> dict:
    return {
        "name": name,
        "able": True,
        "has": has,
        "manipulation": {"obj_pose": list(obj_pose), "obj_R": IDENTITY, "EE": list(ee)},
    }


def ladle(x: float, y: float, z: float, yaw: float = 0.0) -> dict:
    """The paper's ladle: 25 x 3 x 3 cm, loc1 at the handle (tip 24 cm further), loc2 in the middle."""
    return box(
        "ladle",
        x,
        y,
        (0.25, 0.03, 0.03),
        z=z,
        yaw=yaw,
        mass=0.1,
        affordances=[affordance((-0.12, 0, 0), (0.24, 0, 0)), affordance((0, 0, 0), (0.12, 0, 0))],
    )


def scene_dict(
    objects: list[dict],
    *,
    size_m: float = 4.0,
    robot=(0.5, 0.5, 0.0),
    min_clearance: float = 0.3,
    max_clearance: float = 0.8,
) -> dict[str, Any]:
    return {
        "name": "test",
        "robot": {"pose": {"x": robot[0], "y": robot[1], "theta": robot[2]}},
        "environment": {
            "boundary": [[0, 0], [size_m, 0], [size_m, size_m], [0, size_m]],
            "alley": {"min_clearance_m": min_clearance, "max_clearance_m": max_clearance},
        },
        "objects": objects,
        "task": {"goal": ["has_liquid(bowl)"]},
    }


def scene(objects: list[dict], **kw) -> Scene:
    return msgspec.convert(scene_dict(objects, **kw), Scene)


def world(
    objects: list[dict],
    *,
    robot=(0.5, 0.5, 0.0),
    lift_m: float = 0.2,
    extension_m: float = 0.0,
    held: str | None = None,
    held_loc: int | None = None,
    poses: list[m.ObjectState] | None = None,
    **kw,
) -> m.MotionWorld:
    return m.MotionWorld(
        scene=scene(objects, **kw),  # the scene's start pose: motion plans from world.robot
        robot=m.BaseState(*robot),
        arm=m.ArmState(lift_m=lift_m, extension_m=extension_m, gripper_m=0.1),
        objects=poses or [],
        held=held,
        held_loc=held_loc,
    )


def request(step: str | Step, w: m.MotionWorld, seed: int = 0) -> m.MotionRequest:
    """A simulate-mode request for ``step`` (its text is parsed, as decoding a request does)."""
    typed = step if isinstance(step, Step) else Step.parse(step)
    return m.MotionRequest(request_id="t", step=typed, mode="simulate", seed=seed, world=w)


def initial_world(scene: Scene) -> m.MotionWorld:
    """The snapshot at the start of an episode: the scene's robot and object poses, arm tucked."""
    return SimState.initial(scene).to_motion_world(scene)


def after(w: m.MotionWorld, reply: m.MotionReply) -> m.MotionWorld:
    """The snapshot after a step, as the feasibility loop carries it (unchanged if infeasible)."""
    if not reply.feasible:
        return w
    sim = SimState.from_world(w)
    sim.apply(reply.step, reply)
    return sim.to_motion_world(w.scene)

"""A small kitchen for the bridge's tests, and helpers to run the simulator to completion."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.scene import Scene
from services.kernel.scene_loader import scene_from_dict
from services.robot_bridge.sim_backend import SimStretch

DT_S = 0.02
REPO = Path(__file__).resolve().parents[2]


def kitchen_dict(**sim: Any) -> dict[str, Any]:
    """Room 4 x 4 m; a table with a ladle on it; a pot (soup) and a bowl on the floor; a cup."""
    def box(name, x, y, z, length, width, height, shape="box", affordances=()):
        return {"name": name, "pose": {"position": [x, y, z]},
                "properties": {"length": length, "width": width, "height": height, "mass": 1.0},
                "shape": shape, "affordances": list(affordances)}

    liquid = {"name": "liquid", "manipulation": {"obj_pose": [0, 0, 0], "EE": [0, 0, 0]}}
    return {
        "name": "kitchen",
        "robot": {"pose": {"x": 1.0, "y": 1.0, "theta": 0.0}},
        "environment": {"boundary": [[0, 0], [4, 0], [4, 4], [0, 4]]},
        "objects": [
            box("table", 1.0, 3.25, 0.0, 0.8, 0.5, 0.6),
            box("ladle", 1.0, 3.1, 0.6, 0.25, 0.03, 0.03, affordances=[
                {"name": "liquid", "manipulation": {"obj_pose": [-0.12, 0, 0], "EE": [0.24, 0, 0]}},
                {"name": "liquid", "manipulation": {"obj_pose": [0, 0, 0], "EE": [0.12, 0, 0]}}]),
            box("pot", 3.0, 1.0, 0.0, 0.4, 0.4, 0.25, "container", [dict(liquid, has=True)]),
            box("bowl", 3.0, 3.0, 0.0, 0.3, 0.3, 0.14, "container", [liquid]),
            box("cup", 2.0, 2.0, 0.0, 0.08, 0.08, 0.1, affordances=[liquid]),
        ],
        "task": {"goal": ["has_liquid(bowl)"]},
        "sim": dict(sim),
    }


def kitchen(**sim: Any) -> Scene:
    return scene_from_dict(kitchen_dict(**sim), source="kitchen")


def run_until_idle(sim: SimStretch, cmd: m.RobotCommand, max_s: float = 120.0) -> list[Any]:
    """Execute a command tick by tick until it ends; returns its outcomes."""
    sim.execute(cmd)
    for _ in range(int(max_s / DT_S)):
        if not sim.busy:
            break
        sim.step(DT_S)
    assert not sim.busy, f"{cmd.command_id} still running after {max_s} s"
    return sim.outcomes()


def reach_pose(point: np.ndarray, theta: float, extension_m: float) -> tuple[tuple[float, float, float],
                                                                             tuple[float, float]]:
    """A base pose and [z, d] that put the gripper point on ``point`` (inverse of gripper_position)."""
    local = np.array([st.GRIPPER_OFFSET_X_M, -(st.GRIPPER_RETRACTED_Y_M + extension_m)])
    c, s = math.cos(theta), math.sin(theta)
    world = np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]])
    x, y = float(point[0] - world[0]), float(point[1] - world[1])
    return (x, y, theta), (float(point[2]) - st.GRIPPER_Z_OFFSET_M, extension_m)


FINGER_CLEARANCE_M = 0.03
"""Grasps are raised this far above the object's bottom, as the motion planner raises them: the
fingertips hang 1.8 cm below the grasp centre, and the simulator's contact check would find them
in the table otherwise."""


def grip_ladle(sim: SimStretch, loc: int = 1, command_id: str = "grip") -> list[Any]:
    """Drive to the ladle on the table (arm pointing +y) and grip it at ``loc``, raised as the planner does.

    The lift rises to the grasp height before the base drives (the planner's pre_arm), so the
    gripper comes over the table's edge, not into it.
    """
    point = sim.world.grasp_point("ladle", loc) + np.array([0.0, 0.0, FINGER_CLEARANCE_M])
    base, arm = reach_pose(point, math.pi, 0.2)
    cmd = m.RobotCommand(command_id=command_id, kind="grip", object="ladle", grasp_loc=loc,
                         trajectory=m.Trajectory(pre_arm=[(arm[0], 0.0)], base=[base], arm=[arm]))
    return run_until_idle(sim, cmd)

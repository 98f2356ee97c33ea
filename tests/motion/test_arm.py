"""GENERATEARMWP on hand-made geometry with answers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.kernel import stretch as st
from services.kernel.messages import BaseState
from services.motion.arm import ARM_CLEARANCE_M, Carried, aim, arm_waypoints
from services.motion.world_model import derive_world
from tests.motion.worlds import box, world

POT = box("pot", 2.0, 1.0, (0.4, 0.4, 0.25), shape="container")
RIM_M = 0.25
# the paper's ladle held at its handle, lying along the arm: it spans 0.005 m behind the grasp
# point to 0.245 m beyond it (outward = base -y), 3 cm tall, grasped at its top
LADLE_VERTS = np.array([[x, y, z] for x in (-0.015, 0.015) for y in (0.005, -0.245) for z in (-0.03, 0.0)])
LADLE_TIP = np.array([0.0, -0.24, -0.03])


def ladle() -> Carried:
    return Carried("ladle", LADLE_VERTS, LADLE_TIP)


def test_tool_into_an_open_pot_rises_above_the_rim_then_lowers_to_the_goal():
    derived = derive_world(world([POT]))
    goal = np.array([2.0, 1.0, 0.03])  # centre of the pot, 2 cm above its 1 cm bottom
    base = BaseState(2.0, 1.8, 0.0)
    res = arm_waypoints(
        base, LADLE_TIP, goal, derived.collision, "place", start_arm=(0.2, 0.0), carried=ladle(), target="pot"
    )
    assert res.reachable, res.reason
    (z1, d0), (z1b, d1), (z2, d2) = res.waypoints
    assert d0 == 0.0 and z1b == z1 and d1 == d2
    lowest_tool_z = z1 + st.GRIPPER_Z_OFFSET_M + LADLE_VERTS[:, 2].min()
    assert lowest_tool_z >= RIM_M  # the tool passes over the rim, not through the wall
    assert z1 + st.GRIPPER_BOX_Z_OFFSET_M[0] >= RIM_M  # so does the gripper
    assert lowest_tool_z <= RIM_M + ARM_CLEARANCE_M + 0.02  # ... and no higher than the 1 cm search needs
    assert z2 == pytest.approx(goal[2] - st.GRIPPER_Z_OFFSET_M - LADLE_TIP[2], abs=1e-6)
    # the tip ends on the goal
    turned = BaseState(base.x, base.y, res.theta)
    tip = st.base_to_world(turned, st.gripper_in_base(z2, d2) + LADLE_TIP)
    assert np.allclose(tip, goal, atol=1e-6)


def test_bare_gripper_into_the_pot_collides_with_the_far_wall():
    # without a tool the gripper body itself would have to enter the 25 cm deep pot
    derived = derive_world(world([POT]))
    res = arm_waypoints(
        BaseState(2.0, 1.8, 0.0),
        np.zeros(3),
        np.array([2.0, 1.0, 0.03]),
        derived.collision,
        "place",
        start_arm=(0.2, 0.0),
        target="pot",
    )
    assert not res.reachable and res.stage == "arm_collision" and res.obstacle == "pot"


def test_held_tool_reaches_what_the_bare_gripper_cannot():
    derived = derive_world(world([]))
    goal = np.array([2.0, 1.0, 0.5])
    base = BaseState(2.0, 2.05, 0.3)  # 1.05 m away: bare needs ~0.70 m of extension
    bare = arm_waypoints(base, np.zeros(3), goal, derived.collision, "reach")
    tool = arm_waypoints(base, LADLE_TIP, goal, derived.collision, "place", carried=ladle())
    assert not bare.reachable and bare.stage == "reach"
    assert tool.reachable, tool.reason
    _, _, d_bare = aim(base, np.zeros(3), goal)
    assert tool.waypoints[-1][1] == pytest.approx(d_bare - 0.24, abs=1e-3)


def test_goal_above_the_lift_range_is_a_joint_limit():
    derived = derive_world(world([]))
    res = arm_waypoints(
        BaseState(2.0, 1.7, 0.0), np.zeros(3), np.array([2.0, 1.0, 1.5]), derived.collision, "reach"
    )
    assert not res.reachable and res.stage == "joint_limit"


def test_heading_puts_the_goal_on_the_arm_line():
    base = BaseState(1.0, 1.0, 2.0)
    goal = np.array([1.3, 1.7, 0.4])
    theta, lift, ext = aim(base, np.zeros(3), goal)
    gripper = st.gripper_position(BaseState(1.0, 1.0, theta), lift, ext)
    assert np.allclose(gripper, goal, atol=1e-9)
    assert math.isfinite(theta)


def test_a_mesh_obstacle_blocks_like_the_box_it_models(tmp_path):
    import trimesh

    path = tmp_path / "crate.stl"
    mesh = trimesh.creation.box(extents=(0.3, 0.1, 0.5))
    mesh.apply_translation((0, 0, 0.25))  # mesh frame: z = 0 at the bottom
    mesh.export(path)
    base = BaseState(2.0, 2.05, 0.0)
    results = []
    for shape in ("box", {"mesh": str(path)}):
        crate = box("crate", 2.0, 1.6, (0.3, 0.1, 0.5), shape=shape)
        derived = derive_world(world([crate]))
        # behind the crate: below its top the arm tube would have to pass through it; just above, it clears
        results.append(
            [
                arm_waypoints(base, np.zeros(3), np.array([2.0, 1.25, z]), derived.collision, "reach")
                for z in (0.3, 0.56)
            ]
        )
    (box_low, box_high), (mesh_low, mesh_high) = results
    assert not box_low.reachable and box_low.obstacle == "crate"
    assert not mesh_low.reachable and mesh_low.obstacle == "crate"
    assert box_high.reachable and mesh_high.reachable
    assert mesh_high.waypoints == box_high.waypoints

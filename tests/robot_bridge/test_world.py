"""Grasped objects move with the gripper, released ones fall, affordance effects need the tip in place."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.kernel import messages as m
from services.kernel.pose import Frame
from services.robot_bridge.sim_backend import SimStretch
from services.robot_bridge.world import DO_RADIUS_M, SimWorld
from tests.robot_bridge.fixtures import grip_ladle, kitchen, run_until_idle


def test_grasped_object_moves_rigidly_with_the_gripper():
    sim = SimStretch(kitchen())
    assert grip_ladle(sim)[0].status == "succeeded"
    before = sim.gripper_frame().inverse().compose(sim.world.bodies["ladle"].frame)
    grasp_in_gripper = sim.gripper_frame().local(sim.world.grasp_point("ladle", 1))
    carry = m.Trajectory(arm=[(0.9, 0.2), (0.9, 0.0)], base=[(1.5, 2.0, -1.0)])  # beside the cup at (2, 2)
    outcome = run_until_idle(sim, m.RobotCommand(command_id="carry", kind="trajectory", trajectory=carry))
    assert outcome[0].status == "succeeded"
    ladle = sim.world.bodies["ladle"].frame
    after = sim.gripper_frame().inverse().compose(ladle)
    np.testing.assert_allclose(after.R, before.R, atol=1e-9)
    np.testing.assert_allclose(after.t, before.t, atol=1e-9)
    # the object really went somewhere: it is near the robot's new place, not on the table
    assert math.hypot(ladle.t[0] - 1.5, ladle.t[1] - 2.0) < 0.6
    # the grasp point stays where it was in the gripper frame
    np.testing.assert_allclose(sim.gripper_frame().local(sim.world.grasp_point("ladle", 1)), grasp_in_gripper,
                               atol=1e-9)


def _hold_at(world: SimWorld, name: str, point: tuple[float, float, float], loc: int = 1) -> None:
    """Put an object so its frame origin is at ``point`` and hold it there."""
    body = world.bodies[name]
    body.frame = Frame(body.frame.R, np.asarray(point, dtype=float))
    world.attach(name, loc, Frame(np.eye(3), np.asarray(point, dtype=float)))


@pytest.mark.parametrize(("where", "expected_z"), [
    ((1.0, 3.3, 1.0), 0.6),    # over the table: its top
    ((3.0, 1.0, 0.5), 0.0),    # over the pot (a container): the inside of its bottom
    ((0.5, 0.5, 0.8), 0.0),    # over nothing: the floor
    ((1.0, 3.3, 0.61), 0.6),   # just above the table top
])
def test_released_object_falls_onto_the_surface_below(where, expected_z):
    world = SimWorld(kitchen())
    _hold_at(world, "cup", where)
    assert world.release() == "cup"
    assert world.grasp is None
    frame = world.bodies["cup"].frame
    assert frame.t[2] == pytest.approx(expected_z)
    assert tuple(frame.t[:2]) == pytest.approx(where[:2])


def test_an_object_inside_a_container_does_not_land_on_its_rim():
    world = SimWorld(kitchen())
    world.bodies["pot"].frame = Frame(np.eye(3), np.array([1.0, 3.25, 0.6]))  # the pot on the table
    _hold_at(world, "cup", (1.0, 3.25, 0.7))  # inside the pot, below its rim (0.85)
    world.release()
    assert world.bodies["cup"].frame.t[2] == pytest.approx(0.6)


def _tip_at(world: SimWorld, tip: tuple[float, float, float]) -> None:
    """Hold the ladle at loc 1 so that its tip (obj_pose + EE = +0.12 m along x) is at ``tip``."""
    _hold_at(world, "ladle", (tip[0] - 0.12, tip[1], tip[2]))
    np.testing.assert_allclose(world.tip_point(), tip, atol=1e-9)


DO_POT = {"kind": "do", "affordance": "liquid", "receiver": "ladle", "sender": "pot"}
CEASE_BOWL = {"kind": "cease", "affordance": "liquid", "receiver": "bowl", "sender": "ladle"}


def test_do_needs_the_tip_inside_the_senders_volume():
    world = SimWorld(kitchen())
    _tip_at(world, (3.0, 1.0, 0.40))  # above the pot's rim (0.25)
    reason = world.apply_effect(DO_POT)
    assert reason and "not inside pot" in reason
    assert "liquid" not in world.bodies["ladle"].has
    _tip_at(world, (3.05, 1.0, 0.05))  # inside the pot
    assert world.apply_effect(DO_POT) is None
    assert "liquid" in world.bodies["ladle"].has
    assert "liquid" in world.bodies["pot"].has  # a pot of soup is a source


def test_cease_needs_the_tip_over_the_receiver_and_moves_the_affordance():
    world = SimWorld(kitchen())
    world.bodies["ladle"].has.add("liquid")
    _tip_at(world, (2.5, 3.0, 0.3))  # beside the bowl
    reason = world.apply_effect(CEASE_BOWL)
    assert reason and "not over bowl" in reason
    assert "liquid" in world.bodies["ladle"].has and "liquid" not in world.bodies["bowl"].has
    _tip_at(world, (3.0, 3.05, 0.3))  # above the bowl
    assert world.apply_effect(CEASE_BOWL) is None
    assert "liquid" in world.bodies["bowl"].has
    assert "liquid" not in world.bodies["ladle"].has


def test_do_from_a_non_container_needs_the_tip_near_its_manipulation_point():
    world = SimWorld(kitchen())
    world.bodies["cup"].has.add("liquid")
    effect = {"kind": "do", "affordance": "liquid", "receiver": "ladle", "sender": "cup"}
    _tip_at(world, (2.0 + DO_RADIUS_M * 2, 2.0, 0.0))
    assert "from cup's liquid point" in (world.apply_effect(effect) or "")
    _tip_at(world, (2.0 + DO_RADIUS_M / 2, 2.0, 0.0))
    assert world.apply_effect(effect) is None


def test_an_empty_sender_gives_nothing():
    world = SimWorld(kitchen())
    world.bodies["pot"].has.clear()
    _tip_at(world, (3.0, 1.0, 0.05))
    assert "pot does not have liquid" in (world.apply_effect(DO_POT) or "")
    assert "liquid" not in world.bodies["ladle"].has


def test_effect_without_a_held_tool_fails():
    world = SimWorld(kitchen())
    assert "gripper is empty" in (world.apply_effect(DO_POT) or "")

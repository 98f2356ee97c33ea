"""The contact check and its allowed contacts: each rule covers its roles and geometry, nothing more."""

from __future__ import annotations

import numpy as np
import pytest

from services.kernel.allowed_contacts import ALLOWED_CONTACTS, Roles, allowed_by, collisions
from services.kernel.robot_contacts import Overlap, RobotContacts
from services.kernel.solids import box_solid
from services.kernel.stretch_urdf import GRASP_LINK, stretch_model

MODEL = stretch_model()


def _at(x: float, y: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = (x, y, z)
    return pose


def _world(**bodies):
    """Boxes and containers by name: (size, container, bottom-centre position)."""
    solids = []
    for name, (size, container, where) in bodies.items():
        solid = box_solid(name, size, container)
        solid.pose = _at(*where)
        solids.append(solid)
    return RobotContacts(MODEL, solids), {s.name: s for s in solids}


def test_the_base_in_a_box_and_the_gripper_over_it_clear():
    check, _ = _world(crate=((0.3, 0.3, 0.3), False, (0.1, 0.0, 0.0)))
    parts = {o.link for o in check.overlaps((0.0, 0.0, 0.0), 0.5, 0.0, 0.05)}
    assert "base_link" in parts and all("gripper" not in p and "arm" not in p for p in parts)
    assert check.overlaps((-1.0, 0.0, 0.0), 0.5, 0.0, 0.05) == []


def test_only_the_gripper_may_touch_what_it_grasps():
    grasp = MODEL.link_poses((0.0, 0.0, 0.0), 0.5, 0.1, 0.03)[GRASP_LINK][:3, 3]
    check, solids = _world(ladle=((0.03, 0.25, 0.03), False, (grasp[0], grasp[1], grasp[2] - 0.015)))
    found = check.overlaps((0.0, 0.0, 0.0), 0.5, 0.1, 0.03)
    assert found and all(o.object == "ladle" for o in found)
    assert collisions(found, Roles(held="ladle"), solids) == []
    assert collisions(found, Roles(handling="ladle"), solids) == []
    assert collisions(found, Roles(), solids) == found  # the same contact with no role is a collision
    arm = Overlap("link_arm_l0", "ladle", 0.01, (0.0, 0.0, 0.0))
    assert allowed_by(arm, Roles(held="ladle"), solids) is None


def test_a_held_tool_may_cross_the_wall_of_the_container_its_tip_is_in():
    _, solids = _world(pot=((0.4, 0.4, 0.25), True, (1.0, 0.0, 0.0)))
    wall = Overlap("ladle", "pot", 0.01, (0.8, 0.0, 0.2), held=True)
    assert allowed_by(wall, Roles(held="ladle", tip=np.array([1.0, 0.0, 0.1])), solids).name == "dipping"
    assert allowed_by(wall, Roles(held="ladle", tip=np.array([0.5, 0.0, 0.1])), solids) is None
    assert allowed_by(wall, Roles(held="ladle", tip=np.array([1.0, 0.0, 0.4])), solids) is None  # above the rim


@pytest.mark.parametrize(("bottom_z", "allowed"), [(0.6, True), (0.59, True), (0.5, False)])
def test_a_held_object_may_touch_the_top_it_rests_on(bottom_z, allowed):
    _, solids = _world(table=((0.8, 0.5, 0.6), False, (0.0, 0.0, 0.0)),
                       cup=((0.08, 0.08, 0.1), False, (0.0, 0.0, bottom_z)))
    touch = Overlap("cup", "table", 0.005, (0.0, 0.0, 0.6), held=True)
    assert (allowed_by(touch, Roles(held="cup"), solids) is not None) == allowed


def test_every_rule_says_why():
    assert len({rule.name for rule in ALLOWED_CONTACTS}) == len(ALLOWED_CONTACTS)
    assert all(len(rule.reason) > 40 for rule in ALLOWED_CONTACTS)


def test_the_object_a_command_goes_for():
    from services.kernel.allowed_contacts import handled_object

    assert handled_object("grip", "cup", None) == "cup"
    assert handled_object("ungrip", "cup", "cup") == "cup"
    assert handled_object("trajectory", "cup", None) == "cup"  # gofromto: on the way to grasp it
    assert handled_object("trajectory", "pot", "ladle") is None  # move: the pot is where the ladle goes
    assert handled_object("trajectory", "", None) is None
    assert handled_object("stop", "", None) is None

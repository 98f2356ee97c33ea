"""Targets that are regions (a container's open volume), the empty gripper above a container, the lattice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.kernel import stretch as st
from services.motion import navigation
from services.motion.arm import tip_world
from services.motion.motion_planner import plan_motion
from services.motion.snapshot import Snapshot
from services.motion.target import BELOW_RIM_M, WALL_MARGIN_M, container_region, tip_target
from services.motion.world_model import derive_world
from tests.motion.checker import check_reply
from tests.motion.worlds import affordance, after, box, request, world

STEPS = ["gofromto idle loc1 spoon loc1", "grip spoon loc1", "move spoon loc1 pot loc1",
         "do_liquid spoon loc1 pot loc1"]


def _issue_world():
    """The issue's second case: a 0.2 m tool held at its handle end (tip 0.19 m ahead of the gripper),
    to be dipped 6 cm below the rim of a 0.4 m pot near a 0.6 m bench's front edge."""
    tool = box("spoon", 1.6, 2.85, (0.2, 0.03, 0.03), z=0.6, yaw=math.pi / 2, mass=0.1,
               affordances=[affordance((-0.09, 0, 0), (0.19, 0, 0))])
    pot = box("pot", 2.3, 2.95, (0.4, 0.4, 0.2), z=0.6, shape="container", mass=3.0,
              affordances=[affordance((0, 0, 0.14), (0, 0, 0), has=True)])
    return [box("bench", 2.0, 3.0, (1.2, 0.6, 0.6)), tool, pot]


def _run(objects, steps, robot=(1.0, 1.5, 0.0)):
    w = world(objects, robot=robot)
    replies = []
    for i, step in enumerate(steps):
        reply = plan_motion(request(step, w, seed=i))
        replies.append(reply)
        if not reply.feasible:
            break
        w = after(w, reply)
    return replies


def test_a_dip_aimed_at_the_centre_that_would_put_the_gripper_in_the_wall_uses_the_near_side():
    replies = _run(_issue_world(), STEPS)
    assert all(r.feasible for r in replies), [(str(r.step), r.reason) for r in replies]
    assert all(check_reply(r) == [] for r in replies)
    move = replies[2]
    w = move.request.world
    derived = derive_world(w)
    target = tip_target(derived.geoms["pot"], 1)
    carried = Snapshot(move.request, derived).carried()
    tip = tip_world(move.end_robot, carried, (move.end_arm.lift_m, move.end_arm.extension_m))
    assert target.region.contains(tip), tip
    assert np.linalg.norm(tip[:2] - target.preferred[:2]) > 0.05, "the centre fails: it aimed elsewhere"
    robot_xy = np.array([move.end_robot.x, move.end_robot.y])
    assert np.linalg.norm(tip[:2] - robot_xy) < np.linalg.norm(target.preferred[:2] - robot_xy), "nearer side"


def test_the_region_is_inside_the_walls_below_the_rim_above_the_bottom():
    pot = box("pot", 2.0, 2.0, (0.4, 0.3, 0.2), z=0.6, yaw=0.3, shape="container",
              affordances=[affordance((0.19, 0, 0.5))])
    w = world([pot])
    geom = derive_world(w).geoms["pot"]
    region = container_region(geom)
    assert region.x == pytest.approx((-(0.2 - 0.01 - WALL_MARGIN_M), 0.2 - 0.01 - WALL_MARGIN_M))
    assert region.y == pytest.approx((-(0.15 - 0.01 - WALL_MARGIN_M), 0.15 - 0.01 - WALL_MARGIN_M))
    assert region.z == pytest.approx((0.03, 0.2 - BELOW_RIM_M))
    target = tip_target(geom, 1)
    assert region.contains(target.preferred), "obj_pose outside the volume is moved into it"
    local = region.local(target.preferred)
    assert local == pytest.approx([region.x[1], 0.0, region.z[1]])
    assert all(region.contains(p) for p in region.layer(region.top_z()))


def test_the_empty_gripper_goes_above_a_container_it_cannot_carry_not_into_it():
    pot = box("pot", 2.0, 2.0, (0.4, 0.4, 0.25), z=0.6, shape="container", mass=3.0,
              affordances=[affordance((0, 0, 0), has=True)])
    objects = [box("table", 2.0, 2.1, (0.6, 0.8, 0.6)), pot]
    reply = plan_motion(request("gofromto idle loc1 pot loc1", world(objects)))
    assert reply.feasible, reply.reason
    assert check_reply(reply) == []
    z, _ = reply.trajectory.arm[-1]
    box_bottom = z + st.GRIPPER_BOX_Z_OFFSET_M[0]
    assert box_bottom >= 0.6 + 0.25, "the gripper's box stays above the rim"


def test_the_lattice_finds_what_sampling_did_not(monkeypatch):
    monkeypatch.setattr(navigation, "sample_base_pose", lambda *a, **k: np.zeros((0, 2)))
    replies = _run(_issue_world(), STEPS)
    assert all(r.feasible for r in replies), [(str(r.step), r.reason) for r in replies]
    assert all(check_reply(r) == [] for r in replies)
    for r in replies:
        if r.trajectory.base:
            x, y, _ = r.trajectory.base[-1]
            k = np.array([x, y]) / 0.04
            assert np.allclose(k, np.round(k), atol=1e-6), "a lattice position"


def test_an_arm_that_cannot_retract_fails_at_the_start_with_stage_retract():
    screen = box("screen", 0.52, 1.0, (0.4, 0.02, 2.0))  # a tall screen the extended arm reaches through
    cup = box("cup", 2.5, 2.5, (0.06, 0.06, 0.1), z=0.6, mass=0.1, affordances=[affordance()])
    objects = [screen, box("table", 2.5, 2.5, (0.5, 0.5, 0.6)), cup]
    w = world(objects, robot=(0.5, 0.5, math.pi), lift_m=0.55, extension_m=0.3)
    reply = plan_motion(request("gofromto idle loc1 cup loc1", w))
    assert not reply.feasible and reply.stage == "retract", (reply.stage, reply.reason)
    assert "cannot retract before driving" in reply.reason



def test_the_aims_the_lattice_search_found_clear_get_the_same_answer_without_their_goal_check_repeated():
    """BasePoseSearch._clear_aims checks each opening point's goal configuration and tells GENERATEARMWP,
    which then skips its own first check (the lowering's end): sound only while the lattice's check is at
    least as strict. Around the pot (a post taller than the lift beside it, so that the arm cannot reach over
    from everywhere), each aim it passed gets the same answer from arm_waypoints with its check as without."""
    post = box("post", 2.75, 2.45, (0.3, 0.3, 1.5), mass=50.0)
    replies = _run([*_issue_world(), post], STEPS[:3])
    move = replies[2]
    assert move.feasible, move.reason
    derived = derive_world(move.request.world)
    search = navigation.BasePoseSearch(Snapshot(move.request, derived), tip_target(derived.geoms["pot"], 1), "place")
    region = search.target.region
    current = search.snap.base
    positions = navigation.lattice_positions(
        navigation.reachable_region(derived.free_space, (current.x, current.y)), search.goal, search.reach_band(),
        (current.x, current.y))
    answers = []
    for x, y in positions[::25]:
        base = navigation.BaseState(float(x), float(y), current.theta)
        aims, clear_from = search._clear_aims(base, region.layer(region.top_z()))
        for aim_at in aims[clear_from::9]:
            skipped = search._arm(base, aim_at, search.start_arm, current, goal_clear=True)
            checked = search._arm(base, aim_at, search.start_arm, current, goal_clear=False)
            assert skipped == checked, (x, y, aim_at)
            answers.append(checked.reachable)
    assert len(answers) > 30 and any(answers) and not all(answers), (len(answers), sum(answers))

"""The simulated Stretch executing commands: grips, effects, stops and injected world events."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.kernel import messages as m
from services.robot_bridge.base_controller import HEADING_THRESHOLD_RAD, POSITION_THRESHOLD_M
from services.robot_bridge.events import parse_event
from services.robot_bridge.sim_backend import GRASP_TOLERANCE_M, SimStretch
from tests.robot_bridge.fixtures import (
    DT_S,
    FINGER_CLEARANCE_M,
    grip_ladle,
    kitchen,
    reach_pose,
    run_until_idle,
)

RAISED = np.array([0.0, 0.0, FINGER_CLEARANCE_M])
"""Reaches are raised as the planner raises grasps, or the fingertips would be in the table."""


def test_grip_succeeds_at_the_grasp_point_and_closes_to_the_objects_width():
    sim = SimStretch(kitchen())
    [outcome] = grip_ladle(sim, loc=2)
    assert outcome.status == "succeeded", outcome.reason
    state = sim.state()
    assert (state.held, state.held_loc) == ("ladle", 2)
    assert state.arm.gripper_m == pytest.approx(0.03)


@pytest.mark.parametrize("offset", [(2 * GRASP_TOLERANCE_M, 0.0, FINGER_CLEARANCE_M),
                                    (0.0, 0.0, 0.03 + 2 * GRASP_TOLERANCE_M)],
                         ids=["beside", "above the top"])
def test_grip_fails_with_the_distance_when_the_gripper_is_not_at_the_grasp_point(offset):
    sim = SimStretch(kitchen())
    point = sim.world.grasp_point("ladle", 1) + np.array(offset)
    base, arm = reach_pose(point, math.pi, 0.2)
    [outcome] = run_until_idle(sim, m.RobotCommand(command_id="g", kind="grip", object="ladle", grasp_loc=1,
                                                   trajectory=m.Trajectory(base=[base], arm=[arm])))
    assert outcome.status == "failed"
    assert "from grasp point loc1" in outcome.reason and "tolerance" in outcome.reason
    assert sim.state().held is None
    assert sim.state().arm.gripper_m == pytest.approx(0.10)  # it never closed


def test_grip_holds_anywhere_over_the_objects_height_at_the_grasp_point():
    """The motion planner raises a grasp 3 cm off the table so the fingertips clear it."""
    sim = SimStretch(kitchen())
    point = sim.world.grasp_point("ladle", 1) + np.array([0.0, 0.0, 0.03])  # the ladle's top
    base, arm = reach_pose(point, math.pi, 0.2)
    [outcome] = run_until_idle(sim, m.RobotCommand(command_id="g", kind="grip", object="ladle", grasp_loc=1,
                                                   trajectory=m.Trajectory(base=[base], arm=[arm])))
    assert outcome.status == "succeeded", outcome.reason


def test_alignment_faults_put_the_gripper_off_the_grasp_point_within_the_thresholds():
    """The paper's main failure: aligned "within the threshold" leaves the gripper off at full reach."""
    errors = []
    for seed in range(4):
        sim = SimStretch(kitchen(align_error_rad=0.05, position_error_m=0.02, seed=seed))
        point = sim.world.grasp_point("ladle", 1) + 2 * RAISED  # a reach, not a grip: the fingers stay above
        base, arm = reach_pose(point, math.pi, 0.5)
        [outcome] = run_until_idle(sim, m.RobotCommand(command_id="reach", kind="trajectory",
                                                       trajectory=m.Trajectory(base=[base], arm=[arm])))
        assert outcome.status == "succeeded"
        errors.append(float(np.linalg.norm(sim.gripper_frame().t - point)))
    reach_m = 0.35 + 0.5
    assert all(e > 1e-3 for e in errors)
    assert len(set(errors)) == len(errors)  # each seed its own error
    assert max(errors) <= POSITION_THRESHOLD_M + HEADING_THRESHOLD_RAD * (reach_m + 0.05)


def _scoop_and_pour(sim: SimStretch, scoop_z: float) -> list:
    """After gripping the ladle: put its tip at height scoop_z in the pot (do), then over the bowl (cease).

    The tip goes 5 cm short of the pot's centre so the gripper stays outside its wall (the held
    ladle may pass through the wall: its tip is inside), and the base drives to the bowl between
    the pot and the cup rather than through the pot.
    """
    outcomes = []
    for name, target, effect, via in (
        ("pot", scoop_z, {"kind": "do", "affordance": "liquid", "receiver": "ladle", "sender": "pot"}, []),
        ("bowl", 0.3, {"kind": "cease", "affordance": "liquid", "receiver": "bowl", "sender": "ladle"},
         [(2.45, 0.4, math.pi / 2), (2.45, 2.3, math.pi / 2)]),
    ):
        centre = sim.world.bodies[name].frame.t
        tip = np.array([centre[0] - 0.05, centre[1], target])
        # the ladle lies along world +x as gripped (theta = pi): its tip is 0.24 m (loc1 EE) +x of the gripper
        gripper = tip - np.array([0.24, 0.0, 0.0])
        base, arm = reach_pose(gripper, math.pi, 0.3)
        cmd = m.RobotCommand(command_id=f"to_{name}", kind="trajectory", effect=effect,
                             trajectory=m.Trajectory(pre_arm=[(1.0, 0.2), (1.0, 0.0)], base=[*via, base],
                                                     arm=[(1.0, 0.3), arm]))
        outcomes += run_until_idle(sim, cmd)
    return outcomes


def test_do_and_cease_effects_apply_only_with_the_tip_in_place():
    sim = SimStretch(kitchen())
    assert grip_ladle(sim)[0].status == "succeeded"
    ok = _scoop_and_pour(sim, scoop_z=0.13)  # the arm tube (lift + 0.165 m) clears the pot's 0.25 m rim
    assert [o.status for o in ok] == ["succeeded", "succeeded"], ok
    truth = {b.name: b for b in sim.truth()[1]}
    assert truth["bowl"].has == ["liquid"] and truth["ladle"].has == [] and truth["pot"].has == ["liquid"]

    sim = SimStretch(kitchen())
    grip_ladle(sim)
    missed = _scoop_and_pour(sim, scoop_z=0.5)  # above the pot's rim: nothing scooped
    assert missed[0].status == "failed" and "not inside pot" in missed[0].reason
    assert missed[1].status == "failed" and "ladle does not have liquid" in missed[1].reason
    truth = {b.name: b for b in sim.truth()[1]}
    assert truth["bowl"].has == []


def test_ungrip_opens_releases_and_the_object_falls():
    sim = SimStretch(kitchen())
    grip_ladle(sim)
    run_until_idle(sim, m.RobotCommand(command_id="up", kind="trajectory",
                                       trajectory=m.Trajectory(arm=[(1.0, 0.2)])))
    assert sim.world.bodies["ladle"].frame.t[2] > 0.9
    [outcome] = run_until_idle(sim, m.RobotCommand(command_id="drop", kind="ungrip", object="ladle",
                                                   trajectory=m.Trajectory(gripper_first=True,
                                                                           arm=[(1.0, 0.0)])))
    assert outcome.status == "succeeded"
    assert sim.state().held is None and sim.state().arm.gripper_m == pytest.approx(0.10)
    assert sim.world.bodies["ladle"].frame.t[2] == pytest.approx(0.6)  # back on the table
    assert sim.state().arm.extension_m == 0.0  # retracted after releasing


def test_stop_halts_the_running_command():
    sim = SimStretch(kitchen())
    sim.execute(m.RobotCommand(command_id="long", kind="trajectory",
                               trajectory=m.Trajectory(base=[(3.5, 3.5, 0.0)])))
    for _ in range(100):
        sim.step(DT_S)
    moved_to = sim.state().base
    sim.execute(m.RobotCommand(command_id="halt", kind="stop"))
    outcomes = sim.outcomes()
    assert [(o.command_id, o.status) for o in outcomes] == [("long", "stopped"), ("halt", "succeeded")]
    assert not sim.busy and not sim.state().moving
    for _ in range(10):
        sim.step(DT_S)
    assert sim.state().base == moved_to


def test_gripper_first_closes_before_the_arm_moves():
    sim = SimStretch(kitchen())
    # a reach (no grip yet) keeps the open fingertips 2 mm over the ladle, within the grip's tolerance
    point = sim.world.grasp_point("ladle", 1) + np.array([0.0, 0.0, 0.05])
    base, arm = reach_pose(point, math.pi, 0.2)
    run_until_idle(sim, m.RobotCommand(command_id="reach", kind="trajectory",
                                       trajectory=m.Trajectory(base=[base], arm=[arm])))
    [outcome] = run_until_idle(sim, m.RobotCommand(
        command_id="grip", kind="grip", object="ladle", grasp_loc=1,
        trajectory=m.Trajectory(gripper_first=True, arm=[(arm[0] + 0.1, arm[1])])))
    assert outcome.status == "succeeded", outcome.reason
    assert sim.world.bodies["ladle"].frame.t[2] == pytest.approx(0.7)  # lifted with the arm


@pytest.mark.parametrize("kind", ["move", "remove", "spill", "grip_fail"])
def test_each_event_kind_changes_the_world(kind):
    sim = SimStretch(kitchen())
    args = {"move": "move:ladle:1.2,3.2,0.6", "remove": "remove:ladle", "spill": "spill:pot",
            "grip_fail": "grip_fail:ladle"}[kind]
    text = sim.apply_event(parse_event(f"1.5:{args}"))
    assert text.startswith(f"event at 1.50 s: {kind}")
    truth = {b.name: b for b in sim.truth()[1]}
    if kind == "move":
        assert truth["ladle"].pose.position == pytest.approx((1.2, 3.2, 0.6))
        assert grip_ladle(sim)[0].status == "succeeded"  # the grasp point moved with it
    elif kind == "remove":
        assert truth["ladle"].present is False
        assert "ladle" not in sim.context(0).objects
    elif kind == "spill":
        assert truth["pot"].has == []
    else:
        first = grip_ladle(sim, command_id="first")
        assert first[0].status == "failed" and "grip_fail" in first[0].reason
        assert grip_ladle(sim, command_id="second")[0].status == "succeeded"  # fails once only


def test_moving_a_held_object_takes_it_out_of_the_gripper():
    sim = SimStretch(kitchen())
    grip_ladle(sim)
    text = sim.apply_event(parse_event("0:move:ladle:0.5,0.5,0"))
    assert "taken out of the gripper" in text
    assert sim.state().held is None


def test_simulation_repeats_exactly_with_the_same_seed():
    def final(seed: int):
        sim = SimStretch(kitchen(align_error_rad=0.02, position_error_m=0.01, rotation_drift_m_per_rad=0.01,
                                 seed=seed))
        run_until_idle(sim, m.RobotCommand(command_id="go", kind="trajectory",
                                           trajectory=m.Trajectory(base=[(2.5, 1.5, 1.0), (1.5, 1.0, -2.0)])))
        return sim.state().base

    assert final(3) == final(3)
    assert final(3) != final(4)

"""Lift, arm and gripper joints against their ranges and speed limits."""

from __future__ import annotations

import pytest

from services.kernel import stretch as sm
from services.robot_bridge.arm_controller import ArmJoints, follow_arm_waypoints, move_joint

DT = [0.02]


def run(gen, joints: ArmJoints, trace: list | None = None):
    for _ in range(100000):
        try:
            next(gen)
        except StopIteration as done:
            return done.value
        if trace is not None:
            trace.append((joints.lift.position_m, joints.arm.position_m,
                          joints.lift.speed_m_s, joints.arm.speed_m_s))
    raise AssertionError("arm did not finish")


def test_arm_reaches_waypoints_exactly_at_the_speed_limit():
    joints = ArmJoints.stretch(lift_m=0.2, extension_m=0.0)
    trace: list = []
    waypoints = [(1.0, 0.0), (1.0, 0.5), (0.4, 0.5), (0.4, 0.1)]
    assert run(follow_arm_waypoints(joints, waypoints, DT, {}), joints, trace) is None
    assert (joints.lift.position_m, joints.arm.position_m) == (0.4, 0.1)
    lift_speeds = [abs(t[2]) for t in trace]
    arm_speeds = [abs(t[3]) for t in trace]
    assert max(lift_speeds) == pytest.approx(sm.LIFT_MAX_SPEED_M_S)
    assert max(arm_speeds) == pytest.approx(sm.ARM_MAX_SPEED_M_S)
    for lift, arm, *_ in trace:
        assert sm.LIFT_MIN_M <= lift <= sm.LIFT_MAX_M and sm.ARM_MIN_M <= arm <= sm.ARM_MAX_M
    # the 0.8 m lift move takes the time the speed limit says (within a tick)
    ticks_rising = sum(1 for t in trace if t[2] > 0)
    assert ticks_rising * DT[0] == pytest.approx(0.8 / sm.LIFT_MAX_SPEED_M_S, abs=DT[0])


def test_speed_cap_slows_a_joint():
    joints = ArmJoints.stretch(extension_m=0.0)
    trace: list = []
    run(follow_arm_waypoints(joints, [(joints.lift.position_m, 0.3)], DT, {"arm_m_s": 0.1}), joints, trace)
    assert max(abs(t[3]) for t in trace) == pytest.approx(0.1)


@pytest.mark.parametrize("going_up", [True, False])
def test_the_joint_that_gains_clearance_moves_first(going_up):
    joints = ArmJoints.stretch(lift_m=0.5, extension_m=0.0)
    trace: list = []
    target = (0.9, 0.4) if going_up else (0.1, 0.4)
    run(follow_arm_waypoints(joints, [target], DT, {}), joints, trace)
    first_lift = next(i for i, t in enumerate(trace) if t[2] != 0)
    first_arm = next(i for i, t in enumerate(trace) if t[3] != 0)
    assert (first_lift < first_arm) == going_up


def test_a_target_outside_the_range_is_refused_and_nothing_moves():
    joints = ArmJoints.stretch(lift_m=0.5)
    reason = run(move_joint(joints.lift, 1.5, DT), joints)
    assert reason and "lift" in reason and "1.5" in reason
    assert joints.lift.position_m == 0.5

"""A measured pose inside the arm's safety margin can still be left (the way it came, upwards).

Found by tests/integration/test_reactive.py (CI, then every local run): in soup_ladle_or_cup with the
ladle removed, the cup was lowered into the pot at a base heading of 0.808 rad; the base controller stopped
at 0.822 rad (inside its 0.03 rad threshold), which put the gripper 0.5 m out about 7 mm closer to the
pot's wall: inside ARM_CLEARANCE_M (1 cm) of it, not touching it (checked both ways below). Checked with the
margin, every rise "hit pot" and the next step was refused: "cannot retract before driving: no lift
height lets the arm retract without hitting pot". data/cup_in_pot_retract.json is that request as logged.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from services.kernel import messages as m
from services.kernel import stretch as st
from services.motion import arm
from services.motion.motion_planner import plan_motion
from services.motion.snapshot import Snapshot
from services.motion.world_model import cached_world

REQUEST = Path(__file__).parent / "data" / "cup_in_pot_retract.json"


@pytest.fixture(scope="module")
def request_() -> m.MotionRequest:
    return m.decode(REQUEST.read_bytes(), m.MotionRequest)


def with_arm(request: m.MotionRequest, theta: float | None = None, lift_m: float | None = None) -> m.MotionRequest:
    world = request.world
    robot = world.robot if theta is None else msgspec.structs.replace(world.robot, theta=theta)
    arm_state = world.arm if lift_m is None else msgspec.structs.replace(world.arm, lift_m=lift_m)
    return msgspec.structs.replace(request, world=msgspec.structs.replace(world, robot=robot, arm=arm_state))


def test_the_logged_pose_is_inside_the_margin_but_not_touching(request_: m.MotionRequest) -> None:
    snap = Snapshot(request_, cached_world(request_.world))
    world, pose = snap.derived.collision, snap.arm
    assert world.first_hit(arm.robot_queries(snap.base, pose, pose), frozenset({"cup"})) == "pot"
    assert world.first_hit(arm.robot_queries(snap.base, pose, pose, clearance_m=0.0), frozenset({"cup"})) is None
    assert arm.margin_contacts(world, snap.base, pose, frozenset({"cup"})) == {"pot"}


def test_the_next_step_rises_out_of_the_pot_and_goes_on(request_: m.MotionRequest) -> None:
    reply = plan_motion(request_)
    assert reply.feasible, reply.reason
    rise, retract = reply.trajectory.pre_arm[:2]
    assert rise[1] == pytest.approx(request_.world.arm.extension_m) and rise[0] > request_.world.arm.lift_m, \
        "the first move is straight up"
    assert retract[1] == pytest.approx(st.RETRACTED_EXTENSION_M)
    # the retraction is checked with the margin: at that height the arm and the cup clear the pot's rim
    snap = Snapshot(request_, cached_world(request_.world))
    assert arm.segment_hit(snap.derived.collision, snap.base, rise, retract, snap.carried(), frozenset({"cup"})) is None


def test_an_arm_truly_in_the_wall_stays_stuck(request_: m.MotionRequest) -> None:
    """Turned a further 0.1 rad the gripper is inside the pot's wall, not near it: no way out is planned."""
    stuck = with_arm(request_, theta=request_.world.robot.theta + 0.1)
    snap = Snapshot(stuck, cached_world(stuck.world))
    pose = snap.arm
    assert snap.derived.collision.first_hit(arm.robot_queries(snap.base, pose, pose, clearance_m=0.0),
                                            frozenset({"cup"})) == "pot"
    reply = plan_motion(stuck)
    assert not reply.feasible and reply.stage == "retract" and "pot" in reply.reason

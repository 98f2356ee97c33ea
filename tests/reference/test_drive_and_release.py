"""The drive and release references, and what the drive reference found: a turn the long way round.

Corpus seed 157 (a kitchen nobody tuned for) has the robot holding a spoon-like tool beside a 1.15 m
cabinet, facing it, with a bench to go to behind it. Turning the short way towards the travel
direction sweeps the tool through the cabinet; the motion planner, which turned only the short
way, called the step infeasible from every base pose. The lattice search of tests/reference/drive.py
found a route that turns the other way round, and the independent box checker passed it: a false
"infeasible". The request is kept as it was (tests/reference/data/corpus157_turn_away.json).
"""

from __future__ import annotations

import math
from pathlib import Path

import msgspec
import pytest

from services.kernel import messages as m
from services.kernel import stretch as st
from services.motion.motion_planner import plan_motion
from tests.motion.checker import check_reply
from tests.motion.worlds import affordance, box, request, world
from tests.reference.drive import find_route
from tests.reference.exhaustive import find_configuration, judge_infeasible
from tests.reference.release import find_release

DATA = Path(__file__).parent / "data"


def turn_corpus157() -> m.MotionRequest:
    return m.decode((DATA / "corpus157_turn_away.json").read_bytes(), m.MotionRequest)


def turned_in_place(start: m.BaseState, base: list[tuple[float, float, float]]) -> float:
    """The signed angle the controller turns where the robot stands before it first drives (each
    waypoint where the base stands is turned to the short way)."""
    total, heading = 0.0, start.theta
    for x, y, theta in base[1:]:
        if math.hypot(x - start.x, y - start.y) > 1e-6:
            return total + math.remainder(math.atan2(y - start.y, x - start.x) - heading, 2 * math.pi)
        total += math.remainder(theta - heading, 2 * math.pi)
        heading = theta
    return total


def test_the_planner_turns_away_from_the_cabinet_the_long_way_and_the_checker_passes_it():
    req = turn_corpus157()
    reply = plan_motion(req)
    assert reply.feasible, reply.reason
    assert check_reply(reply) == []
    turn = turned_in_place(req.world.robot, reply.trajectory.base)
    assert abs(turn) > math.pi, f"it turns {math.degrees(turn):.0f} degrees: the short way hits the cabinet"


def boxed_in() -> m.MotionRequest:
    """The robot between two tall cabinets, 0.32 m from each, facing one: turning either way swings the
    arm into one of them, and the cup it is to reach is behind it."""
    objects = [box("north", 2.0, 1.47, (0.3, 0.3, 1.2)), box("south", 2.0, 0.53, (0.3, 0.3, 1.2)),
               box("table", 0.9, 1.0, (0.4, 0.6, 0.6)),
               box("cup", 1.05, 1.0, (0.06, 0.06, 0.1), z=0.6, affordances=[affordance()], mass=0.1)]
    return request("gofromto idle loc1 cup loc1", world(objects, robot=(2.0, 1.0, math.pi / 2)))


@pytest.mark.corpus
def test_a_robot_that_cannot_turn_either_way_is_confirmed_by_the_drive_reference():
    req = boxed_in()
    reply = plan_motion(req)
    assert not reply.feasible and reply.stage == "drive", reply.reason
    assert find_configuration(req) is not None, "the cup itself is reachable: only the drive fails"
    assert find_route(req) is None
    assert judge_infeasible(req, reply.stage) == "confirmed"


@pytest.mark.corpus
def test_the_drive_reference_finds_the_route_the_short_turn_missed():
    req = turn_corpus157()
    route = find_route(req)
    assert route is not None
    assert abs(turned_in_place(req.world.robot, route.base)) > math.pi


def release_corpus64() -> m.MotionRequest:
    """Corpus seed 64: the gripper lets go of an 8 cm container it set on a cabinet, the lift 3.6 cm from
    its top: no rise clears the container's rim by the planner's 1 cm margin before the lift ends."""
    return m.decode((DATA / "corpus64_release_under_lift_top.json").read_bytes(), m.MotionRequest)


def lowered(req: m.MotionRequest, name: str, dz: float) -> m.MotionRequest:
    objects = [msgspec.structs.replace(o, pose=msgspec.structs.replace(
        o.pose, position=(o.pose.position[0], o.pose.position[1], o.pose.position[2] + dz))) if o.name == name else o
        for o in req.world.objects]
    return msgspec.structs.replace(req, world=msgspec.structs.replace(req.world, objects=objects))


def test_the_release_reference_confirms_a_gripper_that_cannot_rise_off_and_finds_one_that_can():
    req = release_corpus64()
    reply = plan_motion(req)
    assert not reply.feasible and reply.stage == "arm_collision", reply.reason
    assert find_release(req) is None
    assert judge_infeasible(req, reply.stage) == "confirmed"
    # the same container 4 cm lower: a rise of a few cm clears its rim, and both the planner and the
    # reference say so (the reference would call the planner's "infeasible" false)
    easier = lowered(req, "target1", -0.04)
    assert plan_motion(easier).feasible
    rise = find_release(easier)
    assert rise is not None and rise < st.LIFT_MAX_M
    assert judge_infeasible(easier, "arm_collision") == "false_infeasible"

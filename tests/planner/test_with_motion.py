"""The feasibility loop with the real motion planner (services.motion.primitives.plan_motion)."""

from __future__ import annotations

import pytest

from services.motion.primitives import plan_motion
from services.planner.feasibility import motion_check, plan_feasible
from tests.planner.test_pddl import DEMO1_PLAN

CHECK = motion_check(plan_motion)


def test_demo1_paper_plan_is_feasible(scene) -> None:
    result = plan_feasible(scene("soup_demo1"), CHECK, mode="paper")
    assert result.status == "solved" and result.plan == DEMO1_PLAN
    assert len(result.motions) == 7 and all(m.feasible for m in result.motions)
    assert result.motions[0].trajectory.base, "the robot has to drive to the ladle"


def test_demo2_five_steps_feasible(scene) -> None:
    result = plan_feasible(scene("soup_demo2"), CHECK, mode="paper")
    assert result.status == "solved" and len(result.plan) == 5


def test_demo3_motion_rejects_ladle_and_loop_turns_to_cup(scene) -> None:
    result = plan_feasible(scene("soup_demo3"), CHECK, mode="paper")
    assert result.status == "solved"
    first = result.iterations[0]
    assert first.plan[0] == "gofromto idle loc1 ladle loc1" and not first.feasible and first.failed_step == 0
    assert first.constraint == ["man_disable", "idle", "ladle"]
    assert result.plan == [step.replace("ladle", "cup") for step in DEMO1_PLAN]


@pytest.mark.parametrize("name", ["powder_spoon", "water_plant"])
def test_own_scenes_feasible(scene, name) -> None:
    result = plan_feasible(scene(name), CHECK, mode="state_aware")
    assert result.status == "solved" and len(result.plan) == 7

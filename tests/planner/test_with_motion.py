"""The feasibility loop with the real motion planner (services.motion.motion_planner.plan_motion)."""

from __future__ import annotations

import pytest

from services.motion.motion_planner import plan_motion
from services.planner.feasibility import motion_check, plan_feasible
from tests.paper import DEMO1_PLAN, texts

CHECK = motion_check(plan_motion)


def test_demo1_paper_plan_is_feasible(scene) -> None:
    result = plan_feasible(scene("soup_demo1"), CHECK, mode="paper")
    assert result.status == "solved" and texts(result.plan) == DEMO1_PLAN
    assert len(result.motions) == 7 and all(m.feasible for m in result.motions)
    assert result.motions[0].trajectory.base, "the robot has to drive to the ladle"


def test_demo2_five_steps_feasible(scene) -> None:
    result = plan_feasible(scene("soup_demo2"), CHECK, mode="paper")
    assert result.status == "solved" and len(result.plan) == 5


def test_demo3_motion_rejects_ladle_and_loop_turns_to_cup(scene) -> None:
    result = plan_feasible(scene("soup_demo3"), CHECK, mode="paper")
    assert result.status == "solved"
    first = result.iterations[0]
    assert str(first.plan[0]) == "gofromto idle loc1 ladle loc1" and not first.feasible and first.failed_step == 0
    assert first.constraint == ["man_disable", "idle", "ladle"]
    assert texts(result.plan) == [step.replace("ladle", "cup") for step in DEMO1_PLAN]


@pytest.mark.parametrize("name", ["powder_spoon", "water_plant"])
def test_own_scenes_feasible(scene, name) -> None:
    result = plan_feasible(scene(name), CHECK, mode="state_aware")
    assert result.status == "solved" and len(result.plan) == 7


def test_two_tools_on_one_bench_plan_first_time_in_the_default_mode(scene) -> None:
    """The issue's layout (ladle and spoon 0.4 m apart on one bench, two transfers): no tool is let go
    on the other's grasp point, so the first plan holds."""
    result = plan_feasible(scene("two_tools_one_bench"), CHECK)
    assert result.status == "solved" and len(result.plan) == 14 and len(result.iterations) == 1
    assert "gofromto ladle loc1 spoon loc1" in texts(result.plan)

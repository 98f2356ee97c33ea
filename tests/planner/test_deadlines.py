"""Deadlines along a plan (issue 18): when each literal first holds, in steps and in seconds."""

from __future__ import annotations

import msgspec

from services.kernel.scene import Deadline
from services.kernel.step import Step
from services.planner.deadlines import deadline_results
from services.planner.symbolic_state import initial_state
from tests.paper import DEMO1_PLAN

DURATIONS = [19.8, 3.1, 22.3, 0.0, 12.8, 0.0, 2.9]


def with_deadlines(scene, *deadlines: dict):
    within = [msgspec.convert(d, Deadline) for d in deadlines]
    return msgspec.structs.replace(scene, task=msgspec.structs.replace(
        scene.task, constraints=msgspec.structs.replace(scene.task.constraints, within=within)))


def test_a_literal_is_met_at_the_first_step_and_time_it_holds(scene) -> None:
    s = with_deadlines(scene("soup_demo1"), {"literal": "has_liquid(ladle)", "steps": 4},
                       {"literal": "has_liquid(bowl)", "seconds": 50.0},
                       {"literal": "not is_robot_carrying", "steps": 1})
    plan = [Step.parse(t) for t in DEMO1_PLAN]
    ladle, bowl, empty = deadline_results(s, initial_state(s), plan, DURATIONS)
    assert (ladle.met_at_step, ladle.met_at_s, ladle.met) == (4, 45.2, True)
    assert (bowl.met_at_step, bowl.met_at_s, bowl.met) == (6, 58.0, False)  # 58 s is past 50 s
    assert (empty.met_at_step, empty.met_at_s, empty.met) == (0, 0.0, True)  # holds from the start
    assert "MISSED at step 6, 58.0 s" in bowl.describe()


def test_a_replan_continues_the_steps_and_seconds_done(scene) -> None:
    s = with_deadlines(scene("soup_demo1"), {"literal": "has_liquid(ladle)", "steps": 4, "seconds": 60.0})
    plan = [Step.parse(t) for t in DEMO1_PLAN]
    [late] = deadline_results(s, initial_state(s), plan, DURATIONS, steps_done=2, seconds_done=20.0)
    assert (late.met_at_step, late.met_at_s, late.met) == (6, 65.2, False)
    [never] = deadline_results(s, initial_state(s), plan[:3], DURATIONS)
    assert never.met_at_step is None and not never.met and "not reached" in never.describe()

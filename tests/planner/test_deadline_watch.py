"""The executive's account of deadlines (issue 18): execution time and steps, met, missed, what is left."""

from __future__ import annotations

from services.kernel.step import Step
from services.planner.deadline_watch import DeadlineWatch
from services.planner.symbolic_state import initial_state
from tests.paper import DEMO1_PLAN
from tests.planner.test_deadlines import with_deadlines

S = 1_000_000_000


def _watch(scene, *deadlines):
    s = with_deadlines(scene("soup_demo1"), *deadlines)
    return s, DeadlineWatch(s)


def test_execution_time_counts_commands_not_the_gaps_between_them(scene) -> None:
    s, watch = _watch(scene, {"literal": "has_liquid(ladle)", "seconds": 30.0, "steps": 4})
    watch.command_ran(5 * S, 20 * S)       # 15 s
    watch.command_ran(100 * S, 103 * S)    # 3 s, after a long pause that does not count
    assert (watch.steps_done, watch.executed_s) == (2, 18.0)
    [left] = watch.remaining(s).task.constraints.within
    assert (left.steps, left.seconds) == (2, 12.0)
    assert watch.missed() == "" and [d.state for d in watch.statuses()] == ["pending"]
    watch.command_ran(103 * S, 116 * S)    # 31 s in all
    assert "within 30 s missed: 31.0 s passed" in watch.missed()
    assert [d.state for d in watch.statuses()] == ["missed"]


def test_a_met_deadline_stays_met_and_leaves_the_replan(scene) -> None:
    s, watch = _watch(scene, {"literal": "has_liquid(ladle)", "steps": 4}, {"literal": "has_liquid(bowl)", "steps": 6})
    state = initial_state(s)
    for text in DEMO1_PLAN[:4]:
        state = state.apply(Step.parse(text))
        watch.command_ran(0, 2 * S)
        lines = watch.observe(state)
    assert lines == ["deadline has_liquid(ladle) met at step 4, 8.0 s"]
    [left] = watch.remaining(s).task.constraints.within
    assert (left.literal, left.steps) == ("has_liquid(bowl)", 2)
    later = state.apply(Step.parse(DEMO1_PLAN[4]))
    assert watch.observe(later) == []  # met once; losing the soup later does not unmeet it
    ladle, bowl = watch.statuses()
    assert (ladle.state, ladle.met_at_step, ladle.met_at_s) == ("met", 4, 8.0) and bowl.state == "pending"


def test_the_rest_of_a_plan_is_judged_from_what_was_executed(scene) -> None:
    s, watch = _watch(scene, {"literal": "has_liquid(bowl)", "seconds": 40.0})
    state = initial_state(s)
    plan = [Step.parse(t) for t in DEMO1_PLAN]
    durations = [6.0] * 7  # the bowl has soup after six steps: 36 s
    assert watch.late(s, state, plan, durations) == ""
    watch.command_ran(0, 10 * S)  # a failed grip took 10 s: the same plan now ends at 46 s
    assert "misses has_liquid(bowl) within 30 s: MISSED at step 6, 36.0 s" in watch.late(s, state, plan, durations)

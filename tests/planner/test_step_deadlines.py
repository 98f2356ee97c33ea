"""Step deadlines compiled into the PDDL (issue 18): optimal among the plans that meet them.

Each plan Fast Downward returns is judged by a second model, the symbolic state
(:func:`services.planner.deadlines.deadline_results` applies the plan step by step),
not by the encoding that produced it.
"""

from __future__ import annotations

import pddl
import pytest

from services.kernel.step import Step
from services.planner.deadlines import deadline_results
from services.planner.pddl import domain_pddl, problem_pddl
from services.planner.solver import solve_cold_cli
from services.planner.step_deadlines import decode_action
from services.planner.symbolic_planner import Planner
from services.planner.symbolic_state import initial_state
from tests.planner.test_deadlines import with_deadlines

CUP_FIRST = ["gofromto idle loc1 cup loc1", "grip cup loc1", "move cup loc1 pot loc1",
             "do_liquid cup loc1 pot loc1"]


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner()


def test_the_shipped_step_deadline_scene_takes_the_cup(scene, planner) -> None:
    with_deadline = scene("soup_cup_within_4_steps")
    solved = planner.plan_from_state(with_deadline)
    assert solved.status == "solved" and solved.cost == 7
    assert [str(s) for s in solved.plan[:4]] == CUP_FIRST
    [result] = deadline_results(with_deadline, initial_state(with_deadline), solved.plan, [])
    assert result.met and result.met_at_step == 4
    free = planner.plan_from_state(scene("soup_ladle_or_cup"))
    assert free.cost == 7 and "ladle" in str(free.plan[0])  # without it the ladle is chosen


@pytest.mark.parametrize("bound", range(1, 9))
def test_every_bound_gives_a_plan_that_meets_it_or_none_exists(scene, planner, bound) -> None:
    s = with_deadlines(scene("soup_ladle_or_cup"), {"literal": "has_liquid(cup)", "steps": bound})
    solved = planner.plan_from_state(s)
    if bound < 4:  # the cup needs gofromto, grip, move and do_liquid before it has soup
        assert solved.status == "infeasible"
        assert f"has_liquid(cup) within {bound} steps" in solved.reason
        return
    [result] = deadline_results(s, initial_state(s), solved.plan, [])
    assert solved.status == "solved" and result.met and result.met_at_step <= bound
    assert solved.cost == 7  # the cup's transfer is as short as the ladle's


def test_a_literal_that_holds_from_the_start_changes_nothing(scene, planner) -> None:
    base = scene("soup_demo1")
    s = with_deadlines(base, {"literal": "not is_robot_carrying", "steps": 1},
                       {"literal": "not gripped(ladle)", "steps": 2})
    free, bound = planner.plan_from_state(base), planner.plan_from_state(s)
    assert bound.status == "solved" and bound.plan == free.plan and bound.cost == free.cost


def test_two_deadlines_bind_together(scene, planner) -> None:
    s = with_deadlines(scene("soup_ladle_or_cup"), {"literal": "has_liquid(cup)", "steps": 4},
                       {"literal": "has_liquid(ladle)", "steps": 4})
    solved = planner.plan_from_state(s)
    assert solved.status == "infeasible"  # one gripper: both cannot hold soup after four steps
    assert "the step deadlines together" in solved.reason


@pytest.mark.parametrize("name", ["soup_cup_within_4_steps"])
def test_the_pddl_parses_and_the_cli_agrees(scene, tmp_path, planner, name) -> None:
    s = scene(name)
    (tmp_path / "d.pddl").write_text(domain_pddl(s))
    (tmp_path / "p.pddl").write_text(problem_pddl(s))
    domain = pddl.parse_domain(tmp_path / "d.pddl")
    problem = pddl.parse_problem(tmp_path / "p.pddl")
    assert "deadline_1" in {a.name for a in domain.actions}
    assert {"c0", "c5"} <= {o.name for o in problem.objects}
    cold = solve_cold_cli(tmp_path / "d.pddl", tmp_path / "p.pddl")
    warm = planner.plan_from_state(s)
    assert cold.status == warm.status == "solved" and cold.cost == warm.cost == 7
    assert [str(x) for x in cold.plan[:4]] == CUP_FIRST


def test_without_deadlines_the_pddl_has_no_counter(scene) -> None:
    s = scene("soup_ladle_or_cup")
    assert "stepnum" not in domain_pddl(s) and "stepnum" not in problem_pddl(s)


def test_plan_lines_decode_to_the_papers_steps() -> None:
    assert decode_action("(grip ladle loc1 c0 c1)") == Step.parse("grip ladle loc1")
    assert decode_action("(do_liquid cup loc1 pot loc1 c3 c4)") == Step.parse("do_liquid cup loc1 pot loc1")
    assert decode_action("(ungrip ladle)") == Step.parse("ungrip ladle")
    assert decode_action("(ungrip ladle loc2 c6 c7)") == Step.parse("ungrip ladle")
    assert decode_action("(ungrip ladle loc2)") == Step.parse("ungrip ladle")
    assert decode_action("(deadline_1 c4 cup)") is None

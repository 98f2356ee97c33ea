"""Generated PDDL: read by independent parsers, and planned to the paper's plans."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pddl
import pytest

from services.planner.pddl import domain_pddl, problem_facts, problem_pddl
from services.planner.solver import solve
from services.planner.symbolic_planner import plan_from_state
from services.planner.symbolic_state import SymbolicState, goal_holds, initial_state
from tests.paper import DEMO1_PLAN, texts
from tests.tiers import spread

ALL = [
    "soup_demo1",
    "soup_demo2",
    "soup_demo3",
    "powder_spoon",
    "water_plant",
    "soup_and_sugar",
    "state_aware_demo",
]


@pytest.mark.parametrize("name", spread(ALL, 4))
def test_pddl_parsed_by_independent_parser(scene, tmp_path, name) -> None:
    s = scene(name)
    (tmp_path / "d.pddl").write_text(domain_pddl(s))
    (tmp_path / "p.pddl").write_text(problem_pddl(s))
    domain = pddl.parse_domain(tmp_path / "d.pddl")
    problem = pddl.parse_problem(tmp_path / "p.pddl")
    actions = {a.name for a in domain.actions}
    affs = {a.name for o in s.objects for a in o.affordances}
    assert {"gofromto", "move", "grip", "ungrip"} <= actions
    assert {f"do_{a}" for a in affs} | {f"cease_{a}" for a in affs} <= actions
    names = {str(o.name) for o in problem.objects}
    tools = {o.name for o in s.objects if o.affordances}
    assert tools <= names and "loc1" in names
    assert not names & {o.name for o in s.objects if not o.affordances}, "obstacles stay out of PDDL"


def test_pddl_parsed_by_unified_planning(scene, tmp_path) -> None:
    from unified_planning.io import PDDLReader

    s = scene("soup_demo1")
    (tmp_path / "d.pddl").write_text(domain_pddl(s))
    (tmp_path / "p.pddl").write_text(problem_pddl(s))
    problem = PDDLReader().parse_problem(str(tmp_path / "d.pddl"), str(tmp_path / "p.pddl"))
    assert {a.name for a in problem.actions} >= {"gofromto", "do_liquid", "cease_liquid"}


def test_demo1_exact_paper_plan(scene) -> None:
    result = plan_from_state(scene("soup_demo1"))
    assert result.status == "solved"
    assert texts(result.plan) == DEMO1_PLAN
    assert result.cost == 7


def test_demo2_ladle_already_full(scene) -> None:
    result = plan_from_state(scene("soup_demo2"))
    assert texts(result.plan) == [
        "gofromto idle loc1 ladle loc1",
        "grip ladle loc1",
        "move ladle loc1 bowl loc1",
        "cease_liquid ladle loc1 bowl loc1",
        "ungrip ladle",
    ]


def test_demo3_ladle_first_then_cup_under_constraint(scene) -> None:
    s = scene("soup_demo3")
    first = plan_from_state(s)
    assert str(first.plan[0]) == "gofromto idle loc1 ladle loc1", "symbolically the ladle is as good as the cup"
    result = plan_from_state(s, disabled=[("idle", "ladle")])
    assert result.status == "solved" and result.cost == 7
    assert texts(result.plan) == [step.replace("ladle", "cup") for step in DEMO1_PLAN]


@pytest.mark.parametrize(
    ("name", "tool", "source", "target"),
    [("powder_spoon", "spoon", "jar", "mug"), ("water_plant", "cup", "tap", "plant")],
)
def test_own_scenes_use_their_affordance(scene, name, tool, source, target) -> None:
    s = scene(name)
    result = plan_from_state(s)
    aff = {a.name for a in s.object(tool).affordances}.pop()
    assert result.status == "solved" and result.cost == 7
    assert f"do_{aff} {tool} loc1 {source} loc1" in texts(result.plan)
    assert f"cease_{aff} {tool} loc1 {target} loc1" in texts(result.plan)
    assert _replay(s, result.plan)


def test_two_transfers_in_one_goal(scene) -> None:
    s = scene("soup_and_sugar")
    result = plan_from_state(s)
    assert result.status == "solved"
    assert result.cost == 14 == len(result.plan)
    assert any(str(step).startswith("cease_liquid ladle") for step in result.plan)
    assert any(str(step).startswith("cease_powder spoon") for step in result.plan)
    assert _replay(s, result.plan)


def _replay(s, plan) -> bool:
    state = initial_state(s)
    for step in plan:
        state = state.apply(step)
    return goal_holds(s, state)


def test_man_disable_steers_plan(scene) -> None:
    s = scene("soup_demo3")
    # the ladle may not go into the pot: the cup does the job
    result = plan_from_state(s, disabled=[("ladle", "pot")])
    assert result.status == "solved"
    assert "do_liquid cup loc1 pot loc1" in texts(result.plan)
    assert not any("ladle" in step.objects for step in result.plan)


def test_goal_already_true_gives_empty_plan(scene) -> None:
    s = scene("soup_demo1")
    state = initial_state(s)
    state.has["bowl"] = {"liquid"}
    assert goal_holds(s, state)
    result = plan_from_state(s, state)
    assert result.status == "solved" and result.plan == [] and result.cost == 0


def test_plan_from_intermediate_state(scene) -> None:
    s = scene("soup_demo1")
    state = SymbolicState(at=("pot", "loc1"), held="ladle", held_loc="loc2", has={"pot": {"liquid"}})
    result = plan_from_state(s, state)
    # the robot is already at the pot with the ladle: take liquid right there
    assert str(result.plan[0]) == "do_liquid ladle loc2 pot loc1"
    assert result.cost == len(result.plan) == 4
    assert _replay_from(s, state, result.plan)


def _replay_from(s, state, plan) -> bool:
    for step in plan:
        state = state.apply(step)
    return goal_holds(s, state)


def test_facts_sorted_and_from_state(scene) -> None:
    s = scene("soup_demo1")
    facts = problem_facts(s)
    assert facts == sorted(facts)
    assert "(at idle loc1)" in facts and "(has_liquid pot)" in facts and "(can_carry ladle)" in facts
    assert "(can_carry pot)" not in facts and "(can_carry bowl)" not in facts
    assert not any("table" in f or "cabinet" in f for f in facts), "obstacles are not in the PDDL"


@pytest.mark.parametrize(
    ("goal", "reason"),
    [
        (["has_powder(bowl)"], "no object has affordance 'powder'"),
        (["has_liquid(cabinet)"], "object 'cabinet' has no affordances"),
        (["at(bowl, loc3)"], "'bowl' has no loc3"),
    ],
)
def test_goal_that_cannot_be_stated(edited, goal, reason) -> None:
    s = edited("soup_demo1", lambda d: d["task"].update(goal=goal))
    result = plan_from_state(s)
    assert result.status == "infeasible"
    assert reason in result.reason


def test_infeasible_under_constraints_names_them(scene) -> None:
    result = plan_from_state(scene("soup_demo1"), disabled=[("ladle", "pot")])
    assert result.status == "infeasible"
    assert "man_disable(ladle,pot)" in result.reason


def test_infeasible_when_nothing_can_carry(edited) -> None:
    s = edited("soup_demo1", lambda d: d["task"].update(constraints={"can_carry": {"ladle": False}}))
    result = plan_from_state(s)
    assert result.status == "infeasible" and result.reason.startswith("goal unreachable")


def test_infeasible_when_receiver_not_able(edited) -> None:
    def edit(d):
        bowl = next(o for o in d["objects"] if o["name"] == "bowl")
        bowl["affordances"][0]["able"] = False

    result = plan_from_state(edited("soup_demo1", edit))
    assert result.status == "infeasible" and "bowl is not able to receive liquid" in result.reason


def test_same_input_same_text_and_plan(scene) -> None:
    a, b = scene("soup_and_sugar"), scene("soup_and_sugar")
    assert domain_pddl(a) == domain_pddl(b) and problem_pddl(a) == problem_pddl(b)
    assert solve(domain_pddl(a), problem_pddl(a)).plan == solve(domain_pddl(b), problem_pddl(b)).plan


@pytest.mark.integration
def test_plan_independent_of_hash_seed() -> None:
    """The translator runs in-process: its output must not depend on Python's hash seed."""
    code = textwrap.dedent(
        """
        from services.kernel.scene_loader import load_scene
        from services.planner.symbolic_planner import plan_from_state
        print("|".join(map(str, plan_from_state(load_scene("scenes/soup_and_sugar.json")).plan)))
        """
    )
    plans = set()
    for seed in ("1", "2", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        out = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            env=env,
            cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
            check=True,
        )
        plans.add(out.stdout.strip())
    assert len(plans) == 1


def test_object_order_in_file_does_not_change_plan(edited) -> None:
    a = edited("soup_and_sugar", lambda d: None)
    b = edited("soup_and_sugar", lambda d: d["objects"].reverse())
    assert problem_pddl(a) == problem_pddl(b)
    assert plan_from_state(a).plan == plan_from_state(b).plan


def test_pruning_drops_irrelevant_objects_and_keeps_plan(edited) -> None:
    s = edited(
        "soup_and_sugar", lambda d: d["task"].update(goal=["has_liquid(bowl)", "not is_robot_carrying"])
    )
    full, pruned = problem_pddl(s), problem_pddl(s, prune=True)
    assert "spoon" in full and "spoon" not in pruned and "sugar_jar" not in pruned and "mug" not in pruned
    assert solve(domain_pddl(s), full).plan == solve(domain_pddl(s), pruned).plan
    # the object the robot holds is never pruned, even with an unrelated affordance
    state = initial_state(s)
    state.held, state.held_loc = "spoon", "loc1"
    assert "spoon" in problem_pddl(s, state, prune=True)

"""The symbolic model makes physically sensible steps, and the action mode bans what failed and nothing else."""

from __future__ import annotations

import pytest

from services.kernel.messages import MotionReply, MotionWorld
from services.kernel.step import Step
from services.planner.bans import action_ban
from services.planner.feasibility import plan_feasible
from services.planner.pddl import domain_pddl, problem_pddl
from services.planner.resting import approachable, receives
from services.planner.sim_state import SimState
from services.planner.solver import default_solver
from services.planner.state_search import parse_sas
from services.planner.symbolic_planner import plan_from_state
from services.planner.symbolic_state import SymbolicState, initial_state
from tests.paper import DEMO1_PLAN, texts

SHIPPED = ["soup_demo1", "soup_demo2", "soup_demo3", "powder_spoon", "water_plant", "soup_and_sugar",
           "state_aware_demo", "soup_ladle_or_cup"]


def _ground_steps(scene) -> set[str]:
    """Every ground action Fast Downward's translator keeps for the scene (what any plan may use)."""
    sas, _ = default_solver().translate(domain_pddl(scene), problem_pddl(scene))
    return {op.name for op in parse_sas(sas).operators}


def test_a_tool_is_not_let_go_at_another_tools_grasp_point(scene) -> None:
    """The issue's plan: the ladle carried to the spoon's grasp point and released there, to grip the spoon."""
    s = scene("soup_and_sugar")
    state = SymbolicState(at=("spoon", "loc1"), held="ladle", held_loc="loc1", tip_at="spoon",
                          has={"pot": {"liquid"}, "sugar_jar": {"powder"}, "bowl": {"liquid"}})
    result = plan_from_state(s, state)
    assert result.status == "solved"
    assert str(result.plan[0]) != "ungrip ladle", "the spoon's grasp point is no place to rest the ladle"
    assert str(result.plan[1]) == "ungrip ladle" and result.plan[0].kind == "move"
    assert (result.plan[0].target, "ladle") in receives(s), "let go of only inside a container that takes it"


@pytest.mark.parametrize("name", SHIPPED)
def test_every_ungrip_follows_a_move_into_a_receiving_container(scene, name) -> None:
    s = scene(name)
    result = plan_from_state(s)
    assert result.status == "solved"
    state, takes = initial_state(s), receives(s)
    for step in result.plan:
        if step.kind == "ungrip":
            assert (state.tip_at, step.subject) in takes, (texts(result.plan), state)
        state = state.apply(step)


def test_the_empty_gripper_goes_only_to_what_it_can_grasp_or_above_a_container(scene) -> None:
    s = scene("water_plant")  # the tap is a box the robot cannot carry: reached with the cup's tip only
    steps = _ground_steps(s)
    assert "tap" not in approachable(s) and {"cup", "plant"} <= approachable(s)
    assert not [t for t in steps if t.startswith("gofromto") and t.split()[3] == "tap"]
    assert any(t.startswith("move cup loc1 tap loc1") for t in steps)
    assert not [t for t in steps if t.startswith("gofromto") and t.split()[3] not in approachable(s)]


def test_the_paper_demos_keep_their_plans(scene) -> None:
    assert texts(plan_from_state(scene("soup_demo1")).plan) == DEMO1_PLAN
    assert len(plan_from_state(scene("soup_demo2")).plan) == 5
    assert str(plan_from_state(scene("soup_demo3")).plan[0]) == "gofromto idle loc1 ladle loc1"


def _fails(*failing: str, stage: str = "arm_collision"):
    def check(step: Step, world: MotionWorld, seed: int) -> MotionReply:
        bad = str(step) in failing
        return MotionReply(request_id=str(step), step=step, feasible=not bad, stage=stage if bad else "",
                           reason="fake failure" if bad else "")

    return check


def test_a_failed_move_bans_that_move_not_the_pair(scene) -> None:
    """move ladle loc1 pot loc1 fails: the paper's man_disable(ladle, pot) leaves demo 1 without a plan,
    the action mode's banned_move keeps the ladle's other grasp (loc2) for the pot."""
    s = scene("soup_demo1")
    check = _fails("move ladle loc1 pot loc1")
    paper = plan_feasible(s, check, mode="paper")
    action = plan_feasible(s, check, mode="action")
    assert paper.status == "infeasible" and "man_disable(ladle,pot)" in paper.reason
    assert action.status == "solved", action.reason
    assert action.constraints == [["banned_move", "ladle", "loc1", "pot", "loc1"]]
    assert "move ladle loc2 pot loc1" in texts(action.plan)
    assert "move ladle loc1 pot loc1" not in texts(action.plan)


def test_a_failed_move_does_not_forbid_the_gofromto_between_the_same_objects(scene) -> None:
    s = scene("soup_and_sugar")
    sim = SimState.initial(s)
    reply = MotionReply(request_id="x", step=Step.parse("move ladle loc1 spoon loc1"), feasible=False,
                        stage="arm_collision")
    ban = action_ban(reply.step, reply, sim)
    assert ban == ("banned_move", "ladle", "loc1", "spoon", "loc1")
    state = SymbolicState(at=("ladle", "loc1"), has={"pot": {"liquid"}, "sugar_jar": {"powder"}, "bowl": {"liquid"}})
    result = plan_from_state(s, state, banned=[ban])
    assert texts(result.plan)[0] == "gofromto ladle loc1 spoon loc1"


@pytest.mark.parametrize(
    ("stage", "ban"),
    [
        ("joint_limit", ("banned_reach", "ladle", "loc1")),
        ("base_pose", ("banned_reach", "ladle", "loc1")),
        ("arm_collision", ("banned_reach", "ladle", "loc1")),
        ("retract", ("banned_gofromto", "idle", "loc1", "ladle", "loc1")),
        ("base_path", ("banned_gofromto", "idle", "loc1", "ladle", "loc1")),
    ],
)
def test_a_gofromto_ban_covers_every_source_only_when_the_target_failed(scene, stage, ban) -> None:
    step = Step.parse("gofromto idle loc1 ladle loc1")
    reply = MotionReply(request_id="x", step=step, feasible=False, stage=stage)
    assert action_ban(step, reply, SimState.initial(scene("soup_demo3"))) == ban


def test_a_failed_release_bans_letting_go_there_only(scene) -> None:
    s = scene("soup_demo1")
    sim = SimState.initial(s)
    for text in ("gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 pot loc1",
                 "do_liquid ladle loc1 pot loc1", "move ladle loc1 bowl loc1", "cease_liquid ladle loc1 bowl loc1"):
        sim.apply(Step.parse(text))
    step = Step.parse("ungrip ladle")
    ban = action_ban(step, MotionReply(request_id="x", step=step, feasible=False, stage="arm_collision"), sim)
    assert ban == ("banned_ungrip", "ladle", "bowl")
    result = plan_from_state(s, sim.symbolic, banned=[ban])
    assert result.status == "solved"
    assert texts(result.plan) == ["move ladle loc1 pot loc1", "ungrip ladle"], "left in the pot instead"

"""From a world state's facts to the symbolic state, and the PlanMsg of a result."""

from __future__ import annotations

from services.kernel.messages import PlanMsg, decode, encode
from services.planner.feasibility import plan_feasible
from services.planner.plan_message import plan_message
from services.planner.symbolic_planner import plan_from_state
from services.planner.symbolic_state import goal_holds, state_from_world
from tests.paper import texts


def test_empty_handed_robot_away_from_objects_is_idle(scene) -> None:
    s = scene("soup_demo1")
    state = state_from_world(s, ["has_liquid(pot)"], None, None)
    assert state.at == ("idle", "loc1") and state.held is None
    assert plan_from_state(s, state).cost == 7


def test_holding_full_ladle_at_the_bowl_needs_two_steps(scene) -> None:
    s = scene("soup_demo1")
    facts = [
        "has_liquid(pot)",
        "has_liquid(ladle)",
        "robot_at(bowl,loc1)",
        "gripped(ladle)",
        "is_robot_carrying",
        "inside(ladle,bowl)",
    ]
    state = state_from_world(s, facts, "ladle", 2)
    assert state.at == ("bowl", "loc1") and state.held_loc == "loc2"
    assert texts(plan_from_state(s, state).plan) == ["cease_liquid ladle loc2 bowl loc1", "ungrip ladle"]


def test_spilled_pot_makes_goal_unreachable(scene) -> None:
    s = scene("soup_demo1")
    result = plan_from_state(s, state_from_world(s, [], None, None))
    assert result.status == "infeasible" and "no object has liquid yet" in result.reason


def test_goal_holds_from_world(scene) -> None:
    s = scene("soup_demo1")
    assert goal_holds(s, state_from_world(s, ["has_liquid(bowl)", "robot_at(ladle,loc1)"], None, None))
    assert not goal_holds(s, state_from_world(s, ["has_liquid(bowl)"], "ladle", 1))


def test_plan_message_round_trips(scene) -> None:
    s = scene("soup_demo1")
    state = state_from_world(s, ["has_liquid(pot)"], None, None)
    result = plan_feasible(s, None, state=state)
    msg = plan_message(
        result, episode_id="e1", plan_id=3, state=state, cause="world_changed", world_revision=9
    )
    back = decode(encode(msg), PlanMsg)
    assert back.steps == result.plan and back.plan_id == 3 and back.cause == "world_changed"
    assert "has_liquid(pot)" in back.initial_facts and "(:action gofromto" in back.domain_pddl

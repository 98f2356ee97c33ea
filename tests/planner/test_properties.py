"""Property tests on random small scenes: Fast Downward's plans are valid, optimal and deterministic.

The oracle below re-states the action preconditions of the domain (as documented in
services/planner/pddl.py) independently of the PDDL text, and a second, independent
search (uniform cost over the translated task) must find the same optimal cost.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.kernel.scene_loader import derive_can_carry, scene_from_dict
from services.planner.pddl import domain_pddl, problem_pddl
from services.planner.solver import default_solver
from services.planner.state_search import parse_sas, uniform_cost
from services.planner.symbolic_planner import Planner, goal_precheck
from services.planner.symbolic_state import SymbolicState, goal_holds, initial_state, static_facts
from tests.tiers import examples

KINDS = ("liquid", "powder")
MOSTLY_TRUE = st.sampled_from([True, True, True, False])


@st.composite
def scenes(draw):
    n = draw(st.integers(2, 5))
    objects = []
    for i in range(n):
        affs = [
            {"name": draw(st.sampled_from(KINDS)), "able": draw(MOSTLY_TRUE), "has": draw(st.booleans())}
            for _ in range(draw(st.integers(1, 2)))
        ]
        objects.append(
            {
                "name": f"o{i}",
                "pose": {"position": [0.5 + i * 0.5, 1.0, 0.6]},
                "properties": {"length": 0.2, "width": 0.05, "height": 0.1, "mass": 0.1},
                "affordances": affs,
                "can_carry": draw(MOSTLY_TRUE),
            }
        )
    goal_obj = draw(st.integers(0, n - 1))
    for aff in objects[goal_obj]["affordances"]:
        aff["has"] = False  # so that the goal is not already true
    kind = objects[goal_obj]["affordances"][0]["name"] if draw(MOSTLY_TRUE) else draw(st.sampled_from(KINDS))
    goal = [f"has_{kind}(o{goal_obj})"]
    if draw(st.booleans()):
        goal.append("not is_robot_carrying")
    disable = draw(
        st.lists(
            st.tuples(
                st.sampled_from(["idle", *[f"o{i}" for i in range(n)]]),
                st.sampled_from([f"o{i}" for i in range(n)]),
            ),
            max_size=2,
        )
    )
    return scene_from_dict(
        {
            "name": "random",
            "robot": {"pose": {"x": 0.2, "y": 0.2}},
            "environment": {"boundary": [[0, 0], [4, 0], [4, 4], [0, 4]]},
            "objects": objects,
            "task": {"goal": goal, "constraints": {"disable": [list(p) for p in disable]}},
        }
    )


def locs_for(scene, obj: str, kind: str | None = None) -> set[str]:
    if obj == "idle":
        return {"loc1"} if kind is None else set()
    affs = scene.object(obj).affordances
    return {f"loc{k}" for k, a in enumerate(affs, 1) if kind is None or a.name == kind}


def oracle_valid(scene, state: SymbolicState, plan: list) -> bool:
    """Whether every step's preconditions hold where it is applied (the domain's documented rules)."""
    carry = derive_can_carry(scene)
    static = static_facts(scene)
    for step in plan:
        name, *a = str(step).split()  # the oracle reads the text on its own
        off = state.disabled
        if name == "gofromto":
            ok = (
                state.held is None
                and state.at == (a[0], a[1])
                and a[3] in locs_for(scene, a[2])
                and (a[0], a[2]) not in off
                and ("idle", a[2]) not in off
            )
        elif name == "grip":
            ok = (
                state.held is None
                and state.at == (a[0], a[1])
                and carry.get(a[0], False)
                and ("idle", a[0]) not in off
            )
        elif name == "move":
            ok = (
                state.held == a[0]
                and state.held_loc == a[1]
                and state.at == (a[0], a[1])
                and a[3] in locs_for(scene, a[2])
                and (a[0], a[2]) not in off
            )
        elif name == "ungrip":
            ok = state.held == a[0]
        else:
            kind = name.split("_", 1)[1]
            holder, other = (a[0], a[1]), (a[2], a[3])
            receiver = holder[0] if name.startswith("do_") else other[0]
            sender = other[0] if name.startswith("do_") else holder[0]
            ok = (
                state.held == holder[0]
                and state.held_loc == holder[1]
                and state.at == other
                and holder[1] in locs_for(scene, holder[0], kind)
                and other[1] in locs_for(scene, other[0], kind)
                and f"able_{kind}({receiver})" in static
                and kind in state.has.get(sender, set())
                and (holder[0], other[0]) not in off
            )
        if not ok:
            return False
        state = state.apply(step)
    return goal_holds(scene, state)


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_fd_plans_valid_optimal_and_deterministic(scene) -> None:
    planner = Planner(prune=False)
    result = planner.plan_from_state(scene)
    again = planner.plan_from_state(scene)
    assert (again.status, again.plan) == (result.status, result.plan)
    state = initial_state(scene)
    if goal_precheck(scene):  # the goal names an affordance no object has: nothing to translate
        assert result.status == "infeasible" and "no object has affordance" in result.reason
        return
    sas, _ = default_solver().translate(domain_pddl(scene), problem_pddl(scene, state))
    other = uniform_cost(parse_sas(sas))
    if result.status == "solved":
        assert oracle_valid(scene, state, result.plan)
        assert not oracle_valid(scene, state, result.plan[1:]), "the oracle must reject a broken plan"
        assert result.cost == len(result.plan) == other.cost
    else:
        assert other.path is None and result.reason


@settings(max_examples=examples(30), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_pruning_keeps_optimal_cost(scene) -> None:
    full = Planner(prune=False).plan_from_state(scene)
    pruned = Planner(prune=True).plan_from_state(scene)
    assert pruned.status == full.status and pruned.cost == full.cost
    if pruned.status == "solved":
        assert oracle_valid(scene, initial_state(scene), pruned.plan)

"""Planning with a tool that makes things reachable (issue 19): the push step, in PDDL, the loop and motion.

push_ladle_across_island: the only ladle lies in the middle of a 1.6 x 1.6 m island, 0.8 m from every edge,
beyond the arm from any base pose; a stick with a ``push`` affordance lies on a table. push_ladle_wedged:
the same, with four heavy blocks around the ladle, 1 cm away: no push can move it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import shapely

from services.kernel.messages import MotionReply, MotionWorld
from services.kernel.push import PUSH_STANDOFF_M
from services.kernel.scene import Scene
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.motion.motion_planner import plan_motion
from services.planner.feasibility import FeasibilityResult, motion_check, plan_feasible
from services.planner.pddl import domain_pddl
from services.planner.sim_state import SimState
from tests.planner.conftest import SCENES

CHECK = motion_check(plan_motion)


@pytest.fixture(scope="module")
def island() -> tuple[Scene, FeasibilityResult]:
    scene = load_scene(SCENES / "push_ladle_across_island.json")
    return scene, plan_feasible(scene, CHECK)


def test_an_out_of_reach_ladle_is_pushed_within_reach_then_carried(island) -> None:
    _, result = island
    assert result.status == "solved", result.reason
    steps = [str(s) for s in result.plan]
    assert "push stick loc1 ladle" in steps
    push = steps.index("push stick loc1 ladle")
    assert steps[:push] == ["gofromto idle loc1 stick loc1", "grip stick loc1"]
    assert steps[push + 1] == "ungrip stick", "the stick is laid down before the ladle is taken"
    assert steps.index("grip ladle loc1") > push and steps[-1] == "ungrip ladle"
    first = result.iterations[0]
    assert str(first.plan[first.failed_step]) == "gofromto idle loc1 ladle loc1"
    assert first.reason.startswith("base_pose") and first.constraint == ["unreachable", "ladle"]


def test_the_push_keeps_the_ladle_on_the_island_and_brings_it_nearer_an_edge(island) -> None:
    scene, result = island
    index = [str(s) for s in result.plan].index("push stick loc1 ladle")
    reply = result.motions[index]
    assert [o.name for o in reply.moved] == ["ladle"]
    start = np.array(scene.object("ladle").pose.position)
    end = np.array(reply.moved[0].pose.position)
    assert end[2] == pytest.approx(start[2]), "it slides on the island's top"
    assert 0.04 < float(np.linalg.norm(end[:2] - start[:2])) < 0.45
    half = 0.8  # the island is 1.6 x 1.6 m around (2.5, 2.5)
    edge_gap = lambda p: half - max(abs(p[0] - 2.5), abs(p[1] - 2.5))  # noqa: E731
    assert edge_gap(end) < edge_gap(start)
    island_top = shapely.box(1.7, 1.7, 3.3, 3.3)
    for corner in ((0.015, 0.125), (-0.015, 0.125), (0.015, -0.125), (-0.015, -0.125)):  # yawed 90 degrees
        assert island_top.contains(shapely.Point(end[0] + corner[0], end[1] + corner[1]))
    # the tip went from the standoff to the ladle's side and on by the push: the arm extends or retracts only
    arm = reply.trajectory.arm
    assert arm[-3][0] == arm[-2][0] == arm[-1][0], "the push is at one lift height"
    assert abs(arm[-2][1] - arm[-3][1]) == pytest.approx(float(np.linalg.norm(end[:2] - start[:2])) + PUSH_STANDOFF_M,
                                                         abs=1e-3)
    assert arm[-1] == arm[-3], "the tip goes back to where it started, clear of where the ladle went"


def test_the_ladle_is_gripped_where_the_push_left_it(island) -> None:
    scene, result = island
    sim = SimState.initial(scene)
    for step, reply in zip(result.plan, result.motions, strict=True):
        if str(step) == "grip ladle loc1":
            break
        sim.apply(step, reply)
    index = [str(s) for s in result.plan].index("push stick loc1 ladle")
    assert sim.poses["ladle"].position == result.motions[index].moved[0].pose.position


def test_a_wedged_ladle_ends_infeasible_with_the_reason(scene: Callable[[str], Scene]) -> None:
    result = plan_feasible(scene("push_ladle_wedged"), CHECK)
    assert result.status == "infeasible"
    assert "unreachable(ladle)" in result.reason and "banned_push(stick,loc1,ladle)" in result.reason
    push = next(it for it in result.iterations if it.failed_step is not None
                and str(it.plan[it.failed_step]) == "push stick loc1 ladle")
    assert "no push makes ladle reachable" in push.reason and "block_" in push.reason


def test_the_domain_has_a_push_action_and_no_push_transfer(scene: Callable[[str], Scene]) -> None:
    domain = domain_pddl(scene("push_ladle_across_island"))
    assert "(:action push" in domain and "(unreachable ?o - obj)" in domain
    assert "do_push" not in domain and "cease_push" not in domain
    plain = domain_pddl(scene("soup_demo1"))
    assert "push" not in plain and "unreachable" not in plain and "lays_down" not in plain


def test_a_push_tool_is_laid_down_where_the_push_leaves_it_not_in_mid_air(island) -> None:
    """After the push the stick is 2 cm over the island: it may be let go of (the plan does). Right
    after its grip the arm has retracted it over the floor, where it would fall 0.6 m: refused."""
    scene, result = island
    steps = [str(s) for s in result.plan]
    after_push = steps.index("push stick loc1 ladle") + 1
    assert steps[after_push] == "ungrip stick" and result.motions[after_push].feasible
    sim = SimState.initial(scene)
    for step, reply in zip(result.plan[:2], result.motions[:2], strict=True):
        sim.apply(step, reply)
    assert str(result.plan[1]) == "grip stick loc1"
    refused = CHECK(Step.parse("ungrip stick"), sim.to_motion_world(scene), 0)
    assert not refused.feasible and refused.stage == "ungrip" and "drops it 0.6" in refused.reason, refused.reason


def test_a_reach_banned_where_the_object_lay_is_tried_again_once_it_is_pushed(scene: Callable[[str], Scene]) -> None:
    """Bans on reaching an object are about where it lies. Here loc1 of the ladle is blocked where the ladle
    starts (arm_collision, as when a tool laid down beside it is in the way) and loc2 is out of reach from
    everywhere (base_pose): the push must lift the first ban but not the second, which was found after a push."""
    island = scene("push_ladle_across_island")
    start = island.object("ladle").pose.position

    def where(world: MotionWorld) -> tuple[float, float, float]:
        return next((o.pose.position for o in world.objects if o.name == "ladle"), start)

    def check(step: Step, world: MotionWorld, seed: int) -> MotionReply:
        to_ladle = step.kind == "gofromto" and step.args[2] == "ladle"
        if to_ladle and step.args[3] == "loc1" and where(world) == tuple(start):
            return MotionReply(request_id=str(step), step=step, feasible=False, stage="arm_collision",
                               reason="lowering hits the tool beside it")
        if to_ladle and step.args[3] == "loc2":
            return MotionReply(request_id=str(step), step=step, feasible=False, stage="base_pose",
                               reason="no free base pose within the arm's reach")
        return CHECK(step, world, seed)

    result = plan_feasible(island, check)
    assert result.status == "solved", result.reason
    steps = [str(s) for s in result.plan]
    assert steps.index("push stick loc1 ladle") < steps.index("gofromto stick loc1 ladle loc1"), steps
    assert ["banned_reach", "ladle", "loc1"] in result.constraints
    assert ["unreachable", "ladle"] in result.constraints
    after_push = [c for c in result.constraints if c[0] == "banned_reach_pushed"]
    assert after_push in ([], [["banned_reach_pushed", "ladle", "loc2"]]), result.constraints

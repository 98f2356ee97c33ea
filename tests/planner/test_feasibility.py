"""The feasibility loop with hand-written fake motion checkers (the real one is services.motion)."""

from __future__ import annotations

import numpy as np
import pytest

from services.kernel.messages import ArmState, BaseState, MotionReply, MotionWorld
from services.kernel.step import Step
from services.planner.feasibility import failing_pair, plan_feasible
from services.planner.sim_state import SimState
from tests.paper import texts


def reply(
    step: Step, ok: bool, stage: str = "base_pose", end: BaseState | None = None, arm: ArmState | None = None
) -> MotionReply:
    return MotionReply(
        request_id=str(step),
        step=step,
        feasible=ok,
        stage="" if ok else stage,
        reason="" if ok else "fake failure",
        end_robot=end,
        end_arm=arm,
    )


def fails_on(predicate):
    """A checker that rejects steps for which predicate(step text, world) is true; records its calls."""
    calls: list[tuple[Step, MotionWorld, int]] = []

    def check(step: Step, world: MotionWorld, seed: int) -> MotionReply:
        calls.append((step, world, seed))
        return reply(step, not predicate(str(step), world))

    check.calls = calls  # type: ignore[attr-defined]
    return check


def test_accept_all_gives_the_symbolic_plan_in_both_modes(scene) -> None:
    s = scene("soup_demo1")
    paper = plan_feasible(s, fails_on(lambda st, w: False), mode="paper")
    aware = plan_feasible(s, fails_on(lambda st, w: False), mode="state_aware")
    assert paper.status == aware.status == "solved"
    assert paper.plan == aware.plan and len(paper.plan) == 7
    assert len(paper.iterations) == 1 and paper.iterations[0].feasible
    assert len(paper.motions) == 7


def test_paper_mode_demo3_ladle_unreachable_uses_cup(scene) -> None:
    s = scene("soup_demo3")
    check = fails_on(lambda step, w: "ladle" in step)
    result = plan_feasible(s, check, mode="paper")
    assert result.status == "solved"
    assert str(result.plan[0]) == "gofromto idle loc1 cup loc1" and "ungrip cup" == str(result.plan[-1])
    first = result.iterations[0]
    assert not first.feasible and first.failed_step == 0 and str(first.plan[0]) == "gofromto idle loc1 ladle loc1"
    assert first.constraint == ["man_disable", "idle", "ladle"]
    assert "base_pose" in first.reason
    assert result.constraints == [["man_disable", "idle", "ladle"]]


def test_paper_mode_reports_infeasible_when_every_tool_fails(scene) -> None:
    check = fails_on(lambda step, w: step.startswith("gofromto"))
    result = plan_feasible(scene("soup_demo3"), check, mode="paper")
    assert result.status == "infeasible"
    assert "man_disable(idle,cup)" in result.reason and "man_disable(idle,ladle)" in result.reason
    assert len(result.iterations) == 2


def test_iterations_are_bounded(scene) -> None:
    check = fails_on(lambda step, w: step.startswith("gofromto"))
    result = plan_feasible(scene("soup_demo3"), check, mode="paper", max_iterations=1)
    assert result.status == "infeasible" and "within 1 iterations" in result.reason


def _from_idle_to_ladle(step: str, world: MotionWorld) -> bool:
    """State-dependent rule: the ladle cannot be reached from the start, but from elsewhere."""
    return step.startswith("gofromto idle") and " ladle " in f"{step} "


def test_state_aware_finds_detour_where_paper_gives_up(scene) -> None:
    s = scene("state_aware_demo")
    paper = plan_feasible(s, fails_on(_from_idle_to_ladle), mode="paper")
    aware = plan_feasible(s, fails_on(_from_idle_to_ladle), mode="state_aware")
    assert paper.status == "infeasible", "the paper's global man_disable(idle, ladle) bans the only tool"
    assert aware.status == "solved"
    assert aware.cost == 8 == len(aware.plan)
    assert str(aware.plan[0]).startswith("gofromto idle loc1 ") and str(aware.plan[1]).endswith(" ladle loc1")
    assert all(not _from_idle_to_ladle(str(step), None) for step in aware.plan)  # type: ignore[arg-type]
    blocked = [it.constraint for it in aware.iterations if it.constraint]
    assert all(c[0] == "blocked" and "at(idle,loc1)" in c for c in blocked)


def test_state_aware_reuses_checked_prefixes(scene) -> None:
    check = fails_on(lambda step, w: step == "move ladle loc1 pot loc1")
    result = plan_feasible(scene("soup_demo1"), check, mode="state_aware")
    assert result.status == "solved" and "move ladle loc1 pot loc1" not in texts(result.plan)
    checked = [str(c[0]) for c in check.calls]  # type: ignore[attr-defined]
    assert checked.count("gofromto idle loc1 ladle loc1") == 1, "a prefix is checked once"


def test_state_aware_infeasible_has_reason(scene) -> None:
    result = plan_feasible(
        scene("soup_demo1"),
        fails_on(lambda st, w: st.startswith("grip")),
        mode="state_aware",
        max_iterations=50,
    )
    assert result.status == "infeasible" and result.reason


def test_world_carried_forward(scene) -> None:
    """Each step is checked from where the previous step ended; the held object moves with the robot."""
    s = scene("soup_demo1")
    seen: list[MotionWorld] = []
    ends = iter([BaseState(1.0, 2.5, 0.0), BaseState(1.0, 2.5, 0.0), BaseState(3.0, 1.5, 0.5)] + [None] * 4)

    def check(step, world, seed):
        seen.append(world)
        return reply(step, True, end=next(ends), arm=ArmState(lift_m=0.7, extension_m=0.3))

    result = plan_feasible(s, check, mode="paper", seed=7)
    assert result.status == "solved"
    assert seen[0].robot == BaseState(s.robot.pose.x, s.robot.pose.y, s.robot.pose.theta)
    assert seen[1].robot == BaseState(1.0, 2.5, 0.0)
    assert seen[2].held == "ladle" and seen[2].held_loc == 1
    assert seen[3].robot == BaseState(3.0, 1.5, 0.5)
    ladle_at = [np.array(next(o.pose.position for o in w.objects if o.name == "ladle")) for w in seen]
    # after grip (same base, same arm) the ladle has not moved; after the move it moved with the base
    assert np.allclose(ladle_at[2], ladle_at[1])
    assert np.linalg.norm(ladle_at[3] - ladle_at[2]) > 1.0
    assert seen[-1].held == "ladle"


def test_released_object_stays(scene) -> None:
    s = scene("soup_demo1")
    sim = SimState.initial(s)
    plan = [Step.parse(text) for text in (
        "gofromto idle loc1 ladle loc1",
        "grip ladle loc1",
        "move ladle loc1 bowl loc1",
        "ungrip ladle",
        "gofromto ladle loc1 pot loc1",
    )]
    ends = [
        BaseState(1, 2.5, 0),
        BaseState(1, 2.5, 0),
        BaseState(2, 1.2, 1),
        BaseState(2, 1.2, 1),
        BaseState(3, 2, 0),
    ]
    positions = []
    for step, end in zip(plan, ends, strict=True):
        sim.apply(step, reply(step, True, end=end, arm=ArmState(0.7, 0.3)))
        positions.append(np.array(sim.poses["ladle"].position))
    assert sim.symbolic.held is None and sim.symbolic.at == ("pot", "loc1")
    assert np.allclose(positions[3], positions[2]) and np.allclose(positions[4], positions[3])


def test_seeds_per_step_are_deterministic(scene) -> None:
    check = fails_on(lambda st, w: False)
    plan_feasible(scene("soup_demo1"), check, seed=40)
    assert [c[2] for c in check.calls] == list(range(40, 47))  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("step", "pair"),
    [
        ("gofromto idle loc1 ladle loc1", ("idle", "ladle")),
        ("gofromto bowl loc1 ladle loc2", ("idle", "ladle")),
        ("grip ladle loc1", ("idle", "ladle")),
        ("move ladle loc1 pot loc1", ("ladle", "pot")),
        ("do_liquid ladle loc1 pot loc1", ("ladle", "pot")),
        ("cease_liquid ladle loc1 bowl loc1", ("ladle", "bowl")),
    ],
)
def test_failing_pair_rule(scene, step, pair) -> None:
    assert failing_pair(Step.parse(step), SimState.initial(scene("soup_demo1"))) == pair


def test_ungrip_failure_disables_where_it_was_brought(scene) -> None:
    sim = SimState.initial(scene("soup_demo1"))
    for step in ["gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 bowl loc1"]:
        sim.apply(Step.parse(step))
    assert failing_pair(Step.parse("ungrip ladle"), sim) == ("ladle", "bowl")


def test_symbolic_only_without_checker(scene) -> None:
    result = plan_feasible(scene("soup_demo2"), None)
    assert result.status == "solved" and len(result.plan) == 5 and result.motions == []


def test_replanning_checks_from_the_live_world(scene) -> None:
    from services.kernel.messages import ObjectState, Pose

    s = scene("soup_demo1")
    state = SimState.initial(s).symbolic
    state.held, state.held_loc, state.at = "ladle", "loc1", ("ladle", "loc1")
    live = MotionWorld(
        scene=s,
        robot=BaseState(2.0, 2.0, 1.0),
        arm=ArmState(0.8, 0.2),
        objects=[ObjectState(name="ladle", pose=Pose(position=(2.1, 2.2, 0.8)))],
        held="ladle",
        held_loc=1,
    )
    seen: list[MotionWorld] = []

    def check(step, world, seed):
        seen.append(world)
        return reply(step, True)

    result = plan_feasible(s, check, state=state, start=live)
    assert result.status == "solved" and str(result.plan[0]) == "move ladle loc1 pot loc1"
    assert seen[0].robot == live.robot and seen[0].held == "ladle"
    assert next(o for o in seen[0].objects if o.name == "ladle").pose.position == (2.1, 2.2, 0.8)


def test_the_planner_process_carries_a_held_object_without_importing_scipy() -> None:
    """The planner service's modules and a grip-then-move through SimState leave scipy unimported: it cost
    every planner process (one per episode) a third of a second of start-up (kernel.pose.QuatRotation)."""
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys; import services.planner.service; from services.kernel.scene_loader import load_scene; "
            "from services.kernel.step import Step; from services.kernel.messages import ArmState, BaseState, "
            "MotionReply; from services.planner.sim_state import SimState; "
            "s = SimState.initial(load_scene('scenes/soup_demo1.json')); before = s.poses['ladle']; "
            "steps = [Step.parse(t) for t in ('grip ladle loc1', 'move ladle loc1 bowl loc1')]; "
            "[s.apply(t, MotionReply(request_id='r', step=t, feasible=True, end_robot=BaseState(2.0, 1.0, 0.5), "
            "end_arm=ArmState(0.8, 0.2))) for t in steps]; "
            "print(s.symbolic.held, s.poses['ladle'] != before, 'scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.split() == ["ladle", "True", "False"], out.stdout + out.stderr

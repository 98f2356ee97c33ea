"""`tamp up`'s verdict: a collision fails an episode even when a replan reached the goal, and it says both."""

from __future__ import annotations

from pathlib import Path

from services.kernel import messages as m
from services.launcher import EpisodeWatch, verdict

LOG = Path("logs/x.mcap")


def _watch(state: str, goal: bool, collisions: int = 0, heard: int = 0) -> EpisodeWatch:
    watch = EpisodeWatch()
    for i in range(heard):
        hit = m.Collision(link="base_link", object="crate", depth_m=0.003, position=(0.8, 1.35, 0.1),
                          base=m.BaseState(0.8, 1.3, 1.5), arm=m.ArmState(), command_id=f"c{i}")
        hit.header = m.Header(sender="bridge", seq=i, stamp_ns=12_620_000_000)
        watch.collisions.append(hit)
    watch.on_status(m.EpisodeStatus(episode_id="e", state=state, goal_holds=goal, collisions=collisions,
                                    reason="goal holds" if goal else "gave up"))
    return watch


def test_goal_without_collision_is_success():
    assert verdict(_watch("succeeded", True), LOG) == (0, [f"goal holds; log {LOG}"])


def test_goal_after_a_collision_fails_and_says_both():
    code, lines = verdict(_watch("succeeded", True, collisions=1, heard=1), LOG)
    assert code == 1
    assert lines[0] == ("the robot collided 1 time (first: collision at 12.62 s: base_link with crate, depth 3.0 mm "
                        "at (0.800, 1.350, 0.100) (stopped c0))")
    assert lines[1] == f"goal holds, but the episode had a collision; log {LOG}"


def test_the_planners_count_stands_when_the_launcher_missed_a_report():
    code, lines = verdict(_watch("succeeded", True, collisions=2), LOG)
    assert code == 1 and lines[0] == "the robot collided 2 times"


def test_a_failed_episode_fails():
    code, lines = verdict(_watch("failed", False), LOG)
    assert code == 1 and lines == [f"episode failed: gave up; log {LOG}"]

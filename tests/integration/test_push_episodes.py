"""Pushing in whole episodes (issue 19): real processes, the simulated Stretch sliding the ladle with a tool.

push_ladle_across_island: the ladle lies 0.8 m from every edge of an island, out of reach; the stick pushes
it towards an edge, the robot lays the stick down, takes the ladle and serves the soup. With push noise
(`tamp up --faults`, the ladle slips off the tip and ends short) the executive sees from motion capture
that it is still out of reach and pushes again.

rake_ladle_off_counter: the ladle lies deep on a counter against the wall, where nothing but a rake gets
it: the stick's hooked end (a tine) goes beyond it and the arm retracts, pulling it towards the robot.
With push noise the stick rakes again.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely

from services.kernel import messages as m
from tests.integration.episode import REPO, Episode, plan_causes, run_up
from tests.tiers import shipped

pytestmark = pytest.mark.integration

ISLAND_TOP = shapely.box(1.7, 1.7, 3.3, 3.3)
LADLE_AT = (2.5, 2.5, 0.8)
COUNTER_TOP = shapely.box(1.5, 3.8, 3.5, 5.0)
LADLE_ON_COUNTER = (2.5, 4.55, 0.8)


def truth_of(episode: Episode, name: str) -> list[tuple[int, np.ndarray]]:
    out = []
    for truth in episode.of(m.SIM_TRUTH):
        for body in truth.bodies:
            if body.name == name:
                out.append((truth.header.stamp_ns, np.array(body.pose.position)))
    return out


def pushes(episode: Episode) -> list[m.RobotCommand]:
    return [c for c in episode.of(m.ROBOT_COMMAND) if c.step is not None and c.step.kind == "push"]


def assert_slid_on_the_island(episode: Episode) -> np.ndarray:
    return assert_slid_on(episode, ISLAND_TOP, LADLE_AT)


def assert_slid_on(episode: Episode, top: shapely.Polygon, ladle_at: tuple[float, float, float]) -> np.ndarray:
    """The ladle's simulated truth until it is gripped: it slid on ``top`` from ``ladle_at``, with the tip, never
    lifted, never off the top; where it was when the gripper came for it."""
    path = truth_of(episode, "ladle")
    start = path[0][1]
    assert np.allclose(start, ladle_at, atol=1e-6)
    grips = [c for c in episode.of(m.ROBOT_COMMAND) if c.kind == "grip" and c.object == "ladle"]
    assert grips, "the ladle was gripped"
    grip_ns = min(c.header.stamp_ns for c in grips)
    before_grip = [p for t, p in path if t <= grip_ns]
    slid = before_grip[-1]
    assert slid[2] == pytest.approx(ladle_at[2], abs=1e-6), "it slid on the top, never lifted"
    assert float(np.linalg.norm(slid[:2] - start[:2])) > 0.04
    positions = {tuple(np.round(p, 4)) for p in before_grip}
    assert len(positions) > 5, "it moved with the tip, not in one jump"
    for p in before_grip:  # the ladle's footprint (0.03 x 0.25, turned 90 degrees) stayed on the top
        assert top.contains(shapely.box(p[0] - 0.015, p[1] - 0.125, p[0] + 0.015, p[1] + 0.125)), p
    return slid


def base_during_pushes(episode: Episode) -> list[np.ndarray]:
    """Where the robot's base stood while each push command ran (its state at the command's end)."""
    done = {f.command_id: f.header.stamp_ns for f in episode.of(m.ROBOT_FEEDBACK) if f.status == "succeeded"}
    states = [(s.header.stamp_ns, np.array([s.base.x, s.base.y])) for s in episode.of(m.ROBOT_STATE)]
    out = []
    for push in pushes(episode):
        end = done[push.command_id]
        out.append([xy for t, xy in states if t <= end][-1])
    return out


@shipped("push_ladle_across_island")
def test_the_stick_pushes_the_ladle_within_reach_and_the_soup_is_served(shipped_episode) -> None:
    episode = shipped_episode("push_ladle_across_island")
    assert episode.code == 0, episode.why()
    assert len(pushes(episode)) == 1, episode.out
    assert any(c.startswith("pushed ladle") for c in plan_causes(episode)), plan_causes(episode)
    slid = assert_slid_on_the_island(episode)
    # mocap saw it move too: the world state's ladle follows the truth
    seen = [o.pose.position for w in episode.of(m.WORLD_STATE) for o in w.objects if o.name == "ladle"]
    assert any(float(np.linalg.norm(np.array(p[:2]) - slid[:2])) < 0.01 for p in seen)
    final = episode.of(m.EPISODE_STATUS)[-1]
    assert final.state == "succeeded" and final.goal_holds and final.collisions == 0


def test_with_push_noise_the_ladle_ends_short_and_is_pushed_again(tmp_path) -> None:
    faults = tmp_path / "faults.json"
    faults.write_text(json.dumps({"push_slip": 0.8, "seed": 4}))
    episode = run_up(REPO / "scenes" / "push_ladle_across_island.json", tmp_path / "L.mcap", "--faults", str(faults))
    assert episode.code == 0, episode.why()
    assert len(pushes(episode)) >= 2, episode.out
    causes = plan_causes(episode)
    assert sum(c.startswith("pushed ladle") for c in causes) >= 2, causes
    assert_slid_on_the_island(episode)


def assert_raked_towards_the_robot(episode: Episode) -> None:
    slid = assert_slid_on(episode, COUNTER_TOP, LADLE_ON_COUNTER)
    start = np.array(LADLE_ON_COUNTER[:2])
    for base in base_during_pushes(episode):  # each push pulled it nearer to where the robot stood raking
        assert np.linalg.norm(slid[:2] - base) < np.linalg.norm(start - base) - 0.05, (slid, base)


@shipped("rake_ladle_off_counter")
def test_the_hook_rakes_the_ladle_off_the_back_of_the_counter_and_the_soup_is_served(shipped_episode) -> None:
    episode = shipped_episode("rake_ladle_off_counter")
    assert episode.code == 0, episode.why()
    assert [str(c.step) for c in pushes(episode)] == ["push stick loc1 ladle"], episode.out
    assert_raked_towards_the_robot(episode)
    final = episode.of(m.EPISODE_STATUS)[-1]
    assert final.state == "succeeded" and final.goal_holds and final.collisions == 0


def test_with_push_noise_the_hook_rakes_again(tmp_path) -> None:
    faults = tmp_path / "faults.json"
    faults.write_text(json.dumps({"push_slip": 1.0, "push_angle_error_rad": 0.2, "seed": 1}))
    episode = run_up(REPO / "scenes" / "rake_ladle_off_counter.json", tmp_path / "L.mcap", "--faults", str(faults))
    assert episode.code == 0, episode.why()
    assert len(pushes(episode)) >= 2, episode.out
    assert sum(c.startswith("pushed ladle") for c in plan_causes(episode)) >= 2, plan_causes(episode)
    assert_raked_towards_the_robot(episode)

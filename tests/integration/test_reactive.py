"""Reactive replanning (paper III-B-4) with world changes injected into the simulation.

`tamp up --event T:KIND:ARGS` changes the simulated world; the executive must notice from what mocap
shows (world events, world state), not from being told, and replan from the current state.

Each change is anchored on a step (``stepK+S``: S s of sim time after the robot began step K), not on
the clock: how much sim time passes before the first step depends on how long planning takes on the wall
clock, so a change meant for the middle of the first drive is ``step1+S``.
Demo 1's first drive (gofromto idle loc1 ladle loc1) lasts 18.9 s of sim time.
"""

from __future__ import annotations

import pytest

from services.kernel import messages as m
from tests.integration.episode import plan_causes, run_up

pytestmark = pytest.mark.integration


def test_ladle_moved_while_the_robot_drives_to_it(tmp_path) -> None:
    # The ladle moves 4 s into the drive. To stop the drive, the change must travel from the simulator
    # through mocap (240 Hz frames) to the executive and back as a stop before the drive's other 14.9 s of
    # sim time are over. At --speed 0 that was a race with the wall clock, and it ran at 1.5x real time; the
    # simulator now waits for mocap and for the executive of a running step (services.bus.follow), so the
    # stop comes within the lockstep's bound (below) however loaded the machine is.
    episode = run_up("soup_demo1", tmp_path / "L.mcap", "--event", "step1+4:move:ladle:1.25,3.1,0.6")
    assert episode.code == 0, episode.why()
    causes = plan_causes(episode)
    assert len(causes) >= 2 and "moved ladle" in causes[1], causes
    stops = [c for c in episode.of(m.ROBOT_COMMAND) if c.kind == "stop"]
    assert stops, "the drive to the old place is stopped"
    stopped = [f for f in episode.of(m.ROBOT_FEEDBACK) if f.status == "stopped"]
    assert [f.command_id for f in stopped] == ["soup_demo1-seed0/p0/s0"], "the first drive was cut short"
    # on the simulator's clock, the robot stopped soon after the move (4 s after the drive was accepted):
    # 0.4-0.75 s in runs here, 7.9 and 12.9 s at --speed 0 before the lockstep. At worst the simulator runs its
    # lead (1 s) and two report periods (mocap's and the executive's, 0.25 s each) past what the executive has
    # seen. Measured at the bridge's "stopped", not at the stop command's stamp: the executive stamps a
    # command with the last robot state it heard, which can be older than the world event that made it stop
    # (a quiet test-integration run, 2026-12-18: the move at 4.66 s, the stop stamped 4.16 s, the robot
    # stopped at 5.06 s)
    [accepted] = [f for f in episode.of(m.ROBOT_FEEDBACK)
                  if f.command_id == "soup_demo1-seed0/p0/s0" and f.status == "accepted"]
    moved_ns = accepted.header.stamp_ns + 4_000_000_000
    assert 0 <= stopped[0].header.stamp_ns - moved_ns < 2_000_000_000, (stopped[0].header.stamp_ns - moved_ns) / 1e9


def test_ladle_moved_at_full_speed_is_caught_before_the_grip(tmp_path) -> None:
    episode = run_up("soup_demo1", tmp_path / "L.mcap", "--event", "step1+10:move:ladle:1.25,3.1,0.6")
    assert episode.code == 0, episode.why()
    assert any("ladle" in c and "moved" in c for c in plan_causes(episode)[1:]), plan_causes(episode)
    world_after = [w for w in episode.of(m.WORLD_STATE) if w.held == "ladle"]
    assert next(o.pose.position for o in world_after[0].objects if o.name == "ladle")[0] > 1.2
    grips = [c for c in episode.of(m.ROBOT_COMMAND) if c.kind == "grip"]
    world_after = [w for w in episode.of(m.WORLD_STATE) if w.held == "ladle"]
    assert grips and world_after, "the ladle is gripped at its new place"
    ladle_at_grip = next(o.pose.position for o in world_after[0].objects if o.name == "ladle")
    assert ladle_at_grip[0] > 1.2


def test_ladle_removed_before_it_is_gripped_switches_to_the_cup(tmp_path) -> None:
    episode = run_up("soup_ladle_or_cup", tmp_path / "L.mcap", "--event", "step1+2:remove:ladle")
    assert episode.code == 0, episode.why()
    plans = episode.of(m.PLAN)
    assert "ladle" in plans[0].steps[0].objects
    assert "removed ladle" in plans[-1].cause
    assert str(plans[-1].steps[0]) == "gofromto idle loc1 cup loc1"
    assert all("ladle" not in s.objects for s in plans[-1].steps)


def test_grip_that_fails_once_is_retried(tmp_path) -> None:
    episode = run_up("soup_demo1", tmp_path / "L.mcap", "--event", "1:grip_fail:ladle")
    assert episode.code == 0, episode.why()
    failed = [f for f in episode.of(m.ROBOT_FEEDBACK) if f.status == "failed"]
    assert len(failed) == 1
    plans = episode.of(m.PLAN)
    assert "grip ladle loc1" in plans[1].cause and "failed" in plans[1].cause
    assert str(plans[1].steps[0]) == "grip ladle loc1", "replanned from the current state: already at the ladle"


def test_pot_spilled_before_the_scoop_ends_infeasible(tmp_path) -> None:
    episode = run_up("soup_demo1", tmp_path / "L.mcap", "--event", "step1+10:spill:pot")
    assert episode.code == 1, episode.out
    final = episode.of(m.EPISODE_STATUS)[-1]
    assert final.state == "infeasible" and not final.goal_holds
    assert "liquid" in final.reason
    assert "planning: world changed: fact_removed pot has_liquid(pot)" in episode.out, episode.out
    assert any(c.kind == "stop" for c in episode.of(m.ROBOT_COMMAND)), "robot left stopped"
    assert "infeasible" in episode.out
    # The replan's PlanMsg (6.5 kB) goes out within half a millisecond of the stop and the final status. Under
    # load it was missing from the log in about 1 run in 5 (issue 21): zenoh's shared-memory transport had put
    # it in a chunk the sender's watchdog reclaimed before the busy recorder mapped it, and the recorder's zenoh
    # dropped it with only a debug line. The bus turns shared memory off (services/bus/config.py).
    plans = episode.of(m.PLAN)
    assert "has_liquid(pot)" in plans[-1].cause, [(p.plan_id, p.cause) for p in plans]


@pytest.mark.parametrize("bad", ["nonsense", "5:teleport:ladle", "x:remove:ladle", "5:remove:spoon"])
def test_bad_event_is_refused_before_anything_runs(tmp_path, bad: str) -> None:
    episode = run_up("soup_demo1", tmp_path / "L.mcap", "--event", bad)
    assert episode.code == 2, episode.out
    assert "Traceback" not in episode.out

"""Services and the router killed with SIGKILL in the middle of demo 1 and started again (`tamp up --restart N`).

The robot stops while the planner is gone or unreachable (the bridge's watchdog) and while motion is gone
(the executive), the clients reconnect, a restarted simulated bridge continues its world from its
checkpoint, and the episode continues, re-planned from the current state, and reaches the goal.

Each kill lands when the bus says so: the probe of :class:`LiveEpisode` sees the bridge report the robot
moving in step 3 ("move ladle loc1 pot loc1", the ladle in hand), never a wall-clock delay after a line.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from services.kernel import messages as m
from services.kernel.ids import PlanIds
from services.recorder.logfile import read_messages
from tests.integration.episode import REPO, Episode, LiveEpisode

pytestmark = pytest.mark.integration

STEP3 = PlanIds("soup_demo1-seed0", 0).command(2)
"""The command of the first plan's step 3, "move ladle loc1 pot loc1" (22 s of simulated time)."""

def driving_in_step3(live: LiveEpisode) -> bool:
    """The robot is on step 3's drive: it has left the ladle's table, the arm still at its travel height."""
    return live.robot_in(STEP3) and live.robot is not None and live.robot.base.x > 1.3


def run_and_kill(service: str, log: Path) -> tuple[Episode, int]:
    """Demo 1; SIGKILL ``service`` as soon as the robot is seen moving in step 3; the episode, the kill's sim time.

    The bridge is killed on the drive instead, while the arm holds still. Killed while the arm moves, the
    restarted bridge resumes from a checkpoint up to 50 ms of wall time old while mocap still shows the dead
    bridge's last frames: the replan then sees the ladle centimetres from where the gripper holds it, and
    step 3 has only 3-4 cm to spare (tests/motion/test_replan_margin.py). That is a weakness of the product,
    reported in issue 21, not something this test should land on by chance.

    Killing the planner or motion must stop the robot before step 3 ends: the bridge's watchdog (or the
    executive) has to hear the liveliness token go while the command still runs. At --speed 0 that was a race
    between the wall time the token takes to go and the wall time the rest of the step takes, and these kills
    ran at 4x real time to win it. The simulator now waits for its followers (services.bus.follow): the
    executive holds it while step 3 runs, so a killed planner freezes the world until its token goes and the
    watchdog stops the robot; the probe holds it from the moment it saw the robot in step 3 until the kill.
    """
    live = LiveEpisode("soup_demo1", log, "--restart", "2")
    moment = (lambda: driving_in_step3(live)) if service == "bridge" else (lambda: live.robot_in(STEP3))
    try:
        live.wait_for(lambda: service in live.pids and moment(), f"the robot moving in {STEP3}")
        killed_at_ns = live.kill(service)
        return live.finish(), killed_at_ns
    finally:
        live.close()


def plans(episode: Episode) -> list[m.PlanMsg]:
    return episode.of(m.PLAN)


ROUTER_FLAKE = pytest.mark.xfail(strict=False, reason=(
    "known intermittent bug, seen once in the full suite under load (2026-12-16): after the router is killed "
    "and restarted, the motion service never answered again - the log has the planner's check request resent "
    "every 5 s for 60 s and no reply - although the recorder heard every request; alone it passes. To be "
    "found: whether motion's subscriber or its reply publisher is not re-declared on the new router. It "
    "failed again in a make test-stress run on 2026-12-17 (pytest -q kept no details) with zenoh's shared "
    "memory off, so shared memory is not its cause. A second way this case failed, found in a loop of it under "
    "stress-ng (1 run in 10, 2026-12-17) and fixed: the replan used the last world state from before the "
    "outage and ended infeasible (Executive._stop_and_wait_at_rest); the episode may have failed so before"))


@pytest.mark.parametrize("service", ["motion", "planner", "mocap", pytest.param("router", marks=ROUTER_FLAKE),
                                     "bridge"])
def test_episode_survives_a_killed_service(tmp_path: Path, service: str) -> None:
    log = tmp_path / "L.mcap"
    episode, killed_at_ns = run_and_kill(service, log)
    assert f"{service} died (code -9); restarted" in episode.out, episode.out
    assert episode.code == 0, episode.why()
    assert episode.lockstep_stalls() == [], "a dead follower held the simulator until it was let go"
    if service != "router":
        # the recorder stayed up and connected: the log of the whole episode has nothing missing
        stats = episode.metadata()["tamp.recorder"]
        assert stats["gaps"] == "0" and stats["dropped_backlog"] == "0", stats
    feedback = episode.of(m.ROBOT_FEEDBACK)
    if service == "planner":
        [watchdog] = [f for f in feedback if f.status == "stopped" and "watchdog" in f.reason]
        assert watchdog.command_id == STEP3, "the robot was stopped in step 3 while the planner was gone"
        # on the logged clock: stopped after the kill within the lockstep's bound, not just before the step's
        # 22 s were over. 0.1-0.5 s in runs here; at worst the probe's hold lets the simulator run its lead
        # (1 s) and a report period (0.25 s) past the clock the probe last heard, and the dead planner's hold
        # as much again: 2.5 s
        assert killed_at_ns <= watchdog.header.stamp_ns < killed_at_ns + 2_500_000_000, (
            (watchdog.header.stamp_ns - killed_at_ns) / 1e9)
        assert str(plans(episode)[-1].steps[0]).startswith("move ladle"), "re-planned from the current state"
        # the restarted planner announced its scene again, and mocap did not forget what the bridge had said
        # (services.mocap.pipeline.MocapPipeline.set_scene): no state without the robot after one with it
        stamps = [state.robot_stamp_ns for state in episode.of(m.WORLD_STATE)]
        first = next(i for i, stamp in enumerate(stamps) if stamp)
        assert 0 not in stamps[first:], "a world state forgot the robot"
    if service == "motion":
        # the executive cannot re-check a changing world without motion: the robot waits at rest
        assert any(f.status == "stopped" and f.command_id == STEP3 for f in feedback), (
            "the robot was stopped in step 3 while motion was gone")
        last = plans(episode)[-1]
        assert "motion lost" in last.cause and str(last.steps[0]).startswith("move ladle"), last
    if service == "bridge":
        # the simulated world survived its simulator: the restarted bridge still holds the ladle
        states = episode.of(m.ROBOT_STATE)
        restarted = [i for i in range(1, len(states)) if states[i].header.seq < states[i - 1].header.seq]
        assert restarted, "the bridge's sequence restarted"
        assert states[restarted[0]].held == "ladle"
        replans = plans(episode)
        assert len(replans) >= 2 and str(replans[-1].steps[0]).startswith("move ladle"), [p.steps for p in replans]
        assert "bridge" in replans[-1].cause, replans[-1].cause


def test_killed_recorder_loses_only_its_own_window(tmp_path: Path) -> None:
    log = tmp_path / "L.mcap"
    episode, _ = run_and_kill("recorder", log)
    assert episode.code == 0, episode.why()
    second = tmp_path / "L.restart1.mcap"
    fixed = tmp_path / "fixed.mcap"
    subprocess.run([sys.executable, "-m", "services.cli", "record", "--recover", str(log), "-o", str(fixed)],
                   cwd=REPO, check=True, capture_output=True, timeout=60)
    first = list(read_messages(fixed))
    after = list(read_messages(second))
    assert first and after
    # per publisher and key, the sequence numbers either side of the kill window are all there
    for part in (first, after):
        seqs: dict[tuple[str, str], list[int]] = {}
        for msg in part:
            seqs.setdefault((msg.topic, msg.sender), []).append(msg.seq)
        for key, values in seqs.items():
            assert values == list(range(values[0], values[0] + len(values))), f"hole inside a part: {key}"
    # only the kill and restart are missing: the parts do not overlap, and every publisher that lived through
    # the window goes on after it with a later sequence number (the restarted recorder's own count restarts)
    assert first[-1].log_time_ns < after[0].log_time_ns
    last_before = {(x.topic, x.sender): x.seq for x in first if x.sender != "recorder"}
    first_after: dict[tuple[str, str], int] = {}
    for x in after:
        first_after.setdefault((x.topic, x.sender), x.seq)
    went_on = last_before.keys() & first_after.keys()
    assert went_on and all(first_after[k] > last_before[k] for k in went_on), sorted(
        (k, last_before[k], first_after[k]) for k in went_on if first_after[k] <= last_before[k])
    steps = [m.decode(x.data, m.RobotCommand).step for x in first + after if x.topic == m.ROBOT_COMMAND.key]
    assert str(steps[-1]) == "ungrip ladle"

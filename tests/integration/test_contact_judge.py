"""The simulator and `tamp audit` as independent judges, with real processes over Zenoh and real logs.

- A robot commanded straight into a table (no planner): the bridge stops it with the collision
  failure, publishes where, and the audit of the recorded log finds the same contact.
- Every shipped scene run with `tamp up --speed 0`: no collision in the simulator, none in the audit.
- The audit flags a copy of a real log in which a body was moved onto the robot, and passes the original.
- A collision fails `tamp up` even when a replan then reaches the goal.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from services.bus.session import attachment_for
from services.cli import main
from services.kernel import messages as m
from services.recorder.episode_writer import EpisodeWriter
from services.recorder.logfile import LogReader
from tests.integration.episode import REPO, run_up
from tests.recorder.harness import client_bus, router, start_recorder, stop, tamp, wait_until
from tests.robot_bridge.fixtures import kitchen_dict
from tests.tiers import shipped

pytestmark = pytest.mark.integration

SHIPPED_SCENES = ("clutter30", "powder_spoon", "push_ladle_across_island", "rake_ladle_off_counter",
                  "soup_and_sugar",
                  "soup_cup_within_4_steps", "soup_demo1", "soup_demo2", "soup_demo3", "soup_ladle_or_cup",
                  "soup_two_ladles_deadline", "state_aware_demo", "two_tools_one_bench", "water_plant")
INFEASIBLE_SCENES = ("push_ladle_wedged",)
"""Shipped to show an infeasible verdict (tests/planner/test_push.py): they have no episode to judge."""


def audit(log: Path, *extra: str) -> subprocess.CompletedProcess:
    """`tamp audit LOG` as a process of its own (the exit code and output a user's script sees)."""
    return subprocess.run([sys.executable, "-m", "services.cli", "audit", str(log), *extra], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def audit_here(log: Path, *extra: str) -> subprocess.CompletedProcess:
    """`tamp audit LOG` run by the CLI's main in this process: the same verdict and lines without a process
    start (a third of an audit's CPU), for the tests that audit a log per shipped scene."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["audit", str(log), *extra])
    return subprocess.CompletedProcess(["tamp", "audit", str(log), *extra], code, out.getvalue(), err.getvalue())


def test_the_list_is_every_shipped_scene():
    assert sorted(p.stem for p in (REPO / "scenes").glob("*.json")) == sorted(SHIPPED_SCENES + INFEASIBLE_SCENES)


def test_a_robot_commanded_into_a_table_is_stopped_and_the_audit_says_where(tmp_path):
    scene = tmp_path / "kitchen.json"
    scene.write_text(json.dumps(kitchen_dict()))
    log = tmp_path / "ram.mcap"
    collisions: list[m.Collision] = []
    feedback: list[m.RobotFeedback] = []
    clock: list[int] = []
    with router() as endpoint, client_bus("tester", endpoint) as bus:
        bus.subscribe(m.SIM_COLLISION, collisions.append)
        bus.subscribe(m.ROBOT_FEEDBACK, feedback.append)
        bus.subscribe(m.SIM_CLOCK, lambda msg: clock.append(msg.sim_time_ns))
        recorder = start_recorder(endpoint, log, bus)
        bridge = tamp("bridge", "--scene", str(scene), "--speed", "0", "-e", endpoint)
        try:
            assert not bus.wait_for_services({"bridge"}, 30.0), "the bridge never came up"
            assert wait_until(lambda: clock, 10.0), "no sim clock"
            # the robot starts at (1, 1); the table's front face is at y = 3.0. Stamped in sim time:
            # the bridge refuses commands from another clock
            bus.publish(m.ROBOT_COMMAND, m.RobotCommand(
                command_id="ram", kind="trajectory", trajectory=m.Trajectory(base=[(1.0, 3.25, 1.5708)])),
                stamp_ns=clock[-1])
            assert wait_until(lambda: any(f.status == "failed" for f in feedback), 60.0), feedback
            assert wait_until(lambda: collisions, 10.0)
        finally:
            bridge_code, bridge_err = stop(bridge, signal.SIGINT)
            recorder_code, recorder_err = stop(recorder, signal.SIGINT)
    assert (bridge_code, recorder_code) == (0, 0), bridge_err + recorder_err
    [failed] = [f for f in feedback if f.status == "failed"]
    first = collisions[0]
    assert failed.command_id == "ram" and failed.reason == f"collision: {first.link} with table"
    assert first.object == "table" and first.command_id == "ram"
    assert first.position[1] == pytest.approx(3.0, abs=0.01) and 0.0 < first.depth_m < 0.01
    logged = [x for x in LogReader(log).messages() if x.topic == m.SIM_COLLISION.key]
    assert [m.decode(x.data, m.Collision).link for x in logged] == [c.link for c in collisions]

    audited = audit(log, "--scene", str(scene))
    assert audited.returncode == 1, audited.stdout + audited.stderr
    line = next(x for x in audited.stdout.splitlines() if f"{first.link} with table" in x)
    start_s = float(re.search(r"(\d+\.\d+)(-\d+\.\d+)? s:", line).group(1))
    assert start_s == pytest.approx(first.header.stamp_ns / 1e9, abs=0.021)
    y = float(re.search(r"at \([\d.]+, ([\d.]+),", line).group(1))
    assert y == pytest.approx(3.0, abs=0.01)


@pytest.mark.parametrize("scene", [pytest.param(scene, marks=shipped(scene)) for scene in SHIPPED_SCENES])
def test_shipped_scene_runs_without_a_collision_and_its_audit_finds_none(scene, shipped_episode):
    episode = shipped_episode(scene)
    assert episode.code == 0, episode.why()
    assert episode.lockstep_stalls() == []
    assert episode.of(m.SIM_COLLISION) == [], episode.out
    assert episode.of(m.EPISODE_STATUS)[-1].collisions == 0
    audited = audit_here(episode.log)
    assert audited.returncode == 0, audited.stdout + audited.stderr
    assert "no overlap" in audited.stdout and "against tamp/sim/truth" in audited.stdout


@shipped("two_tools_one_bench")
@pytest.mark.timeout(600)
def test_two_transfers_with_both_tools_on_one_bench_reach_the_goal_in_the_default_mode(shipped_episode):
    """The issue's layout: ladle and spoon 0.4 m apart on one bench. The default mode plans it
    first time (14 steps: each tool used, let go in the container it filled) and the run ends at the goal."""
    episode = shipped_episode("two_tools_one_bench")
    assert episode.code == 0, episode.why()
    plan = episode.of(m.PLAN)[-1]
    steps = [str(s) for s in plan.steps]
    assert len(steps) == 14 and len(plan.iterations) == 1, steps
    assert steps[6] == "ungrip ladle" and steps[7] == "gofromto ladle loc1 spoon loc1"
    assert episode.of(m.EPISODE_STATUS)[-1].collisions == 0


def _moved_onto_the_robot(source: Path, out: Path, body: str, from_s: float, to_s: float) -> Path:
    """A copy of a log in which ``body``'s truth sits on the robot's base from from_s to to_s."""
    reader = LogReader(source)
    robot_at: tuple[float, float] | None = None
    with out.open("wb") as f:
        writer = EpisodeWriter(f, scene_name="edited")
        for x in reader.messages():
            data = x.data
            if x.topic == m.ROBOT_STATE.key:
                state = m.decode(data, m.RobotState)
                robot_at = (state.base.x, state.base.y)
            elif x.topic == m.SIM_TRUTH.key and from_s <= x.publish_time_ns / 1e9 <= to_s and robot_at:
                truth = m.decode(data, m.SimTruth)
                for b in truth.bodies:
                    if b.name == body:
                        b.pose = m.Pose((robot_at[0], robot_at[1], 0.0), b.pose.orientation)
                data = msgspec.json.encode(truth)
            header = m.Header(sender=x.sender, seq=x.seq, stamp_ns=x.publish_time_ns)
            assert writer.add_sample(x.topic, data, attachment_for(header), x.log_time_ns) == "written"
        writer.finish()
    return out


@shipped("soup_demo1")
def test_the_audit_flags_a_log_edited_to_overlap_and_passes_the_original(shipped_episode, tmp_path):
    original = shipped_episode("soup_demo1").log
    passed = audit_here(original)
    assert passed.returncode == 0, passed.stdout + passed.stderr
    edited = _moved_onto_the_robot(original, tmp_path / "edited.mcap", "cabinet", 5.0, 5.5)
    flagged = audit(edited)
    assert flagged.returncode == 1, flagged.stdout + flagged.stderr
    spans = [x for x in flagged.stdout.splitlines() if "with cabinet" in x]
    assert spans and all("with cabinet" in x for x in flagged.stdout.splitlines()[1:-1])
    assert any(x.strip().startswith("base_link with") or ": base_link with cabinet" in x for x in spans)
    starts = [float(re.search(r"(\d+\.\d+)(-\d+\.\d+)? s:", x).group(1)) for x in spans]
    assert min(starts) == pytest.approx(5.0, abs=0.03) and max(starts) <= 5.5
    assert flagged.stdout.splitlines()[-1] == f"tamp audit: {len(spans)} overlap{'s' if len(spans) > 1 else ''}"


def test_a_bad_log_is_refused_in_one_line(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    result = audit(junk)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.count("\n") == 1 and "not an MCAP file" in result.stderr
    empty = tmp_path / "nothing.mcap"
    with empty.open("wb") as f:
        EpisodeWriter(f, scene_name="empty").finish()
    result = audit(empty)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr


def test_an_obstacle_moved_onto_the_drive_path_is_seen_and_driven_around(tmp_path):
    """Demo 1 with a crate put on the first drive's path 3 s into the drive (issue 15, "obstacles in the
    path"): the executive, watching every body, stops the robot and replans with the cause naming the
    crate; the motion planner goes around it; the bowl gets its soup without any contact."""
    scene = json.loads((REPO / "scenes" / "soup_demo1.json").read_text())
    scene["name"] = "soup_demo1_crate"
    scene["objects"].append({"name": "crate", "pose": {"position": [3.7, 0.3, 0.0], "rpy": [0, 0, 0]},
                             "properties": {"length": 0.3, "width": 0.3, "height": 0.3, "mass": 5.0},
                             "shape": "box"})
    path = tmp_path / "crate.json"
    path.write_text(json.dumps(scene))
    log = tmp_path / "crate.mcap"
    # the first drive runs (0.5, 0.5) -> (0.8, 0.5) -> (0.9, 1.5) -> (0.93, 2.29): the crate lands on its
    # last leg while the robot is on the first two
    # At --speed 0 this was a race with the wall clock: the simulator ran about 20x real time, and the
    # executive's reaction (a world state over the bus, a stop back) let the simulated robot drive on for
    # seconds; it reached the crate first in two runs of three, and the test ran at 2x real time. The
    # simulator now waits for mocap and for the executive of a running step (services.bus.follow): the crate
    # is seen within the lockstep's bound (2 s of sim time at worst, tests/integration/test_reactive.py) of
    # landing, while it is over a metre ahead of the robot.
    episode = run_up(path, log, "--event", "step1+3:move:crate:0.88,1.8,0")
    assert episode.code == 0, episode.why()
    plans = episode.of(m.PLAN)
    assert len(plans) >= 2 and "path blocked by crate" in plans[1].cause, [p.cause for p in plans]
    assert episode.of(m.SIM_COLLISION) == []
    final = episode.of(m.EPISODE_STATUS)[-1]
    assert final.goal_holds and final.collisions == 0
    audited = audit(log)
    assert audited.returncode == 0 and "no overlap" in audited.stdout, audited.stdout

"""The whole system as separate processes over Zenoh: `tamp up` on the paper's three demonstrations.

These tests run the real router, recorder, mocap, motion, bridge and planner processes, then check
what the MCAP log shows (issues: foundation, TAMP loop, mocap, bridge).
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
import rerun as rr
import zenoh

from services.bus.config import BusOptions, build_config
from services.bus.session import parse_attachment
from services.kernel import messages as m
from services.kernel.ids import execute_request_of
from tests.integration.episode import REPO, Episode, LiveEpisode, rate_hz
from tests.paper import DEMO1_PLAN, texts
from tests.tiers import shipped

pytestmark = pytest.mark.integration

ON_DEMO1_WORKER = shipped("soup_demo1")
"""The demo1 fixture is per pytest process, and the determinism test reads it with the shipped soup_demo1:
the tests that read it run on the worker that holds that episode."""


class Probe:
    """An independent Zenoh subscriber on tamp/** connected to the episode's router."""

    def __init__(self, endpoint: str) -> None:
        self.seen: set[tuple[str, str, int]] = set()
        self.unlabelled = 0
        self._lock = threading.Lock()
        self.session = zenoh.open(build_config(BusOptions(connect=[endpoint])))
        self.sub = self.session.declare_subscriber("tamp/**", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        label = parse_attachment(sample.attachment.to_bytes() if sample.attachment is not None else None)
        with self._lock:
            if label is None:
                self.unlabelled += 1
            else:
                self.seen.add((str(sample.key_expr), label[0], label[1]))

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


@pytest.fixture(scope="module")
def demo1(tmp_path_factory) -> tuple[Episode, Probe, list[int]]:
    """Demo 1 run once with an independent subscriber watching the bus; shared by the tests below.

    The subscriber connects as soon as the launcher says the router is up, before the first service
    starts; anything it hears must be in the log.
    """
    log = tmp_path_factory.mktemp("demo1") / "L.mcap"
    live = LiveEpisode("soup_demo1", log)
    try:
        live.wait_for(lambda: any(line.startswith("tamp up: router up") for line in live.lines), "the router")
        probe = Probe(live.endpoint)
        episode = live.finish()
    finally:
        live.close()
    probe.close()
    pids = [int(pid) for name, pid in re.findall(r"tamp up: (\w+) up \(pid (\d+)\)", episode.out) if name != "router"]
    return episode, probe, pids


@ON_DEMO1_WORKER
def test_demo1_reaches_the_goal_with_the_papers_plan(demo1) -> None:
    episode, _, pids = demo1
    assert episode.code == 0, episode.why()
    assert len(set(pids)) == 5, f"recorder, mocap, motion, bridge, planner as separate processes: {pids}"
    plans = episode.of(m.PLAN)
    assert [texts(p.steps) for p in plans] == [DEMO1_PLAN]
    final = episode.of(m.EPISODE_STATUS)[-1]
    assert final.state == "succeeded" and final.goal_holds


@ON_DEMO1_WORKER
def test_independent_subscriber_sees_nothing_the_log_lacks(demo1) -> None:
    episode, probe, _ = demo1
    assert probe.unlabelled == 0, "every message carries its sender/seq attachment"
    assert len(probe.seen) > 10_000
    missing = probe.seen - episode.keys
    assert not missing, sorted(missing)[:10]


@ON_DEMO1_WORKER
def test_every_channel_has_a_schema_and_no_sequence_gaps(demo1) -> None:
    episode, _, _ = demo1
    channels = episode.channels()
    assert channels
    for topic, name, data in channels:
        assert name and data, f"channel {topic} has an empty schema"
    meta = episode.metadata()["tamp.recorder"]
    assert int(meta["gaps"]) == 0
    assert int(meta["messages"]) == len(episode.keys)


@ON_DEMO1_WORKER
def test_log_shows_every_exchange_of_the_loop(demo1) -> None:
    episode, _, _ = demo1
    requests = {r.request_id for r in episode.of(m.MOTION_REQUEST)}
    replies = {r.request_id for r in episode.of(m.MOTION_REPLY)}
    assert requests and requests == replies
    modes = {r.mode for r in episode.of(m.MOTION_REQUEST)}
    assert modes == {"simulate", "execute"}
    commands = [c for c in episode.of(m.ROBOT_COMMAND) if c.kind != "stop"]
    assert texts(c.step for c in commands) == DEMO1_PLAN
    outcome = {f.command_id: f.status for f in episode.of(m.ROBOT_FEEDBACK) if f.status != "accepted"}
    assert all(outcome[c.command_id] == "succeeded" for c in commands)
    assert episode.of(m.SCENE) and episode.of(m.TASK)


@ON_DEMO1_WORKER
def test_rates_of_the_time_base(demo1) -> None:
    """Mocap frames at 240 Hz of sim time, robot state at the bridge's 50 Hz, world state only on change."""
    episode, _, _ = demo1
    frames = episode.of(m.MOCAP_FRAME)
    assert rate_hz(episode.stamps[m.MOCAP_FRAME.key]) == pytest.approx(240, rel=0.02)
    bodies = {b.name for b in frames[len(frames) // 2].bodies}
    assert {"stretch", "ladle", "pot", "bowl"} <= bodies
    assert rate_hz(episode.stamps[m.ROBOT_STATE.key]) == pytest.approx(50, rel=0.02)
    gaps = [b - a for a, b in zip(episode.stamps[m.ROBOT_STATE.key], episode.stamps[m.ROBOT_STATE.key][1:],
                                  strict=False)]
    assert max(gaps) <= 25_000_000, "robot state throughout the episode, no holes"
    worlds = episode.of(m.WORLD_STATE)
    assert 0 < len(worlds) < len(frames) / 10
    revisions = [w.revision for w in worlds]
    assert revisions == sorted(revisions)


@ON_DEMO1_WORKER
def test_rerun_converts_the_log_into_transforms_of_robot_and_objects(demo1, tmp_path) -> None:
    episode, _, _ = demo1
    rrd = tmp_path / "x.rrd"
    subprocess.run([str(Path(sys.executable).parent / "rerun"), "mcap", "convert", str(episode.log), "-o", str(rrd)],
                   check=True, capture_output=True, timeout=120)
    children: set[str] = set()
    translations = 0
    for chunk in rr.chunk.RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("Transform3D:child_frame"):
                for row in batch.column(name).to_pylist():
                    children.update(row or [])
            if name.endswith("Transform3D:translation"):
                translations += sum(len(r or []) for r in batch.column(name).to_pylist())
    objects = {o.name for o in episode.of(m.SCENE)[0].scene.objects}
    assert {"stretch"} | objects <= children
    assert translations > 1000


@ON_DEMO1_WORKER
def test_replay_verify_passes_on_the_fresh_log(demo1) -> None:
    episode, _, _ = demo1
    proc = subprocess.run([sys.executable, "-m", "services.cli", "replay", str(episode.log), "--verify"],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "different 0" in proc.stdout + proc.stderr


@ON_DEMO1_WORKER
def test_two_runs_of_a_scene_give_identical_outputs(demo1, shipped_episode: Callable[[str], Episode]) -> None:
    """Planner and motion outputs depend only on inputs and seeds (what --verify relies on).

    The same inputs must give the same outputs in both runs: every motion request asked in both
    gets the same reply, and the first plan (from the same initial world) and its commands are equal.
    A run may see an extra world change on a loaded machine (then it asks other questions); those
    outputs have no twin to compare and are checked by --verify instead.
    """
    first, _, _ = demo1
    second = shipped_episode("soup_demo1")
    assert second.code == 0, second.why()

    def replies(ep: Episode) -> dict[bytes, bytes]:
        return {m.encode(_without_header(r.request)): m.encode(_without_header(r)) for r in ep.of(m.MOTION_REPLY)}

    a, b = replies(first), replies(second)
    common = a.keys() & b.keys()
    # at least the first plan's checks, asked from the same initial world in both runs
    assert len(common) >= len(DEMO1_PLAN), (len(common), len(a), len(b))
    assert all(a[k] == b[k] for k in common)
    plan_a, plan_b = (_without_header(ep.of(m.PLAN)[0]) for ep in (first, second))
    # world_revision names which world-state message the plan was made from: a counter of mocap's
    # publications, which depends on when mocap settled relative to the planner's start (CI saw 2 and 1 for
    # the same initial world). The world's content is compared through the PDDL facts and the motions.
    plan_a.world_revision = plan_b.world_revision = 0
    assert m.encode(plan_a) == m.encode(plan_b)

    def commands(ep: Episode) -> dict[str, bytes]:
        return {c.command_id: m.encode(_without_header(c)) for c in ep.of(m.ROBOT_COMMAND) if "/p0/" in c.command_id}

    ca, cb = commands(first), commands(second)
    differ = sorted(k for k in ca.keys() & cb.keys() if ca[k] != cb[k])
    assert ca and not differ, f"commands {differ} differ; the world each was planned from:\n" + "\n".join(
        _world_difference(first, second, execute_request_of(k) or k) for k in differ)


def _world_difference(first: Episode, second: Episode, request_id: str) -> str:
    """What differs between the two runs' worlds of one execute request (field by field), for the message."""
    def world(ep: Episode) -> m.MotionWorld | None:
        return next((r.world for r in ep.of(m.MOTION_REQUEST) if r.request_id == request_id), None)

    a, b = world(first), world(second)
    if a is None or b is None:
        return f"  {request_id}: asked in one run only"
    return "\n".join(f"  {request_id} world.{name}: {getattr(a, name)!r} | {getattr(b, name)!r}"
                     for name in a.__struct_fields__ if getattr(a, name) != getattr(b, name)) or f"  {request_id}: same"


def _without_header(msg):
    """The output without transport stamps (its own header and that of an echoed request)."""
    msg.header = m.Header(sender="", seq=0, stamp_ns=0)
    if getattr(msg, "request", None) is not None:
        msg.request.header = m.Header(sender="", seq=0, stamp_ns=0)
    return msg


@pytest.mark.parametrize(("scene", "tool", "steps"), [
    pytest.param("soup_demo2", "ladle", 5, marks=shipped("soup_demo2")),
    pytest.param("soup_demo3", "cup", 7, marks=shipped("soup_demo3"))])
def test_demos_2_and_3_reach_the_goal(shipped_episode: Callable[[str], Episode], scene: str, tool: str,
                                      steps: int) -> None:
    episode = shipped_episode(scene)
    assert episode.code == 0, episode.why()
    plan = episode.of(m.PLAN)[-1]
    assert len(plan.steps) == steps and all(tool in s.objects for s in plan.steps)
    if scene == "soup_demo3":
        # nothing in the scene says the ladle is out of reach: the feasibility loop finds it
        first = plan.iterations[0]
        assert not first.feasible and "ladle" in first.plan[0].objects
        assert first.constraint == ["banned_reach", "ladle", "loc1"]  # the default mode's ban (paper's: planner tests)

"""Soak: 60 s of simulated time of 240 Hz mocap frames of 30 bodies, and the recorder keeps every one.

Real processes over Zenoh (router, `tamp record`, `tamp mocap`, `tamp bridge --speed 4` with the
robot idle), driven by the soak harness of benchmarks/bench_soak.py so the test and the benchmark
run the same thing. Only counts and behaviour are asserted, never timings: how fast mocap keeps up
is the benchmark's business (`tamp bench --only soak`). Also: the 30-body scene still plans and runs
demo 1.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from services.bench import load_benchmark
from services.kernel.scene_loader import load_scene
from tests.integration.episode import Episode
from tests.netutil import free_port
from tests.paper import DEMO1_PLAN
from tests.tiers import shipped

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "scenes" / "clutter30.json"
SOAK_SIM_S = 60.0
RATE_HZ = 240
BODIES = 30

pytestmark = pytest.mark.integration


def test_clutter30_is_demo1_with_30_bodies_in_every_frame() -> None:
    scene = load_scene(str(SCENE))
    demo1 = load_scene(str(REPO / "scenes" / "soup_demo1.json"))
    names = [o.name for o in scene.objects]
    assert len(names) == len(set(names)) == BODIES - 1, "29 objects + the robot make 30 mocap bodies"
    assert set(o.name for o in demo1.objects) <= set(names)
    extra = [o for o in scene.objects if o.name not in {d.name for d in demo1.objects}]
    assert all(o.shape == "box" and not o.affordances for o in extra), "the clutter is plain boxes"
    assert scene.task == demo1.task


def test_clutter30_plans_demo1_with_the_same_motions() -> None:
    """The boxes are out of every path and reach: `tamp plan` gives demo 1's plan, motion for motion."""

    def plan(scene: Path) -> dict:
        done = subprocess.run([sys.executable, "-m", "services.cli", "plan", str(scene), "--json"], cwd=REPO,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads(done.stdout)

    clutter, demo1 = plan(SCENE), plan(REPO / "scenes" / "soup_demo1.json")
    assert clutter["status"] == "solved" and clutter["plan"] == DEMO1_PLAN
    assert clutter["motions"] == demo1["motions"]


def test_soak_recorder_keeps_every_frame(tmp_path: Path) -> None:
    soak = load_benchmark("soak")
    result = soak.run_soak(tmp_path / "soak.mcap", sim_s=SOAK_SIM_S, speed=soak.SOAK_SPEED, port=free_port())
    assert all(code == 0 for code in result.exit_codes.values()), result.exit_codes

    # what mocap published: its header sequence numbers from 0, seen by the probe without a gap
    assert result.probe_first_seq == 0
    assert result.probe_count == result.published
    # the recorder's file holds exactly those: first..last contiguous, none missing, none extra
    assert result.logged == result.published
    assert (result.logged_first_seq, result.logged_last_seq) == (0, result.published - 1)
    assert result.logged_seqs_contiguous

    # 60 s of the 240 Hz grid, every grid point once, each frame with all 30 bodies
    assert result.span_s >= SOAK_SIM_S - 1 / RATE_HZ
    assert result.logged >= 14_000
    assert result.logged == round(result.span_s * RATE_HZ) + 1
    assert result.frame_numbers_contiguous
    assert result.bodies_per_frame == {BODIES: result.logged}
    assert result.body_names == sorted([o.name for o in load_scene(str(SCENE)).objects] + ["stretch"])

    # and the recorder itself says it lost nothing
    meta = result.metadata
    assert meta["gaps"] == "0" and meta["gaps_by_channel"] == "{}", meta
    assert all(v == "0" for k, v in meta.items() if k.startswith("dropped_") and k != "dropped_by_key"), meta
    assert meta["dropped_by_key"] == "{}", meta
    assert int(meta["messages"]) == result.messages_logged


@shipped("clutter30")
def test_clutter30_episode_reaches_the_goal(shipped_episode: Callable[[str], Episode]) -> None:
    episode = shipped_episode("clutter30")
    assert episode.code == 0, episode.out[-3000:]
    assert "goal holds" in episode.out

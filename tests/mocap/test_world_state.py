"""The world-state estimator: geometric facts, change detection, events, publication rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.kernel import messages as m
from services.kernel.pose import quat_from_yaw, scene_pose
from services.mocap.frames import ContentsObservation
from services.mocap.world_state import NS_PER_S, Thresholds
from tests.mocap.helpers import MS, estimator, robot_state, run_frames, scene_frame
from tests.mocap.scenes import LADLE_IN_POT, POT_XY, TABLE_Z, demo1, demo2


def kinds(events: list[m.WorldEvent]) -> list[tuple[str, str]]:
    return [(e.kind, e.object) for e in events]


def test_demo2_ladle_inside_pot_has_liquid():
    scene = demo2()
    est = estimator(scene)
    update = est.on_frame(scene_frame(scene, 0))
    assert update.state is not None
    facts = update.state.facts
    assert "inside(ladle,pot)" in facts
    assert "has_liquid(pot)" in facts
    assert "has_liquid(ladle)" in facts
    assert "has_liquid(bowl)" not in facts
    assert "inside(ladle,bowl)" not in facts


def test_demo1_ladle_outside_pot_has_nothing():
    scene = demo1()
    facts = estimator(scene).on_frame(scene_frame(scene, 0)).state.facts
    assert "has_liquid(pot)" in facts
    assert "has_liquid(ladle)" not in facts
    assert not [f for f in facts if f.startswith("inside(")]


def test_ladle_dipped_then_lifted_keeps_liquid_and_events_name_the_facts():
    scene = demo1()
    est = estimator(scene)
    est.on_frame(scene_frame(scene, 0))
    dipped = est.on_frame(scene_frame(scene, 10 * MS, 1, moved={"ladle": LADLE_IN_POT}))
    assert ("fact_added", "ladle") in kinds(dipped.events)
    details = {e.detail for e in dipped.events if e.kind == "fact_added"}
    assert details == {"inside(ladle,pot)", "has_liquid(ladle)"}
    above = (POT_XY[0], POT_XY[1], TABLE_Z + 0.6)
    lifted = est.on_frame(scene_frame(scene, 20 * MS, 2, moved={"ladle": above}))
    removed = {e.detail for e in lifted.events if e.kind == "fact_removed"}
    assert removed == {"inside(ladle,pot)"}
    assert "has_liquid(ladle)" in lifted.state.facts


def test_tool_tip_counts_not_the_origin():
    """Only the ladle's tip (obj_pose + EE, +0.12 m along x) dips into the pot: inside still holds."""
    scene = demo1()
    est = estimator(scene)
    rim_x = POT_XY[0] - 0.20
    # origin 5 cm outside the pot's -x wall, tip 7 cm inside it
    outside = (rim_x - 0.05, POT_XY[1], TABLE_Z + 0.1)
    facts = est.on_frame(scene_frame(scene, 0, moved={"ladle": outside})).state.facts
    assert "inside(ladle,pot)" in facts
    # rotated 180 deg about z the tip points away from the pot: not inside
    est2 = estimator(scene)
    frame = scene_frame(scene, 0, moved={"ladle": outside})
    for b in frame.bodies:
        if b.name == "ladle":
            b.pose.orientation = (0.0, 0.0, 1.0, 0.0)
    assert "inside(ladle,pot)" not in est2.on_frame(frame).state.facts


def test_contents_observation_overrides_geometry():
    scene = demo2()
    est = estimator(scene)
    est.on_frame(scene_frame(scene, 0))
    seen = ContentsObservation(stamp_ns=5 * MS, has={"pot": [], "ladle": [], "bowl": ["liquid"]},
                               present={"pot": True, "ladle": True, "bowl": True})
    update = est.on_contents(seen)
    facts = update.state.facts
    assert "has_liquid(bowl)" in facts
    assert "has_liquid(ladle)" not in facts and "has_liquid(pot)" not in facts
    assert "inside(ladle,pot)" in facts  # geometry still holds


def test_held_gives_gripped_and_carrying_and_tip_robot_at():
    scene = demo1()
    est = estimator(scene)
    est.on_frame(scene_frame(scene, 0))
    update = est.on_robot_state(robot_state(4 * MS, held="ladle", held_loc=1))
    assert {"gripped(ladle)", "is_robot_carrying"} <= set(update.state.facts)
    assert update.state.held == "ladle" and update.state.held_loc == 1
    # carry the ladle so its tip (grasp -0.12 + EE 0.24 = +0.12 m) is at the bowl's manipulation point
    bowl = scene.object("bowl").pose.position
    ladle_at = (bowl[0] - 0.12, bowl[1], bowl[2])
    update = est.on_frame(scene_frame(scene, 8 * MS, 1, moved={"ladle": ladle_at}))
    assert "robot_at(bowl,loc1)" in update.state.facts
    assert not any(e.kind == "moved" for e in update.events)  # the robot moved it: no surprise
    update = est.on_robot_state(robot_state(12 * MS))
    assert "gripped(ladle)" not in update.state.facts and "is_robot_carrying" not in update.state.facts


def test_a_mocap_started_mid_episode_publishes_nothing_before_its_first_frame():
    """Restarted while the robot holds the ladle, mocap hears the robot state first: publishing then would put
    the ladle back where the scene file has it (the executive replanned from that, issue 21). The first frame
    publishes, with the ladle where it is."""
    scene = demo1()
    est = estimator(scene)
    early = est.on_robot_state(robot_state(4 * MS, held="ladle", held_loc=1))
    assert early.state is None and early.events == []
    update = est.on_frame(scene_frame(scene, 8 * MS, moved={"ladle": LADLE_IN_POT}))
    assert update.state is not None and update.state.held == "ladle"
    assert next(o.pose.position for o in update.state.objects if o.name == "ladle") == pytest.approx(LADLE_IN_POT)


def test_gripper_point_gives_robot_at_manipulation_location():
    scene = demo1()
    ladle = scene.object("ladle")
    loc2_point = np.asarray(ladle.pose.position) + np.asarray(ladle.affordances[1].manipulation.obj_pose)
    est = estimator(scene, gripper=lambda base, arm: loc2_point + np.array([0.0, 0.0, 0.01]))
    facts = est.on_frame(scene_frame(scene, 0)).state.facts
    assert "robot_at(ladle,loc2)" in facts
    assert "robot_at(ladle,loc1)" not in facts  # loc1 is 12 cm away, beyond the 5 cm tolerance


def test_short_dropout_is_not_an_event_long_one_is_lost_then_found():
    scene = demo1()
    est = estimator(scene)
    _, events = run_frames(est, scene, 0, 10)
    # 0.2 s without the bowl: under the 0.5 s timeout
    _, events = run_frames(est, scene, 40 * MS, 50, missing=("bowl",))
    assert not [e for e in events if e.object == "bowl"]
    _, events = run_frames(est, scene, 240 * MS, 10)
    assert not [e for e in events if e.object == "bowl"]
    # now 0.8 s untracked (reported but not valid): lost once, then found once
    states, events = run_frames(est, scene, 280 * MS, 200, untracked=("bowl",))
    assert kinds(events).count(("lost", "bowl")) == 1
    assert any(not o.tracked for o in states[-1].objects if o.name == "bowl")
    states, events = run_frames(est, scene, 1080 * MS, 5)
    assert kinds(events).count(("found", "bowl")) == 1
    assert all(o.tracked for o in states[0].objects)


def test_moved_beyond_threshold_while_not_held():
    scene = demo1()
    est = estimator(scene)
    est.on_frame(scene_frame(scene, 0))
    x, y, z = scene.object("bowl").pose.position
    small = est.on_frame(scene_frame(scene, 100 * MS, 1, moved={"bowl": (x + 0.03, y, z)}))
    assert not [e for e in small.events if e.kind == "moved"]
    assert small.state is not None  # 3 cm is over the 2 cm publish threshold though
    big = est.on_frame(scene_frame(scene, 200 * MS, 2, moved={"bowl": (x + 0.06, y, z)}))
    assert kinds(big.events) == [("moved", "bowl")]
    assert big.state.revision == small.state.revision + 1
    assert big.events[0].revision == big.state.revision


def test_published_only_on_change_and_at_steady_rate():
    scene = demo1()
    est = estimator(scene)
    rng = np.random.default_rng(3)
    states = []
    revisions = []
    # 3 s of still objects at 240 Hz with 1 mm noise
    for i in range(720):
        frame = scene_frame(scene, i * NS_PER_S // 240, i)
        for b in frame.bodies:
            b.pose.position = tuple(float(p + d) for p, d in zip(b.pose.position, rng.normal(0, 0.001, 3),
                                                             strict=True))
        update = est.on_frame(frame)
        if update.state is not None:
            states.append(update.stamp_ns)
            revisions.append(update.state.revision)
    # the first frame, then one per second of sim time; never a change
    assert len(states) == 3
    assert len(set(revisions)) == 1
    gaps = np.diff(states)
    assert all(g >= NS_PER_S for g in gaps)


def test_rotation_beyond_threshold_publishes():
    scene = demo1()
    est = estimator(scene, thresholds=Thresholds(min_period_ns=0))
    est.on_frame(scene_frame(scene, 0))
    frame = scene_frame(scene, 10 * MS, 1)
    for b in frame.bodies:
        if b.name == "bowl":
            b.pose.orientation = (0.0, 0.0, math.sin(math.radians(3)), math.cos(math.radians(3)))  # 6 deg
    assert est.on_frame(frame).state is not None
    frame = scene_frame(scene, 20 * MS, 2)
    for b in frame.bodies:
        if b.name == "bowl":
            b.pose.orientation = (0.0, 0.0, math.sin(math.radians(3.5)), math.cos(math.radians(3.5)))
    # only 1 deg from what was published: nothing new
    assert est.on_frame(frame).state is None


def test_removed_from_truth_drops_object_and_its_facts():
    scene = demo2()
    est = estimator(scene)
    est.on_frame(scene_frame(scene, 0))
    update = est.on_contents(ContentsObservation(stamp_ns=5 * MS, has={"pot": ["liquid"]},
                                                 present={"pot": True, "ladle": False, "bowl": True}))
    assert ("removed", "ladle") in kinds(update.events)
    assert "ladle" not in [o.name for o in update.state.objects]
    assert not [f for f in update.state.facts if "ladle" in f]
    again = est.on_contents(ContentsObservation(stamp_ns=9 * MS, present={"ladle": True}))
    assert ("found", "ladle") in kinds(again.events)


def test_shipped_demo2_scene_file_gives_ladle_liquid():
    from pathlib import Path

    from services.kernel.scene_loader import load_scene

    scene = load_scene(Path(__file__).parents[2] / "scenes" / "soup_demo2.json")
    facts = estimator(scene).on_frame(scene_frame(scene, 0)).state.facts
    assert {"inside(ladle,pot)", "has_liquid(ladle)", "has_liquid(pot)"} <= set(facts)
    assert "has_liquid(bowl)" not in facts


def test_robot_at_with_the_stretch_gripper_model():
    from services.kernel.stretch import gripper_position
    from services.mocap.world_state import WorldStateEstimator

    scene = demo1()
    est = WorldStateEstimator(scene)  # the default gripper: services.kernel.stretch
    state = robot_state(0)
    state.base = m.BaseState(x=0.3, y=0.9, theta=0.4)
    state.arm = m.ArmState(lift_m=0.8, extension_m=0.2)
    grip = gripper_position(state.base, 0.8, 0.2)
    ladle = scene.object("ladle")
    grasp = ladle.affordances[0].manipulation.obj_pose  # loc1, 12 cm behind the ladle's origin
    est.on_robot_state(state)
    origin = (float(grip[0] - grasp[0]), float(grip[1] - grasp[1]), float(grip[2] - grasp[2]))
    frame = scene_frame(scene, 4 * MS, moved={"ladle": origin})
    frame.bodies[0].pose = m.Pose(position=(0.3, 0.9, 0.0), orientation=quat_from_yaw(0.4))  # mocap agrees
    facts = est.on_frame(frame).state.facts
    assert "robot_at(ladle,loc1)" in facts
    assert "robot_at(ladle,loc2)" not in facts


def test_an_object_carried_away_by_hand_is_news_not_a_stream():
    scene = demo1()
    est = estimator(scene)
    est.on_frame(scene_frame(scene, 0))
    x, y, z = scene.object("bowl").pose.position
    events = []
    # someone carries the bowl 1 m along x at 1 m/s (240 Hz frames), then puts it down
    for i in range(1, 241):
        update = est.on_frame(scene_frame(scene, i * NS_PER_S // 240, i, moved={"bowl": (x + i / 240, y, z)}))
        events += [e for e in update.events if e.kind == "moved"]
    for i in range(241, 481):
        update = est.on_frame(scene_frame(scene, i * NS_PER_S // 240, i, moved={"bowl": (x + 1.0, y, z)}))
        events += [e for e in update.events if e.kind == "moved"]
    assert 2 <= len(events) <= 5  # every 0.25 s at most, not every 5 cm (that would be 20)
    final = est.state.objects[[o.name for o in est.state.objects].index("bowl")].pose.position
    assert final[0] == pytest.approx(x + 1.0)
    # the last event was raised with the bowl at rest: 3 cm more from there is no news
    nudge = est.on_frame(scene_frame(scene, 3 * NS_PER_S, 999, moved={"bowl": (x + 1.03, y, z)}))
    assert not [e for e in nudge.events if e.kind == "moved"]


def test_a_still_world_reuses_its_facts_and_a_change_is_seen_on_its_frame(monkeypatch):
    """Facts are geometry per frame at 240 Hz; while nothing they depend on changes they are reused."""
    from services.mocap import facts

    scene = demo1()
    est = estimator(scene)
    calls = []
    real = facts.inside_open_box
    monkeypatch.setattr(facts, "inside_open_box", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    run_frames(est, scene, 0, 240)
    assert calls == [], "a second of still frames recomputed the geometry"
    dipped = est.on_frame(scene_frame(scene, NS_PER_S, 240, moved={"ladle": LADLE_IN_POT}))
    assert "inside(ladle,pot)" in dipped.state.facts and "has_liquid(ladle)" in dipped.state.facts
    assert calls, "the ladle moved: its pairs were computed again"
    # contents seen by perception count at once too, though no pose moved
    seen = ContentsObservation(stamp_ns=NS_PER_S + MS, has={"pot": [], "ladle": [], "bowl": ["liquid"]},
                               present={"pot": True, "ladle": True, "bowl": True})
    assert "has_liquid(bowl)" in est.on_contents(seen).state.facts
    # and the robot taking the ladle (held, from the bridge's state) at once as well
    held = est.on_robot_state(robot_state(NS_PER_S + 2 * MS, held="ladle", held_loc=1))
    assert "gripped(ladle)" in held.state.facts


def test_nothing_is_published_before_the_first_frame():
    """A restarted mocap that hears the bridge (its robot state holding the ladle, the truth's contents)
    before any frame must not publish the scene file's poses as seen: the executive planned a dip from the
    ladle "on its table" (CI, tests/integration/test_faults.py [mocap] under load: the contents of the first
    truth sample came before the first frame, which needs two samples)."""
    scene = demo1()
    est = estimator(scene)
    early = est.on_robot_state(robot_state(5 * MS, held="ladle", held_loc=1))
    assert early.state is None and early.events == []
    contents = est.on_contents(ContentsObservation(stamp_ns=6 * MS, has={"pot": ["liquid"], "ladle": ["liquid"]},
                                                   present={"ladle": True}))
    assert contents.state is None and contents.events == []
    assert est.tick(8 * MS).state is None
    carried = (3.08, 1.997, 0.63)
    first = est.on_frame(scene_frame(scene, 10 * MS, 1, moved={"ladle": carried}))
    assert first.state is not None and first.state.held == "ladle"
    ladle = next(o for o in first.state.objects if o.name == "ladle")
    assert ladle.pose.position == pytest.approx(carried)


def test_the_kept_inside_pairs_are_the_kernels_for_any_sequence_of_poses():
    """InsideMemo reuses a pair's answer while both its poses are the same: over random sequences where
    a few bodies move at a time (and sometimes back to where they were), it answers c.inside_pairs."""
    import random

    from services.kernel import contents
    from services.mocap.facts import InsideMemo

    scene = demo1()
    memo = InsideMemo(scene, 0.01)
    rng = random.Random(7)
    poses = {o.name: scene_pose(o.pose) for o in scene.objects}
    names = sorted(poses)
    pot = poses["pot"].position
    spots = [LADLE_IN_POT, (pot[0] + 0.3, pot[1], pot[2]), poses["ladle"].position, (pot[0], pot[1], pot[2] + 0.1)]
    for _ in range(300):
        for name in rng.sample(names, rng.randint(1, 2)):
            x, y, z = rng.choice(spots)
            poses[name] = m.Pose(position=(x + rng.choice((0.0, 0.05)), y, z), orientation=poses[name].orientation)
        assert memo(poses) == contents.inside_pairs(scene, poses, 0.01)

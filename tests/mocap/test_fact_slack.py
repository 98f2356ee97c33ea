"""The facts' slack: skipping the geometry while the robot moves must never change a fact.

The estimator keeps the facts of its last computation while only the base, the arm and the held tool
moved, and less than their distance to any fact's boundary (services.mocap.facts.FactSlack). These tests
drive the robot and the held ladle back and forth across those boundaries in small steps and compare, frame
by frame, with a twin estimator that computes every fact from scratch.
"""

from __future__ import annotations

import math
import random

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from services.kernel import messages as m
from services.kernel.contents import manipulation_point
from services.kernel.pose import quat_from_rpy, quat_from_yaw, scene_pose, transform_point
from services.kernel.stretch import gripper_position
from services.mocap import facts as f
from services.mocap.frames import Frame
from services.mocap.world_state import WorldStateEstimator
from tests.mocap.helpers import MS, body, robot_state
from tests.mocap.scenes import LADLE_IN_POT, demo1
from tests.tiers import examples


def _twins(scene):
    est, ref = WorldStateEstimator(scene), WorldStateEstimator(scene)
    ref._new_slack = lambda *args, **kwargs: None  # the reference computes every fact from scratch
    return est, ref


def _quat(yaw: float, tilt: float) -> tuple[float, float, float, float]:
    """A tilt about x, then a yaw (so the rotation bound sees rotations off the vertical axis too)."""
    return quat_from_rpy(tilt, 0.0, yaw)


def _walk(rng: random.Random, waypoints: list, steps: int, step_m: float):
    """Points along straight legs from the first waypoint to others picked at random, ``step_m`` apart with
    jitter (the first is on a boundary's inside, so the first leg out crosses one)."""
    here = np.asarray(waypoints[0], float)
    out = []
    while len(out) < steps:
        there = np.asarray(rng.choice(waypoints), float) + rng.uniform(-0.02, 0.02)
        legs = max(1, int(np.linalg.norm(there - here) / step_m))
        out += [here + (there - here) * (k + rng.random() * 0.5) / legs for k in range(legs)]
        here = there
    return out[:steps]


def _compare(est, ref, inputs) -> int:
    """Feed both estimators the same inputs; returns how many distinct fact sets were seen."""
    seen = set()
    for item in inputs:
        if isinstance(item, m.RobotState):
            got, want = est.on_robot_state(item), ref.on_robot_state(item)
        else:
            got, want = est.on_frame(item), ref.on_frame(item)
        assert est.facts == ref.facts, f"at {item}"
        assert [(e.kind, e.object, e.detail) for e in got.events] == [(e.kind, e.object, e.detail) for e in want.events]
        seen.add(tuple(est.facts))
    return len(seen)


def _frame(scene, stamp_ns: int, base: m.BaseState, ladle: m.Pose | None = None) -> Frame:
    bodies = [body("stretch", (base.x, base.y, 0.0), quat_from_yaw(base.theta))]
    for obj in scene.objects:
        pose = ladle if obj.name == "ladle" and ladle is not None else scene_pose(obj.pose)
        bodies.append(body(obj.name, pose.position, pose.orientation))
    return Frame(stamp_ns=stamp_ns, number=stamp_ns // (4 * MS), bodies=bodies)


@settings(max_examples=examples(8), deadline=None)
@given(st.integers(0, 2**31))
def test_a_held_ladle_dipped_in_and_out_and_brought_to_points_has_the_facts_computed_from_scratch(seed):
    rng = random.Random(seed)
    scene = demo1()
    est, ref = _twins(scene)
    ladle = scene.object("ladle")
    tip_local = np.asarray(ladle.affordances[0].manipulation.obj_pose) + ladle.affordances[0].manipulation.EE
    others = [manipulation_point(scene_pose(o.pose), a) for o in scene.objects if o.name != "ladle"
              for a in o.affordances]
    # where the ladle's origin puts its loc1 tip on another object's manipulation point, or in the pot
    waypoints = [p - tip_local for p in others] + [np.asarray(LADLE_IN_POT), np.asarray(LADLE_IN_POT) + (0, 0, 0.3),
                                                    np.asarray(LADLE_IN_POT) + (0.25, 0.0, 0.1)]
    base = m.BaseState(x=0.2, y=0.3, theta=0.1)
    inputs: list = []
    yaw, tilt = 0.0, 0.0
    for i, position in enumerate(_walk(rng, waypoints, 400, step_m=rng.choice((0.002, 0.01, 0.04)))):
        stamp = (i + 1) * 4 * MS
        if i % 5 == 0:
            state = robot_state(stamp, held="ladle", held_loc=1)
            state.base = base
            inputs.append(state)
        yaw += rng.uniform(-0.05, 0.05)
        tilt = max(-0.6, min(0.6, tilt + rng.uniform(-0.05, 0.05)))
        inputs.append(_frame(scene, stamp, base, m.Pose(position=tuple(position), orientation=_quat(yaw, tilt))))
    assert _compare(est, ref, inputs) >= 2  # the walk did cross a boundary


@settings(max_examples=examples(8), deadline=None)
@given(st.integers(0, 2**31))
def test_a_gripper_driven_and_stretched_past_manipulation_points_has_the_facts_computed_from_scratch(seed):
    rng = random.Random(seed)
    scene = demo1()
    est, ref = _twins(scene)
    points = [manipulation_point(scene_pose(o.pose), a) for o in scene.objects for a in o.affordances]
    inputs: list = []
    theta, lift, ext = 0.3, 0.5, 0.1
    for i, target in enumerate(_walk(rng, points + [p + (0.0, 0.08, 0.0) for p in points], 400,
                                     step_m=rng.choice((0.003, 0.015)))):
        stamp = (i + 1) * 4 * MS
        theta += rng.uniform(-0.03, 0.03)
        lift = min(1.1, max(0.2, lift + rng.uniform(-0.01, 0.01)))
        ext = min(0.5, max(0.0, ext + rng.uniform(-0.01, 0.01)))
        # the base where this lift and extension put the gripper on the target
        g = gripper_position(m.BaseState(x=0.0, y=0.0, theta=theta), lift, ext)
        base = m.BaseState(x=float(target[0] - g[0]), y=float(target[1] - g[1]), theta=theta)
        state = robot_state(stamp)
        state.base, state.arm = base, m.ArmState(lift_m=lift + float(target[2] - g[2]), extension_m=ext)
        inputs += [state, _frame(scene, stamp, base)]
    assert _compare(est, ref, inputs) >= 2


@settings(max_examples=examples(200))
@given(st.tuples(*[st.floats(-1, 1)] * 3), st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5),
       st.tuples(*[st.floats(-1, 1)] * 3), st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5),
       st.tuples(*[st.floats(-0.5, 0.5)] * 3))
def test_no_point_of_a_body_moves_farther_than_the_rigid_motion_bound(p0, yaw0, tilt0, p1, yaw1, tilt1, local):
    before = m.Pose(position=p0, orientation=_quat(yaw0, tilt0))
    after = m.Pose(position=p1, orientation=_quat(yaw1, tilt1))
    reach = float(np.linalg.norm(local))
    moved = float(np.linalg.norm(transform_point(after, local) - transform_point(before, local)))
    assert moved <= f.rigid_motion_bound(before, after, reach) + 1e-9

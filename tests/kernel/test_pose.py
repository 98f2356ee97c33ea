"""kernel/pose.py's float arithmetic gives scipy's results bit for bit (the module docstring says why it has its own).

Each function is compared with what scipy's Rotation gives for the same input, with ``==`` on
the floats and on their signs (so -0.0 and 0.0 differ): the mocap stream, the world state
and every log must not change by a rounding when the arithmetic moved out of scipy.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from services.kernel import messages as m
from services.kernel import pose as p
from tests.tiers import examples

component = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(component, component, component, component).filter(lambda q: sum(x * x for x in q) > 1e-6)
coordinate = st.floats(-5.0, 5.0, allow_nan=False)
points = st.tuples(coordinate, coordinate, coordinate)
angles = st.floats(-10.0, 10.0, allow_nan=False)


def same(a, b) -> bool:
    """Equal floats with equal signs, element by element."""
    a, b = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
    return a.shape == b.shape and bool(np.all(a == b)) and bool(np.all(np.signbit(a) == np.signbit(b)))


def scipy_canonical(rotation: Rotation) -> tuple[float, ...]:
    return tuple(float(v) for v in rotation.as_quat(canonical=True))


@settings(max_examples=examples(400), deadline=None)
@given(quats, points)
def test_transform_point_and_to_local_are_scipys(q, point):
    pose = m.Pose(position=(0.3, -1.2, 0.6), orientation=q)
    rotation = Rotation.from_quat(q)
    assert same(p.transform_point(pose, point), rotation.apply(np.asarray(point)) + np.asarray(pose.position))
    offset = np.asarray(point) - np.asarray(pose.position)
    assert same(p.to_local(pose, point), rotation.inv().apply(offset))


@settings(max_examples=examples(400), deadline=None)
@given(quats)
@example((1.0, -0.0, -0.0, 0.5))  # CI, 2026-12-18: yaw_of gave -0.0, scipy 0.0
def test_matrix_yaw_of_and_canonical_form_are_scipys(q):
    rotation = Rotation.from_quat(q)
    assert same(p.rotation_matrix(q), rotation.as_matrix())
    x_axis = rotation.apply((1.0, 0.0, 0.0))
    assert same(p.yaw_of(q), math.atan2(float(x_axis[1]), float(x_axis[0])))
    assert same(p._canonical(p._unit(q)), scipy_canonical(rotation))


@settings(max_examples=examples(400), deadline=None)
@given(angles)
def test_yaw_quaternion_and_matrix_are_scipys(yaw):
    rotation = Rotation.from_euler("z", yaw)
    assert same(p.quat_from_yaw(yaw), scipy_canonical(rotation))
    assert same(p.yaw_matrix(yaw), rotation.as_matrix())


@settings(max_examples=examples(400), deadline=None)
@given(quats, quats, st.floats(0.0, 1.0), st.sampled_from([None, 1e-2, 1e-6, 1e-9]))
def test_slerp_and_angle_between_are_scipys(q1, q2, alpha, nearby):
    if nearby is not None:  # close orientations: the small-angle branches of the rotation vector
        q2 = tuple(a + nearby * b for a, b in zip(q1, q2, strict=True))
    slerp = Slerp([0.0, 1.0], Rotation.from_quat([q1, q2]))
    assert same(p._slerp(q1, q2, alpha), scipy_canonical(slerp(alpha)))
    angle = float((Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude())
    assert same(p.angle_between(q1, q2), angle)


@settings(max_examples=examples(400), deadline=None)
@given(quats, angles)
def test_frame_pose_is_scipys_for_rotation_products(q, yaw):
    R = Rotation.from_quat(q).as_matrix() @ Rotation.from_euler("z", yaw).as_matrix()
    frame = p.Frame(R, np.array([1.0, 2.0, 3.0]))
    assert same(frame.pose().orientation, scipy_canonical(Rotation.from_matrix(R)))
    assert frame.pose() == frame.pose()  # the second comes from the frame's cache


@settings(max_examples=examples(400), deadline=None)
@given(angles, quats, points, quats)
def test_quat_rotation_is_scipys_rotation_for_what_the_sim_state_does_with_it(yaw, q, point, q2):
    """Each operation, and the planner's carry of a held object (services.planner.sim_state): the gripper's
    frame inverted onto the object's pose when gripped, composed back at the next arm pose."""
    ours, theirs = p.QuatRotation.from_yaw(yaw), Rotation.from_euler("z", yaw)
    assert same(ours.as_quat(), theirs.as_quat())
    assert same(p.QuatRotation.from_quat(q).as_quat(), Rotation.from_quat(q).as_quat())
    assert same(ours.inv().apply(point), theirs.inv().apply(np.asarray(point)))
    assert same(ours.apply(point), theirs.apply(np.asarray(point)))
    held = ours.inv() * p.QuatRotation.from_quat(q)
    held_scipy = theirs.inv() * Rotation.from_quat(q)
    assert same(held.as_quat(), held_scipy.as_quat())
    later, later_scipy = p.QuatRotation.from_quat(q2), Rotation.from_quat(q2)
    assert same((later * p.QuatRotation.from_quat(held.as_quat())).as_quat(),
                (later_scipy * Rotation.from_quat(held_scipy.as_quat())).as_quat())


def test_a_matrix_scipy_must_orthogonalise_goes_to_scipy():
    R = np.eye(3) * 1.001  # 0.1 % off: scipy finds the nearest rotation, the identity
    assert p._quat_of_matrix(R) is None
    assert same(p.Frame(R, np.zeros(3)).pose().orientation, scipy_canonical(Rotation.from_matrix(R)))


def test_interpolate_pose_between_equal_orientations_moves_only_the_position():
    a = m.Pose(position=(0.0, 0.0, 0.0), orientation=p.quat_from_yaw(0.4))
    b = m.Pose(position=(1.0, 0.0, 0.0), orientation=a.orientation)
    assert p.interpolate_pose(a, b, 0.25) == m.Pose(position=(0.25, 0.0, 0.0), orientation=a.orientation)


special_angles = st.one_of(angles, st.sampled_from([0.0, -0.0, math.pi / 2, -math.pi / 2, math.pi, -math.pi]),
                           st.floats(-1e-3, 1e-3, allow_nan=False))


@settings(max_examples=examples(1000), deadline=None)
@given(special_angles, special_angles, special_angles)
def test_roll_pitch_yaw_quaternion_and_matrix_are_scipys(roll, pitch, yaw):
    rotation = Rotation.from_euler("xyz", (roll, pitch, yaw))
    assert same(p.quat_from_rpy(roll, pitch, yaw), scipy_canonical(rotation))
    assert same(p.rpy_matrix(roll, pitch, yaw), rotation.as_matrix())


def test_loading_a_scene_and_the_per_frame_functions_do_not_import_scipy():
    """scipy costs every process start-up time; only the Y-up conversion and odd matrices need it."""
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    code = ("import sys; from services.kernel.scene_loader import load_scene; from services.kernel import pose; "
            "from services.kernel import messages as m; s = load_scene('scenes/soup_demo1.json'); "
            "[pose.scene_pose(o.pose) for o in s.objects]; "
            "a = m.Pose(position=(0.0, 0.0, 0.0), orientation=pose.quat_from_yaw(0.3)); "
            "pose.interpolate_pose(a, m.Pose(position=(1.0, 0.0, 0.0)), 0.5); pose.transform_point(a, (1, 2, 3)); "
            "print('scipy.spatial' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=repo)
    assert out.stdout.strip() == "False"


def test_a_zero_or_nan_quaternion_is_refused_like_scipy_refuses_it():
    import pytest

    for q in [(0.0, 0.0, 0.0, 0.0), (1e-170, 0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0, 1.0)]:
        with pytest.raises(ValueError):
            Rotation.from_quat(q)
        with pytest.raises(ValueError):
            p.rotation_matrix(q)
    inf = (float("inf"), 0.0, 0.0, 1.0)  # scipy takes it (and makes NaN of it): so does this
    assert same(np.isnan(p._unit(inf)), np.isnan(Rotation.from_quat(inf).as_quat()))

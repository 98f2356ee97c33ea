"""The base controller against the differential-drive model it drives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.kernel import stretch as sm
from services.kernel.pose import wrap_angle
from services.kernel.scene import SimFaults
from services.robot_bridge.base_controller import (
    HEADING_THRESHOLD_RAD,
    LOOKAHEAD_M,
    POSITION_THRESHOLD_M,
    DiffDrive,
    drive_to,
    follow_waypoints,
    rotate_to,
)
from services.robot_bridge.faults import FaultModel
from tests.tiers import examples

DT = [0.02]


def make_drive(x=0.0, y=0.0, theta=0.0, **faults) -> DiffDrive:
    model = FaultModel(SimFaults(**faults), POSITION_THRESHOLD_M, HEADING_THRESHOLD_RAD)
    return DiffDrive(x, y, theta, model)


def run(gen, drive: DiffDrive, trace: list | None = None, max_ticks: int = 20000):
    """Run a controller generator to its end; optionally record (x, y, theta, v, w) every tick."""
    for _ in range(max_ticks):
        try:
            next(gen)
        except StopIteration as done:
            return done.value
        if trace is not None:
            trace.append((drive.x, drive.y, drive.theta, drive.v_m_s, drive.w_rad_s))
    raise AssertionError("controller did not finish")


@pytest.mark.parametrize("waypoint", [
    (1.5, 0.0, 0.0),          # straight ahead
    (0.0, 1.0, math.pi / 2),  # to the left
    (-1.0, -0.5, 2.5),        # behind, arbitrary heading
    (0.03, 0.05, -1.0),       # a small lateral correction
])
def test_base_reaches_waypoint_within_thresholds(waypoint):
    drive = make_drive()
    assert run(follow_waypoints(drive, [waypoint], DT), drive) is None
    assert math.hypot(drive.x - waypoint[0], drive.y - waypoint[1]) <= POSITION_THRESHOLD_M
    assert abs(wrap_angle(drive.theta - waypoint[2])) <= HEADING_THRESHOLD_RAD
    assert not drive.moving


def test_base_respects_speed_and_acceleration_limits():
    drive = make_drive()
    trace: list = []
    run(follow_waypoints(drive, [(2.0, 1.0, math.pi), (0.5, 0.5, 0.0)], DT), drive, trace)
    v = np.array([t[3] for t in trace])
    w = np.array([t[4] for t in trace])
    assert np.max(np.abs(v)) <= sm.BASE_MAX_SPEED_M_S + 1e-9
    assert np.max(np.abs(w)) <= sm.BASE_MAX_RATE_RAD_S + 1e-9
    assert np.max(np.abs(np.diff(v))) / DT[0] <= sm.BASE_MAX_ACCEL_M_S2 + 1e-6
    assert np.max(np.abs(np.diff(w))) / DT[0] <= sm.BASE_MAX_ANGULAR_ACCEL_RAD_S2 + 1e-6
    # a 2 m drive is long enough to reach the speed limit
    assert np.max(np.abs(v)) == pytest.approx(sm.BASE_MAX_SPEED_M_S, rel=1e-6)


def test_feedback_linearisation_steers_the_point_ahead_straight_to_its_target():
    drive = make_drive(theta=0.02)  # almost facing the goal: no turn first
    goal = np.array([1.0, 0.0])
    trace: list = []
    assert run(drive_to(drive, goal, False, DT), drive, trace) is None
    start = np.array([LOOKAHEAD_M * math.cos(0.02), LOOKAHEAD_M * math.sin(0.02)])
    target = goal + LOOKAHEAD_M * np.array([1.0, 0.0])
    line = (target - start) / np.linalg.norm(target - start)
    for x, y, theta, *_ in trace:
        point = np.array([x + LOOKAHEAD_M * math.cos(theta), y + LOOKAHEAD_M * math.sin(theta)]) - start
        assert abs(line[0] * point[1] - line[1] * point[0]) < 2e-3  # distance from the straight line
    assert math.hypot(drive.x - goal[0], drive.y - goal[1]) < POSITION_THRESHOLD_M


def test_rotation_in_place_drifts_and_the_controller_corrects():
    drift = 0.03  # m per rad: a quarter turn slides the base 4.7 cm, beyond the threshold
    raw = make_drive(rotation_drift_m_per_rad=drift)
    assert run(rotate_to(raw, math.pi / 2, DT), raw) is None
    assert math.hypot(raw.x, raw.y) > POSITION_THRESHOLD_M  # the model does drift

    drive = make_drive(rotation_drift_m_per_rad=drift)
    assert run(follow_waypoints(drive, [(0.0, 0.0, math.pi / 2)], DT), drive) is None
    assert math.hypot(drive.x, drive.y) <= POSITION_THRESHOLD_M
    assert abs(wrap_angle(drive.theta - math.pi / 2)) <= HEADING_THRESHOLD_RAD


def test_alignment_error_stays_within_threshold_and_repeats_with_the_seed():
    def final(seed: int) -> tuple[float, float, float]:
        drive = make_drive(align_error_rad=0.02, position_error_m=0.015, seed=seed)
        assert run(follow_waypoints(drive, [(1.0, 1.0, 1.0)], DT), drive) is None
        return drive.x, drive.y, drive.theta

    first, again, other = final(7), final(7), final(8)
    assert first == again
    assert first != other
    for x, y, theta in (first, other):
        assert math.hypot(x - 1.0, y - 1.0) <= POSITION_THRESHOLD_M
        assert abs(wrap_angle(theta - 1.0)) <= HEADING_THRESHOLD_RAD
    # with faults on, the robot no longer lands exactly where the perfect one does
    perfect = make_drive()
    run(follow_waypoints(perfect, [(1.0, 1.0, 1.0)], DT), perfect)
    assert abs(wrap_angle(first[2] - perfect.theta)) > 1e-3 or math.hypot(first[0] - perfect.x,
                                                                           first[1] - perfect.y) > 1e-3


@settings(max_examples=examples(25), deadline=None)
@given(x=st.floats(-2.0, 2.0), y=st.floats(-2.0, 2.0), theta=st.floats(-math.pi, math.pi),
       start_theta=st.floats(-math.pi, math.pi), drift=st.sampled_from([0.0, 0.01, 0.03]))
def test_any_waypoint_is_reached_from_any_heading(x, y, theta, start_theta, drift):
    drive = make_drive(theta=start_theta, rotation_drift_m_per_rad=drift)
    assert run(follow_waypoints(drive, [(x, y, theta)], DT), drive) is None
    assert math.hypot(drive.x - x, drive.y - y) <= POSITION_THRESHOLD_M
    assert abs(wrap_angle(drive.theta - theta)) <= HEADING_THRESHOLD_RAD


def test_waypoints_where_the_base_stands_make_it_turn_the_long_way_round():
    """The motion planner sends a turn the long way round (services/motion/drive.py:drive_route) as
    waypoints at the robot's position, each under 180 degrees from the last: the base turns through
    them, one way only, and never sweeps the short way it was kept from."""
    drive = make_drive(1.0, 1.0, -1.4)
    long_turn = -1.4 - (2 * math.pi - 3.0)  # clockwise, 3.0 rad short the other way
    waypoints = [(1.0, 1.0, wrap_angle(-1.4 + (long_turn + 1.4) * k / 3)) for k in (1, 2, 3)]
    trace: list = []
    assert run(follow_waypoints(drive, waypoints, DT), drive, trace) is None
    w = np.array([t[4] for t in trace])
    assert np.all(w <= 1e-9), "it turned counter-clockwise, the short way"
    turned = float(np.sum(np.diff(np.unwrap([-1.4] + [t[2] for t in trace]))))
    assert turned == pytest.approx(long_turn + 1.4, abs=HEADING_THRESHOLD_RAD)
    assert math.hypot(drive.x - 1.0, drive.y - 1.0) <= POSITION_THRESHOLD_M

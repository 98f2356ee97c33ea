"""How long a trajectory takes (services/kernel/speed_profile.py), against the simulated base that drives it."""

from __future__ import annotations

import math

import pytest

from services.kernel import messages as m
from services.kernel.scene import SimFaults
from services.kernel.speed_profile import SpeedProfile, trajectory_duration_s
from services.robot_bridge.base_controller import (
    HEADING_THRESHOLD_RAD,
    POSITION_THRESHOLD_M,
    DiffDrive,
    follow_waypoints,
)
from services.robot_bridge.faults import FaultModel

DT_S = 0.01


def simulated_s(start: m.BaseState, waypoints: list[tuple[float, float, float]]) -> float:
    drive = DiffDrive(start.x, start.y, start.theta, FaultModel(SimFaults(), POSITION_THRESHOLD_M,
                                                                 HEADING_THRESHOLD_RAD))
    ticks = follow_waypoints(drive, waypoints, [DT_S])
    n = 0
    while True:
        try:
            next(ticks)
        except StopIteration:
            return n * DT_S
        n += 1


@pytest.mark.parametrize("long_way", [False, True])
def test_a_turn_sent_as_waypoints_where_the_base_stands_is_counted(long_way: bool) -> None:
    """Turning from -80 to +90 degrees: the short way (170 degrees) as one waypoint, or the long way
    (190 degrees) as three where the base stands, as the motion planner sends it: the estimate follows
    the simulated base, and the long way takes longer."""
    start = m.BaseState(1.0, 1.0, math.radians(-80))
    if long_way:
        base = [(1.0, 1.0, start.theta)] + [(1.0, 1.0, math.remainder(start.theta - math.radians(190) * k / 3,
                                                                       2 * math.pi)) for k in (1, 2, 3)]
    else:
        base = [(1.0, 1.0, start.theta), (1.0, 1.0, math.radians(90))]
    estimate = trajectory_duration_s(start, m.ArmState(0.2, 0.0, 0.05), m.Trajectory(base=base), SpeedProfile())
    assert estimate == pytest.approx(simulated_s(start, base[1:]), rel=0.25)
    short = trajectory_duration_s(start, m.ArmState(0.2, 0.0, 0.05),
                                  m.Trajectory(base=[base[0], (1.0, 1.0, math.radians(90))]), SpeedProfile())
    assert (estimate > short * 1.05) == long_way

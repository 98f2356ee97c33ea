"""One speed profile for every motion: what the simulator moves at, what stretch_body is told, what timeouts assume.

A timeout computed from a faster profile than the robot really moves at reports a long drive
as failed while the robot is still driving; so the profile the robot is commanded with, the
one the simulator integrates and the one every timeout is derived from are the same object.

The planner's speeds (services.kernel.stretch, with the bridge's own accelerations) are the
default; a scene's ``robot.speed_profile`` overrides any of them; a command's ``speeds`` caps
may lower them for that command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from services.kernel import stretch as sm
from services.kernel.messages import ArmState, BaseState, Trajectory
from services.kernel.pose import wrap_angle
from services.kernel.scene import Scene

TIMEOUT_MARGIN = 1.5
"""A motion may take this many times its profile's travel time..."""
SETTLE_S = 3.0
"""...plus this, before it counts as failed (startup latency, settling, a slow status thread)."""

CAPS = ("base_m_s", "base_rad_s", "lift_m_s", "arm_m_s", "gripper_m_s")
"""A command's ``speeds`` names: each caps the profile field of the same name."""


@dataclass(frozen=True)
class SpeedProfile:
    """Speeds (m/s, rad/s) and accelerations (m/s^2, rad/s^2) of the base, lift, arm and gripper."""

    base_m_s: float = sm.BASE_MAX_SPEED_M_S
    base_accel_m_s2: float = sm.BASE_MAX_ACCEL_M_S2
    base_rad_s: float = sm.BASE_MAX_RATE_RAD_S
    base_accel_rad_s2: float = sm.BASE_MAX_ANGULAR_ACCEL_RAD_S2
    lift_m_s: float = sm.LIFT_MAX_SPEED_M_S
    lift_accel_m_s2: float = sm.LIFT_MAX_ACCEL_M_S2
    arm_m_s: float = sm.ARM_MAX_SPEED_M_S
    arm_accel_m_s2: float = sm.ARM_MAX_ACCEL_M_S2
    gripper_m_s: float = sm.GRIPPER_SPEED_M_S

    @classmethod
    def of_scene(cls, scene: Scene | None) -> SpeedProfile:
        """The planner's profile with what the scene's ``robot.speed_profile`` declares on top."""
        declared = scene.robot.speed_profile if scene is not None else None
        if declared is None:
            return cls()
        given = {f.name: getattr(declared, f.name) for f in fields(cls) if getattr(declared, f.name) is not None}
        return replace(cls(), **given)

    def capped(self, speeds: dict[str, float]) -> SpeedProfile:
        """This profile with a command's speed caps applied (a cap never raises a speed)."""
        lowered = {name: min(value, getattr(self, name)) for name, value in speeds.items() if name in CAPS}
        return replace(self, **lowered)

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def travel_time_s(distance: float, speed: float, accel: float | None) -> float:
    """Time of a trapezoidal (or triangular) move over ``distance`` from rest to rest."""
    distance = abs(distance)
    if accel is None or accel <= 0.0 or math.isinf(accel):
        return distance / speed
    if distance >= speed * speed / accel:
        return distance / speed + speed / accel
    return 2.0 * math.sqrt(distance / accel)


def timeout_s(distance: float, speed: float, accel: float | None) -> float:
    """How long a move may take before it counts as failed: its travel time with a margin."""
    return travel_time_s(distance, speed, accel) * TIMEOUT_MARGIN + SETTLE_S


TURN_IN_PLACE_MIN_RAD = 1e-3
"""A waypoint's heading this far from the heading the base arrived with is a turn in place there (at a
waypoint where the base stands, how the motion planner sends a turn the long way round); smaller
differences are the rounding of the waypoints."""


def trajectory_duration_s(start: BaseState, arm: ArmState, trajectory: Trajectory, profile: SpeedProfile) -> float:
    """How long the robot takes for a trajectory at a profile, executed as the bridge does.

    pre_arm moves, then at each next base waypoint a turn to face it and a straight drive (or, at a
    waypoint where the base stands, a turn to its heading), a turn to the last heading, then the
    gripper and the arm moves (in either order: they add up). Each move starts and ends at rest
    (trapezoidal profiles); the controllers' small corrections and
    settling are left out, so this is what the simulator takes to within them.
    """
    total = 0.0
    joints = (arm.lift_m, arm.extension_m)
    for z, d in [*trajectory.pre_arm]:
        total += _joint_move_s(joints, (z, d), profile)
        joints = (z, d)
    x, y, theta = start.x, start.y, start.theta
    for wx, wy, wtheta in trajectory.base[1:]:
        distance = math.hypot(wx - x, wy - y)
        if distance > 1e-6:
            heading = math.atan2(wy - y, wx - x)
            total += _turn_s(theta, heading, profile) + travel_time_s(distance, profile.base_m_s,
                                                                      profile.base_accel_m_s2)
            x, y, theta = wx, wy, heading
        if abs(wrap_angle(wtheta - theta)) > TURN_IN_PLACE_MIN_RAD:
            total += _turn_s(theta, wtheta, profile)  # the turn to the waypoint's own heading
            theta = wtheta
    if trajectory.base:
        total += _turn_s(theta, trajectory.base[-1][2], profile)
    if trajectory.gripper_m is not None:
        total += abs(trajectory.gripper_m - arm.gripper_m) / profile.gripper_m_s
    for z, d in trajectory.arm:
        total += _joint_move_s(joints, (z, d), profile)
        joints = (z, d)
    return total


def _turn_s(theta: float, heading: float, profile: SpeedProfile) -> float:
    turn = math.atan2(math.sin(heading - theta), math.cos(heading - theta))
    return travel_time_s(turn, profile.base_rad_s, profile.base_accel_rad_s2)


def _joint_move_s(a: tuple[float, float], b: tuple[float, float], profile: SpeedProfile) -> float:
    """A lift and arm move (the planner's waypoints move one joint at a time; both add up otherwise)."""
    return (travel_time_s(b[0] - a[0], profile.lift_m_s, profile.lift_accel_m_s2)
            + travel_time_s(b[1] - a[1], profile.arm_m_s, profile.arm_accel_m_s2))

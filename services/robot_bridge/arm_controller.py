"""The lift, the telescoping arm and the gripper: prismatic joints moved at their speed limits.

Arm waypoints [z, d] are visited in order. Within one waypoint the joint that gains
clearance moves first: going up, lift then extend; going down, extend/retract then
lower. That is the paper's Cartesian "raise over the rim, extend, lower into the pot"
and never sweeps a held tool through what it was lifted over.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass

from services.kernel import stretch as sm

Ticks = Generator[None, None, str | None]


@dataclass
class Joint:
    """One prismatic joint: position (m), range, speed limit and the speed it moved at last tick.

    With an acceleration limit the joint follows a trapezoidal profile, as stretch_body's motion
    generator does, so simulated durations match the robot's; without one it starts and stops dead.
    """

    name: str
    position_m: float
    min_m: float
    max_m: float
    max_speed_m_s: float
    speed_m_s: float = 0.0
    max_accel_m_s2: float | None = None

    def step_toward(self, target_m: float, dt_s: float, cap_m_s: float | None = None) -> bool:
        """Move one tick toward the target at up to the speed limit; True when there."""
        vmax = min(self.max_speed_m_s, cap_m_s) if cap_m_s else self.max_speed_m_s
        target_m = min(max(target_m, self.min_m), self.max_m)
        error = target_m - self.position_m
        accel = self.max_accel_m_s2
        if accel:
            want = math.copysign(min(vmax, math.sqrt(2.0 * accel * abs(error))), error)
            speed = self.speed_m_s + max(-accel * dt_s, min(accel * dt_s, want - self.speed_m_s))
            step = error if abs(speed * dt_s) >= abs(error) or abs(error) < 1e-6 else speed * dt_s
        else:
            step = max(-vmax * dt_s, min(vmax * dt_s, error))
        self.position_m += step
        self.speed_m_s = step / dt_s
        if abs(target_m - self.position_m) < 1e-9:
            self.position_m = target_m
            return True
        return False


def move_joint(joint: Joint, target_m: float, dt: list[float], cap_m_s: float | None = None) -> Ticks:
    """Drive one joint to a target, a tick per yield."""
    if not joint.min_m - 1e-9 <= target_m <= joint.max_m + 1e-9:
        return f"{joint.name} target {target_m:.3f} m is outside {joint.min_m}..{joint.max_m} m"
    while not joint.step_toward(target_m, dt[0], cap_m_s):
        yield
    joint.speed_m_s = 0.0
    return None


@dataclass
class ArmJoints:
    """Lift, arm and gripper of a Stretch."""

    lift: Joint
    arm: Joint
    gripper: Joint

    @classmethod
    def stretch(cls, lift_m: float = 0.2, extension_m: float = 0.0,
                gripper_m: float = sm.GRIPPER_MAX_M) -> ArmJoints:
        return cls(
            lift=Joint("lift", lift_m, sm.LIFT_MIN_M, sm.LIFT_MAX_M, sm.LIFT_MAX_SPEED_M_S),
            arm=Joint("arm", extension_m, sm.ARM_MIN_M, sm.ARM_MAX_M, sm.ARM_MAX_SPEED_M_S),
            gripper=Joint("gripper", gripper_m, sm.GRIPPER_MIN_M, sm.GRIPPER_MAX_M, sm.GRIPPER_SPEED_M_S),
        )

    @property
    def moving(self) -> bool:
        return any(j.speed_m_s != 0.0 for j in (self.lift, self.arm, self.gripper))

    def halt(self) -> None:
        for joint in (self.lift, self.arm, self.gripper):
            joint.speed_m_s = 0.0


def follow_arm_waypoints(joints: ArmJoints, waypoints: list[tuple[float, float]], dt: list[float],
                         speeds: dict[str, float]) -> Ticks:
    """Visit [z, d] waypoints: the joint that gains clearance first."""
    for index, (z, d) in enumerate(waypoints):
        lift = move_joint(joints.lift, z, dt, speeds.get("lift_m_s"))
        arm = move_joint(joints.arm, d, dt, speeds.get("arm_m_s"))
        for motion in ((lift, arm) if z >= joints.lift.position_m else (arm, lift)):
            reason = yield from motion
            if reason:
                return f"arm waypoint {index}: {reason}"
    return None

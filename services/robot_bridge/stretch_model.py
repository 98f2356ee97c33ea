"""The Stretch numbers the bridge uses: the motion planner's model plus the bridge's own controller limits.

The motion planner (services.motion.stretch) owns the Stretch model; the bridge must
agree with it, or a trajectory it planned would land the gripper somewhere else, so
the joint ranges, speeds, base radius and gripper point all come from there.
"""

from __future__ import annotations

from services.motion.stretch import (
    ARM_MAX_M,
    ARM_MAX_SPEED_M_S,
    ARM_MIN_M,
    BASE_MAX_RATE_RAD_S,
    BASE_MAX_SPEED_M_S,
    BASE_RADIUS_M,
    GRIPPER_MAX_M,
    GRIPPER_MIN_M,
    LIFT_MAX_M,
    LIFT_MAX_SPEED_M_S,
    LIFT_MIN_M,
    gripper_position,
)
from services.scene.model import SceneObject

__all__ = [
    "ARM_MAX_M", "ARM_MAX_SPEED_M_S", "ARM_MIN_M", "BASE_MAX_RATE_RAD_S", "BASE_MAX_SPEED_M_S",
    "BASE_RADIUS_M", "GRIPPER_MAX_M", "GRIPPER_MIN_M", "LIFT_MAX_M", "LIFT_MAX_SPEED_M_S", "LIFT_MIN_M",
    "gripper_position", "BASE_MAX_ACCEL_M_S2", "BASE_MAX_ANGULAR_ACCEL_RAD_S2", "GRIPPER_SPEED_M_S",
    "grip_width_m",
]

# The bridge's own numbers (not part of the planner's model).
BASE_MAX_ACCEL_M_S2 = 0.5
"""Linear acceleration limit of the simulated base."""
BASE_MAX_ANGULAR_ACCEL_RAD_S2 = 3.0
"""Angular acceleration limit of the simulated base."""
GRIPPER_SPEED_M_S = 0.1
"""Finger aperture speed: the Stretch gripper opens fully in about a second."""


def grip_width_m(obj: SceneObject) -> float:
    """The aperture a grip closes to: across the object's narrower side, as the motion planner grips."""
    return max(min(obj.properties.width, obj.properties.length), GRIPPER_MIN_M)

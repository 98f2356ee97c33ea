"""The Hello Robot Stretch as every service models it: one place for its numbers.

The motion planner plans with these boxes and ranges, the bridge checks and executes
commands with the same ranges and speeds, mocap finds the gripper point with the same
kinematics, and the viewer draws the same parts, so a trajectory lands the gripper
where the planner meant it to.

Frames: the base frame is ``base_link`` of the URDF (origin midway between the drive
wheels on the floor, +x forward, +y left, +z up); a base pose (x, y, theta) puts it in
the world. The lift raises the arm along +z, the telescoping arm extends along base -y.

Sources:
- URDF: hello-robot-stretch-urdf 0.1.2,
  ``stretch_urdf/RE1V0/stretch_description_RE1V0_tool_stretch_gripper.urdf``.
  Forward kinematics of that file (joint origins chained, link meshes' bounds) gives the
  offsets below; numbers are rounded to the millimetre.
- Hello Robot's published specifications (docs.hello-robot.com, "Stretch hardware"):
  speeds and the gripper aperture.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from services.kernel.messages import BaseState
from services.kernel.scene import SceneObject

# --- joint limits ------------------------------------------------------------------------
LIFT_MIN_M = 0.0
LIFT_MAX_M = 1.10
"""joint_lift limits, URDF (lower 0.0, upper 1.1)."""
ARM_MIN_M = 0.0
ARM_MAX_M = 0.52
"""Sum of the four telescoping joints joint_arm_l0..l3 (0.13 m each in the URDF = 0.52 m)."""
GRIPPER_MIN_M = 0.0
GRIPPER_MAX_M = 0.10
"""Finger aperture: published spec (~10 cm between the soft fingertips fully open)."""

# --- speeds (published spec) ---------------------------------------------------------------
BASE_MAX_SPEED_M_S = 0.3
BASE_MAX_RATE_RAD_S = 1.9
LIFT_MAX_SPEED_M_S = 0.15
ARM_MAX_SPEED_M_S = 0.4

# --- accelerations (stretch_body's SE3 parameters; the published spec gives none) ----------------
BASE_MAX_ACCEL_M_S2 = 0.3
BASE_MAX_ANGULAR_ACCEL_RAD_S2 = 1.9
"""Base accelerations: stretch_body's SE3 "max" motion profile (faster would only be clipped on the robot)."""
LIFT_MAX_ACCEL_M_S2 = 0.3
ARM_MAX_ACCEL_M_S2 = 0.4
"""Lift and arm accelerations at the planner's speeds: stretch_body's SE3 "max" motion profile."""
GRIPPER_SPEED_M_S = 0.1
"""Finger aperture speed: the Stretch gripper opens fully in about a second."""

# --- base ---------------------------------------------------------------------------------
BASE_FOOTPRINT_X_M = (-0.279, 0.045)
BASE_FOOTPRINT_Y_M = (-0.170, 0.170)
"""Bounds of base_link.STL in the base frame (the drive wheels sit at y = +-0.170)."""
BASE_RADIUS_M = 0.22
"""Radius of the disc the planner keeps clear around the base origin (issue 4: ~0.22 m;
the published footprint is 34 x 33 cm; the free-space alley adds its own clearance)."""

# --- arm (forward kinematics of the URDF) ----------------------------------------------------
GRIPPER_OFFSET_X_M = -0.021
"""link_grasp_center x in the base frame: the arm's line runs 2 cm behind the wheel axle."""
GRIPPER_RETRACTED_Y_M = 0.350
"""Distance along base -y from the base origin to link_grasp_center with the arm retracted."""
GRIPPER_Z_OFFSET_M = 0.026
"""Height of link_grasp_center above the lift joint value (the gripper hangs below the arm)."""

ARM_TUBE_X_M = (-0.134, -0.075)
ARM_TUBE_Z_OFFSET_M = (0.165, 0.225)
"""The telescoping tube's cross-section (link_arm_l4 .. l0 bounds): x in the base frame, z above lift."""
ARM_TUBE_FRONT_Y_M = 0.172
"""Retracted front end of link_arm_l0 along base -y; it moves out with the extension."""
ARM_TUBE_BACK_Y_M = 0.10
"""Where the planner starts modelling the tube (inside the base footprint nothing else can be)."""

GRIPPER_BOX_X_M = (-0.066, 0.019)
GRIPPER_BOX_Y_M = (0.128, 0.366)
GRIPPER_BOX_Z_OFFSET_M = (0.008, 0.164)
"""Box around the gripper body and the closed fingers (link_gripper .. fingertips): x in the
base frame, y as distance along -y at zero extension, z above the lift value. Opening, the fingers
reach across x past it: FINGERS_BOX."""
FINGERS_BOX_Y_M = (0.188, 0.366)
FINGERS_BOX_Z_OFFSET_M = (0.008, 0.124)
"""The fingers' and fingertips' bounds at every aperture, y and z as the gripper box's; their x bounds
are fingers_box_x(aperture)."""
FINGER_HALF_SPANS_M = (0.041, 0.044, 0.047, 0.050, 0.053, 0.057, 0.062, 0.067, 0.073, 0.079, 0.084)
"""How far the fingers (and fingertips) reach across x either side of GRIPPER_OFFSET_X_M at apertures of
0, 0.01, .., 0.1 m: the URDF's, rounded up to the millimetre. Between knots fingers_box_x interpolates,
within 1.1 mm of the URDF's span and never inside it (tests/motion/test_arm_model.py). Opened to 0.1 m
the fingertips reach 4.3 cm past the closed gripper box on either side."""
FINGER_APERTURE_STEP_M = 0.01

WRIST_BOX_X_M = (-0.094, 0.001)
WRIST_BOX_Y_M = (0.118, 0.172)
WRIST_BOX_Z_OFFSET_M = (0.118, 0.225)
"""Box around the wrist mount, between the arm tube's front end and the gripper box: the front plate of
link_arm_l0 (to x = 0.001), link_wrist_yaw (up to 0.202 above the lift) and link_puller (to x = -0.094).
Neither the tube (x up to -0.075) nor the gripper box (up to 0.164, x from -0.066) covers them."""

BASE_HEIGHT_M = 0.18
"""Top of the base's body above the floor (drawn by the viewer)."""
MAST_TOP_M = 1.35
"""Top of the mast above the floor (drawn by the viewer)."""

RETRACTED_EXTENSION_M = 0.0
"""The extension the arm returns to before the base drives."""


def joint_limits() -> dict[str, tuple[float, float]]:
    """Limits of the planner's joints by name (metres)."""
    return {
        "lift_m": (LIFT_MIN_M, LIFT_MAX_M),
        "extension_m": (ARM_MIN_M, ARM_MAX_M),
        "gripper_m": (GRIPPER_MIN_M, GRIPPER_MAX_M),
    }


def within_limits(lift_m: float, extension_m: float, tol_m: float = 1e-9) -> bool:
    """True when the lift and the extension are inside their joint ranges."""
    return (
        LIFT_MIN_M - tol_m <= lift_m <= LIFT_MAX_M + tol_m
        and ARM_MIN_M - tol_m <= extension_m <= ARM_MAX_M + tol_m
    )


def gripper_in_base(lift_m: float, extension_m: float) -> np.ndarray:
    """The gripper point (link_grasp_center) in the base frame, shape (3,)."""
    return np.array([GRIPPER_OFFSET_X_M, -(GRIPPER_RETRACTED_Y_M + extension_m), lift_m + GRIPPER_Z_OFFSET_M])


def base_to_world(base: BaseState, point_base: np.ndarray) -> np.ndarray:
    """A base-frame point in the world frame."""
    c, s = math.cos(base.theta), math.sin(base.theta)
    x, y, z = float(point_base[0]), float(point_base[1]), float(point_base[2])
    return np.array([base.x + c * x - s * y, base.y + s * x + c * y, z])


def world_to_base(base: BaseState, point_world: np.ndarray) -> np.ndarray:
    """A world point in the base frame."""
    c, s = math.cos(base.theta), math.sin(base.theta)
    dx, dy = float(point_world[0]) - base.x, float(point_world[1]) - base.y
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(point_world[2])])


def gripper_position(base: BaseState, lift_m: float, extension_m: float) -> np.ndarray:
    """World position (3,) of the gripper point for a base pose, lift and extension."""
    return base_to_world(base, gripper_in_base(lift_m, extension_m))


@functools.lru_cache(maxsize=256)
def fingers_box_x(aperture_m: float) -> tuple[float, float]:
    """The fingers box's x bounds (base frame) with the fingers open to ``aperture_m`` (kept per aperture: an
    episode has a handful of them, and np.interp was a fifth of a robot_queries call)."""
    knots = np.arange(len(FINGER_HALF_SPANS_M)) * FINGER_APERTURE_STEP_M
    half = float(np.interp(aperture_m, knots, FINGER_HALF_SPANS_M))
    return GRIPPER_OFFSET_X_M - half, GRIPPER_OFFSET_X_M + half


class ArmPart(NamedTuple):
    """One box of the arm in the base frame at zero extension: x bounds, (far, near) distances along -y
    (near None: the tube's back end, which stays where it is as the arm extends) and z bounds above the
    lift. Everything but that back end moves out with the extension."""

    name: str
    x: tuple[float, float]
    y: tuple[float, float | None]
    z: tuple[float, float]


@functools.lru_cache(maxsize=256)
def arm_parts(aperture_m: float) -> tuple[ArmPart, ...]:
    """The arm's boxes, fingers open to ``aperture_m``: the tube, the wrist mount, the gripper, the fingers
    (the planner checks them in this order, and the viewer draws them)."""
    return (
        ArmPart("arm", ARM_TUBE_X_M, (ARM_TUBE_FRONT_Y_M, None), ARM_TUBE_Z_OFFSET_M),
        ArmPart("wrist", WRIST_BOX_X_M, (WRIST_BOX_Y_M[1], WRIST_BOX_Y_M[0]), WRIST_BOX_Z_OFFSET_M),
        ArmPart("gripper", GRIPPER_BOX_X_M, (GRIPPER_BOX_Y_M[1], GRIPPER_BOX_Y_M[0]), GRIPPER_BOX_Z_OFFSET_M),
        ArmPart("fingers", fingers_box_x(aperture_m), (FINGERS_BOX_Y_M[1], FINGERS_BOX_Y_M[0]),
                FINGERS_BOX_Z_OFFSET_M),
    )


def gripper_reach_m(aperture_m: float, extension_m: float = 0.0) -> float:
    """How far from the base origin the gripper's farthest corner is (in the floor plane): the gripper box's
    or, opened wider, the fingers box's."""
    fingers = fingers_box_x(aperture_m)
    return max(math.hypot(max(-GRIPPER_BOX_X_M[0], GRIPPER_BOX_X_M[1]), GRIPPER_BOX_Y_M[1] + extension_m),
               math.hypot(max(-fingers[0], fingers[1]), FINGERS_BOX_Y_M[1] + extension_m))


def grip_width_m(obj: SceneObject) -> float:
    """The aperture a grip closes to: the object's grip_width_m, else across its narrower side, as the
    motion planner grips."""
    if obj.grip_width_m is not None:
        return max(obj.grip_width_m, GRIPPER_MIN_M)
    return max(min(obj.properties.width, obj.properties.length), GRIPPER_MIN_M)

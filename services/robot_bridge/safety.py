"""Every command is checked here before anything moves (pure: data in, a reason or None out).

A refusal names what is wrong and where in the command ("trajectory.arm[1].z 1.3 m
is outside 0.0..1.1 m"), because the planner logs it and a person reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from shapely.geometry import LineString, Point, Polygon

from services.kernel import messages as m
from services.kernel import stretch as sm

BOUNDARY_SLACK_M = 0.001
STALE_AFTER_NS = 5_000_000_000
"""A command stamped this much before the bridge's clock is refused as stale (or this much after it,
as coming from a clock that does not follow the bridge's)."""

SPEED_LIMITS: dict[str, float] = {
    "base_m_s": sm.BASE_MAX_SPEED_M_S,
    "base_rad_s": sm.BASE_MAX_RATE_RAD_S,
    "lift_m_s": sm.LIFT_MAX_SPEED_M_S,
    "arm_m_s": sm.ARM_MAX_SPEED_M_S,
    "gripper_m_s": sm.GRIPPER_SPEED_M_S,
}


@dataclass(frozen=True)
class Limits:
    """Joint ranges of the robot, the base radius and the stale timeout."""

    lift_m: tuple[float, float] = (sm.LIFT_MIN_M, sm.LIFT_MAX_M)
    arm_m: tuple[float, float] = (sm.ARM_MIN_M, sm.ARM_MAX_M)
    gripper_m: tuple[float, float] = (sm.GRIPPER_MIN_M, sm.GRIPPER_MAX_M)
    robot_radius_m: float = sm.BASE_RADIUS_M
    stale_after_ns: int = STALE_AFTER_NS


@dataclass(frozen=True)
class CommandContext:
    """What the bridge knows when a command arrives.

    objects: names of the objects that exist now, with their grasp location counts;
    boundary: the environment's outer polygon (None: no scene, no base motion allowed).
    """

    now_ns: int
    base: m.BaseState
    running_command_id: str | None = None
    held: str | None = None
    objects: dict[str, int] = field(default_factory=dict)
    object_widths_m: dict[str, float] = field(default_factory=dict)
    boundary: list[tuple[float, float]] | None = None


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _in_range(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] - 1e-9 <= value <= bounds[1] + 1e-9


def check_arm(waypoints: list[tuple[float, float]], path: str, limits: Limits) -> str | None:
    """Every [z, d] inside the lift and arm ranges."""
    for i, (z, d) in enumerate(waypoints):
        if not _finite(z, d):
            return f"{path}[{i}] ({z}, {d}) is not finite"
        if not _in_range(z, limits.lift_m):
            return f"{path}[{i}].z {z:.3f} m is outside lift range {limits.lift_m[0]}..{limits.lift_m[1]} m"
        if not _in_range(d, limits.arm_m):
            return f"{path}[{i}].d {d:.3f} m is outside arm range {limits.arm_m[0]}..{limits.arm_m[1]} m"
    return None


def check_base(waypoints: list[tuple[float, float, float]], start: m.BaseState,
               boundary: list[tuple[float, float]] | None, limits: Limits) -> str | None:
    """The base path, from where the robot is through every waypoint, keeps the robot inside the boundary."""
    if not waypoints:
        return None
    for i, wp in enumerate(waypoints):
        if not _finite(*wp):
            return f"trajectory.base[{i}] {wp} is not finite"
    if boundary is None:
        return "trajectory.base: no scene loaded, so no environment boundary to drive in"
    # a millimetre of slack: planned paths run along the eroded boundary itself
    free = Polygon(boundary).buffer(-limits.robot_radius_m + BOUNDARY_SLACK_M)
    for i, (x, y, _theta) in enumerate(waypoints):
        if not free.covers(Point(x, y)):
            return (f"trajectory.base[{i}] ({x:.3f}, {y:.3f}) puts the robot "
                    f"(radius {limits.robot_radius_m} m) outside the environment boundary")
    points = [(x, y) for x, y, _ in waypoints]
    if free.covers(Point(start.x, start.y)):
        points.insert(0, (start.x, start.y))  # a robot already too near a wall may still drive away
    offset = len(waypoints) - len(points) + 1
    for i in range(len(points) - 1):
        if points[i] != points[i + 1] and not free.covers(LineString([points[i], points[i + 1]])):
            return f"trajectory.base: the path to waypoint {i + offset} leaves the environment boundary"
    return None


def check_speeds(speeds: dict[str, float]) -> str | None:
    """Speed caps are known, positive and not above the robot's limits."""
    for name in sorted(speeds):
        value = speeds[name]
        if name not in SPEED_LIMITS:
            return f"speeds.{name}: unknown (expected one of {', '.join(sorted(SPEED_LIMITS))})"
        if not _finite(value) or value <= 0.0 or value > SPEED_LIMITS[name] + 1e-9:
            return f"speeds.{name} {value} is outside (0, {SPEED_LIMITS[name]}]"
    return None


def check_objects(cmd: m.RobotCommand, ctx: CommandContext) -> str | None:
    """The command's object, grasp location and effect name objects that exist."""
    if cmd.object and cmd.object not in ctx.objects:
        return f"object {cmd.object!r} is unknown or no longer present"
    if cmd.grasp_loc is not None and cmd.object:
        count = ctx.objects[cmd.object]
        if not 1 <= cmd.grasp_loc <= max(count, 1):
            return f"grasp_loc {cmd.grasp_loc} of {cmd.object} is outside 1..{max(count, 1)}"
    if cmd.effect:
        if cmd.effect.get("kind") not in ("do", "cease"):
            return f"effect.kind {cmd.effect.get('kind')!r} is not 'do' or 'cease'"
        if not cmd.effect.get("affordance"):
            return "effect.affordance is missing"
        for role in ("receiver", "sender"):
            name = cmd.effect.get(role, "")
            if name not in ctx.objects:
                return f"effect.{role} {name!r} is unknown or no longer present"
    return None


def check_command(cmd: m.RobotCommand, ctx: CommandContext, limits: Limits | None = None) -> str | None:
    """None if the command may run, else the reason to refuse it. A stop is always allowed."""
    limits = limits or Limits()
    if cmd.kind == "stop":
        return None
    if not cmd.command_id:
        return "command_id is empty"
    age_ns = ctx.now_ns - cmd.header.stamp_ns
    if age_ns > limits.stale_after_ns:
        return (f"stale command: stamped {age_ns / 1e9:.1f} s before the bridge clock "
                f"(limit {limits.stale_after_ns / 1e9:.1f} s)")
    if -age_ns > limits.stale_after_ns:  # every service follows the bridge's clock: this is a broken one
        return (f"command from the future: stamped {-age_ns / 1e9:.1f} s after the bridge clock "
                f"(limit {limits.stale_after_ns / 1e9:.1f} s); the sender's clock does not follow the bridge's")
    if ctx.running_command_id is not None:
        return f"busy with command {ctx.running_command_id!r} (send a stop first)"
    traj = cmd.trajectory
    reason = (check_speeds(cmd.speeds)
              or check_arm(traj.pre_arm, "trajectory.pre_arm", limits)
              or check_arm(traj.arm, "trajectory.arm", limits)
              or check_base(traj.base, ctx.base, ctx.boundary, limits)
              or check_objects(cmd, ctx))
    if reason:
        return reason
    grip_m = traj.gripper_m
    if grip_m is not None and (not _finite(grip_m) or not _in_range(grip_m, limits.gripper_m)):
        return f"trajectory.gripper_m {grip_m} is outside {limits.gripper_m[0]}..{limits.gripper_m[1]} m"
    if cmd.kind == "grip":
        if not cmd.object:
            return "grip needs an object"
        if ctx.held is not None:
            return f"grip {cmd.object}: already holding {ctx.held}"
        width = ctx.object_widths_m.get(cmd.object, 0.0)
        if width > limits.gripper_m[1]:
            return (f"grip {cmd.object}: width {width:.3f} m exceeds the gripper's "
                    f"{limits.gripper_m[1]} m aperture")
    if cmd.kind == "ungrip" and cmd.object and cmd.object != ctx.held:
        return f"ungrip {cmd.object}: holding {ctx.held or 'nothing'}"
    return None

"""The real Stretch through Hello Robot's stretch_body (``pip install '.[stretch]'``).

The same interface as the simulator, mapped onto stretch_body's API (hello-robot-stretch-body 0.7):

- ``Robot()``, ``startup()``, ``is_homed()``; ``push_command()`` sends what the joints were told;
- ``base.translate_by(x_m, v_m, a_m)`` / ``base.rotate_by(x_r, v_r, a_r)``: metres / radians, relative;
- ``lift.move_to(x_m, v_m, a_m)``, ``arm.move_to(x_m, v_m, a_m)``: absolute metres;
- ``end_of_arm.move_to('stretch_gripper', pct, v_r, a_r)``: the gripper in stretch_body's unit-less
  "pct", converted to and from a finger aperture with the gripper's own GripperConversion;
- ``get_status()``: ``base`` odometry (m, rad in [0, 2pi), since startup) and each wheel's stepper
  flags, ``lift``/``arm`` ``pos`` and their stepper's ``motor`` flags (``is_mg_moving``,
  ``near_pos_setpoint``, ``in_guarded_event``), ``pimu`` ``runstop_event`` and ``voltage``,
  ``end_of_arm``/``stretch_gripper`` ``vel``, ``effort`` and ``gripper_conversion.aperture_m``;
- ``base.set_velocity(v_m, w_r)``: used with zeros to halt; ``stop()`` shuts stretch_body down.

Every motion is commanded with explicit speeds and accelerations from one SpeedProfile (the
scene's, clipped where stretch_body would clip it) and its timeout is computed from the same
profile. A motion ends when the robot's own flags say it stopped; it fails if it stopped
short, on contact, or never started; a runstop ends it as stopped. Base waypoints become
rotate_by / translate_by / rotate_by segments from the measured pose, re-measured and corrected.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from collections.abc import Callable
from typing import Any

from services.kernel import messages as m
from services.kernel import stretch as sm
from services.kernel.pose import wrap_angle
from services.kernel.scene import Scene
from services.kernel.speed_profile import SpeedProfile, timeout_s
from services.robot_bridge.backend import (
    BackendUnavailable,
    CommandRunner,
    Job,
    RobotStatus,
    Ticks,
    arm_and_gripper,
    register_backend,
)
from services.robot_bridge.base_controller import (
    CORRECTION_MAX_M,
    HEADING_THRESHOLD_RAD,
    POSITION_THRESHOLD_M,
    within_thresholds,
)
from services.robot_bridge.safety import CommandContext
from services.robot_bridge.stretch_grip import GRIP_MIN_TRAVEL_M, GRIP_SQUEEZE_M, grip_verdict
from services.robot_bridge.stretch_preflight import Preflight, check_robot, effective_profile

INSTALL_HINT = ("--backend stretch needs Hello Robot's stretch_body: pip install '.[stretch]' "
                "(or pip install hello-robot-stretch-body) on the robot's computer")

GRIPPER_RAMP_S = 0.2
"""The gripper reaches its profile speed in this long (its acceleration follows from it)."""
JOINT_TOLERANCE_M = 0.005
APERTURE_TOLERANCE_M = 0.005
"""An opened gripper within this of its target aperture got there."""
ROTATE_TOLERANCE_RAD = 0.01
TRANSLATE_TOLERANCE_M = 0.01
START_GRACE_S = 0.5
"""A commanded motion whose flags show no motion after this long never started."""
STILL_S = 0.2
"""The gripper counts as stopped once its velocity stayed below stall speed this long."""
RECHECK_S = 1.0
"""While idle the preflight runs again this often, so a robot homed or released later is accepted."""
MAX_ATTEMPTS = 4



def _stretch_body_robot() -> Any:
    """Construct stretch_body's Robot, or BackendUnavailable with the one line that says why not."""
    for var in ("HELLO_FLEET_PATH", "HELLO_FLEET_ID"):
        if not os.environ.get(var):
            raise BackendUnavailable(f"stretch_body needs {var} set (the robot's fleet configuration, "
                                     "set up on a Stretch's computer by Hello Robot's installer)")
    try:
        from stretch_body import robot_params  # reads the fleet configuration on import

        robot_params.RobotParams.set_logging_level("WARNING")  # its INFO lines would bury the bridge's
        import stretch_body.robot
    except ImportError as exc:
        raise BackendUnavailable(f"{INSTALL_HINT} ({exc})") from None
    except SystemExit:  # stretch_body exits when the fleet directory or its YAML files are missing
        raise BackendUnavailable(f"stretch_body found no robot configuration in {os.environ['HELLO_FLEET_PATH']}/"
                                 f"{os.environ['HELLO_FLEET_ID']}") from None
    try:
        return stretch_body.robot.Robot()
    except (SystemExit, Exception) as exc:  # a driver failing at construction is one line, not a traceback
        raise BackendUnavailable(f"stretch_body could not set up the robot: {exc!r}") from None


class MocapPose:
    """The robot's pose as the world state (motion capture) last reported it, while it is fresh.

    Odometry drifts; mocap does not. The backend measures with this when it has a
    recent report and falls back to odometry when mocap goes quiet.
    """

    def __init__(self, max_age_s: float = 0.5, monotonic: Callable[[], float] = time.monotonic) -> None:
        self.max_age_s = max_age_s
        self._monotonic = monotonic
        self._lock = threading.Lock()
        self._latest: tuple[m.BaseState, float] | None = None

    def update(self, msg: m.WorldState) -> None:
        with self._lock:
            self._latest = (msg.robot, self._monotonic())

    def __call__(self) -> m.BaseState | None:
        with self._lock:
            if self._latest is None or self._monotonic() - self._latest[1] > self.max_age_s:
                return None
            return self._latest[0]


class StretchBodyBackend(CommandRunner):
    """Drives a stretch_body Robot at the bridge's rate.

    ``poll_status``: the backend pulls the devices' status itself each tick instead of
    stretch_body's status threads (used where the robot runs on emulated hardware).
    """

    simulated = False

    def __init__(self, robot: Any, scene: Scene | None = None,
                 pose_source: Callable[[], m.BaseState | None] | None = None, *, poll_status: bool = False) -> None:
        super().__init__()
        self.robot = robot
        self.scene = scene
        start = scene.robot.pose if scene is not None else None
        self._origin = m.BaseState(x=start.x, y=start.y, theta=start.theta) if start else m.BaseState(0, 0, 0)
        self.pose_source = pose_source if pose_source is not None else MocapPose()
        """Where the base is: mocap's latest pose while fresh (see observe), else odometry."""
        self.poll_status = poll_status
        self.profile = SpeedProfile.of_scene(scene)
        self._objects = {o.name: o for o in scene.objects} if scene else {}
        self._dt = [0.02]
        self._held: tuple[str, int] | None = None
        self._started = False
        self._startup_error = ""
        self._since_check_s = 0.0
        self.preflight = Preflight(reasons=["not started: the bridge has not started the robot yet"])

    @classmethod
    def from_installed(cls, scene: Scene | None) -> StretchBodyBackend:
        """A backend on the installed stretch_body, or BackendUnavailable saying what to install or set."""
        return cls(_stretch_body_robot(), scene)

    # -- the backend interface -------------------------------------------------

    @property
    def not_ready(self) -> list[str]:
        """Why the robot may not be commanded now (empty: ready); from the latest preflight."""
        return self.preflight.reasons

    def start(self) -> None:
        """Start stretch_body and run the preflight; a robot that is not ready refuses commands, it does not exit."""
        threads = not self.poll_status
        try:
            self._started = bool(self.robot.startup(start_non_dxl_thread=threads, start_dxl_thread=threads,
                                                    start_sys_mon_thread=threads))
        except Exception as exc:  # a driver error at startup is a reason the robot is not ready, not a traceback
            self._started, self._startup_error = False, f"{type(exc).__name__}: {exc}"
        self.recheck()

    def recheck(self) -> Preflight:
        """Run the preflight again on the current status."""
        if self.poll_status and self._started:
            self._pull()
        self.preflight = check_robot(self.robot, self._started, self.profile, self._startup_error)
        self._since_check_s = 0.0
        return self.preflight

    def close(self) -> None:
        if self._started:
            self.stop("bridge shutting down")
        with contextlib.suppress(Exception):  # a robot that never started may not stop cleanly: nothing to release
            self.robot.stop()
        collision = getattr(self.robot, "collision", None)
        process = getattr(collision, "collision_compute_proccess", None)
        if process is not None and process.is_alive():  # Robot.stop ends it only with the status threads
            collision.stop()
        self._started = False

    def execute(self, command: m.RobotCommand) -> None:
        if command.kind == "stop":
            self.stop(f"stop command {command.command_id}")
            self._acknowledge(command)
            return
        reason = self.refusal(command)
        self._begin(command, self._refused(reason) if reason else self._run(command))

    def step(self, dt_s: float) -> None:
        self._dt[0] = dt_s
        if self.poll_status and self._started:
            self._pull()
        if self._job is None:
            self._since_check_s += dt_s
            if self._since_check_s >= RECHECK_S:
                self.recheck()
            return
        if self._started and self.robot.get_status()["pimu"]["runstop_event"]:
            self.stop("runstop")
            return
        self._advance()

    def stop(self, reason: str) -> None:
        """Halt: zero base velocity, hold lift and arm where they are."""
        status = self.robot.get_status()
        self.robot.base.set_velocity(0.0, 0.0)
        if self.robot.is_homed():
            self.robot.lift.move_to(float(status["lift"]["pos"]))
            self.robot.arm.move_to(float(status["arm"]["pos"]))
        self.robot.push_command()
        self._abort(reason)

    def state(self) -> RobotStatus:
        status = self.robot.get_status()
        return RobotStatus(
            base=self.pose(status),
            arm=m.ArmState(lift_m=float(status["lift"]["pos"]), extension_m=float(status["arm"]["pos"]),
                           gripper_m=min(max(self._aperture_m(status), sm.GRIPPER_MIN_M), sm.GRIPPER_MAX_M)),
            held=self._held[0] if self._held else None, held_loc=self._held[1] if self._held else None,
            moving=self.busy, command_id=self.command_id or "")

    def report(self) -> str:
        """The preflight's table: stretch_body version, startup, homed, runstop, battery, joint ranges."""
        return self.preflight.text()

    def observe(self, world: m.WorldState) -> None:
        """Measure the base with motion capture while it reports (odometry drifts)."""
        if isinstance(self.pose_source, MocapPose):
            self.pose_source.update(world)

    def simulation(self) -> None:
        """A real robot is in the real world, not a simulated one."""
        return None

    def context(self, now_ns: int) -> CommandContext:
        """What the safety check knows: the scene's objects (mocap tells the planner if one is gone)."""
        state = self.state()
        return CommandContext(
            now_ns=now_ns, base=state.base, running_command_id=self.command_id, held=state.held,
            objects={name: len(o.affordances) for name, o in self._objects.items()},
            object_widths_m={name: sm.grip_width_m(o) for name, o in self._objects.items()},
            boundary=list(self.scene.environment.boundary) if self.scene is not None else None)

    def refusal(self, cmd: m.RobotCommand) -> str | None:
        """Why the robot refuses this command before anything moves: not ready, or a target outside a soft limit."""
        if cmd.kind == "stop":
            return None
        if self.not_ready:
            return "robot not ready: " + "; ".join(self.not_ready)
        traj = cmd.trajectory
        for field_name, waypoints in (("trajectory.pre_arm", traj.pre_arm), ("trajectory.arm", traj.arm)):
            for index, (z, d) in enumerate(waypoints):
                for joint, value in (("lift", z), ("arm", d)):
                    lo, hi = getattr(self.robot, joint).get_soft_motion_limits()
                    if not lo - 1e-9 <= value <= hi + 1e-9:
                        return (f"{field_name}[{index}]: {joint} {value:.3f} m is outside the robot's soft limits "
                                f"{lo:.3f}..{hi:.3f} m")
        target = self._gripper_target_m(cmd)
        if target is not None:
            gripper = self._gripper()
            lo, hi = sorted(gripper.get_soft_motion_limits())
            if not lo - 1e-9 <= gripper.pct_to_world_rad(self._aperture_to_pct(target)) <= hi + 1e-9:
                return f"gripper aperture {target:.3f} m is outside the gripper's soft limits"
        return None

    def pose(self, status: dict[str, Any] | None = None) -> m.BaseState:
        """The measured base pose in the world: mocap if given, else odometry from the start pose."""
        if self.pose_source is not None:
            measured = self.pose_source()
            if measured is not None:
                return measured
        base = (status or self.robot.get_status())["base"]
        c, s = math.cos(self._origin.theta), math.sin(self._origin.theta)
        x, y = float(base["x"]), float(base["y"])
        return m.BaseState(x=self._origin.x + c * x - s * y, y=self._origin.y + s * x + c * y,
                           theta=wrap_angle(self._origin.theta + float(base["theta"])))

    # -- stretch_body details ------------------------------------------------------

    def _pull(self) -> None:
        for device in (self.robot.pimu, self.robot.base, self.robot.lift, self.robot.arm, self.robot.end_of_arm):
            device.pull_status()

    def _gripper(self) -> Any:
        return self.robot.end_of_arm.get_joint("stretch_gripper")

    def _aperture_m(self, status: dict[str, Any]) -> float:
        return float(status["end_of_arm"]["stretch_gripper"]["gripper_conversion"]["aperture_m"])

    def _aperture_to_pct(self, aperture_m: float) -> float:
        return float(self._gripper().gripper_conversion.aperture_to_robotis(aperture_m))

    def _profile(self, cmd: m.RobotCommand) -> SpeedProfile:
        """The command's profile as the robot will move it: capped by the command, clipped by stretch_body."""
        profile, _clipped = effective_profile(self.robot, self.profile.capped(cmd.speeds))
        base = self.robot.base
        if not getattr(base, "fast_motion_allowed", True):  # stretch_body's sentry slows a base with the arm up
            limit = base.params["sentry_max_velocity"]
            half_track_m = base.params["wheel_separation_m"] / 2.0
            profile = SpeedProfile(**{
                **profile.as_dict(),
                "base_m_s": min(profile.base_m_s, limit["limit_vel_m"]),
                "base_accel_m_s2": min(profile.base_accel_m_s2, limit["limit_accel_m"]),
                "base_rad_s": min(profile.base_rad_s, limit["limit_vel_m"] / half_track_m),
                "base_accel_rad_s2": min(profile.base_accel_rad_s2, limit["limit_accel_m"] / half_track_m)})
        return profile

    # -- command execution -------------------------------------------------------

    def _refused(self, reason: str) -> Job:
        return "failed", reason
        yield  # a generator that ends at its first step, before anything moves

    def _run(self, cmd: m.RobotCommand) -> Job:
        traj, profile = cmd.trajectory, self._profile(cmd)
        reason = yield from self._arm(traj.pre_arm, profile)
        if reason:
            return "failed", f"pre_arm: {reason}"
        for index, waypoint in enumerate(traj.base):
            reason = yield from self._base_waypoint(waypoint, profile)
            if reason:
                return "failed", f"base waypoint {index}: {reason}"
        reason = yield from arm_and_gripper(traj, self._arm(traj.arm, profile), self._gripper_phase(cmd, profile))
        return ("failed", reason) if reason else ("succeeded", "")

    def _arm(self, waypoints: list[tuple[float, float]], profile: SpeedProfile) -> Ticks:
        """Each [z, d]: the joint that gains clearance first, as in the simulator."""
        for index, (z, d) in enumerate(waypoints):
            moves = [("lift", z, profile.lift_m_s, profile.lift_accel_m_s2),
                     ("arm", d, profile.arm_m_s, profile.arm_accel_m_s2)]
            if z < float(self.robot.get_status()["lift"]["pos"]):
                moves.reverse()
            for joint, target, v_m, a_m in moves:
                reason = yield from self._move_joint(joint, target, v_m, a_m)
                if reason:
                    return f"arm waypoint {index}: {reason}"
        return None

    def _move_joint(self, joint: str, target: float, v_m: float, a_m: float) -> Ticks:
        """lift/arm move_to at the profile; done when the stepper's motion generator stopped at the target."""
        device = getattr(self.robot, joint)
        start = float(self.robot.get_status()[joint]["pos"])
        if abs(target - start) < JOINT_TOLERANCE_M:
            return None
        device.move_to(target, v_m=v_m, a_m=a_m)
        self.robot.push_command()
        limit_s = timeout_s(target - start, v_m, a_m)
        what = f"{joint} move to {target:.3f} m"
        elapsed, seen_moving = 0.0, False
        while True:
            yield
            elapsed += self._dt[0]
            status = self.robot.get_status()[joint]
            motor, pos = status["motor"], float(status["pos"])
            moving = bool(motor["is_mg_moving"] or motor["is_moving"])
            seen_moving = seen_moving or moving
            if motor["in_guarded_event"]:
                return f"{what}: stopped on contact at {pos:.3f} m"
            if not moving and abs(pos - target) < JOINT_TOLERANCE_M:
                return None
            if not moving and (seen_moving or elapsed > START_GRACE_S):
                return (f"{what}: stopped at {pos:.3f} m" if seen_moving
                        else f"{what}: the joint did not start moving (at {pos:.3f} m)")
            if elapsed > limit_s:
                return f"{what} did not finish within {limit_s:.1f} s (at {pos:.3f} m)"

    def _base_waypoint(self, waypoint: tuple[float, float, float], profile: SpeedProfile) -> Ticks:
        """rotate_by, translate_by, rotate_by from the measured pose; re-measure and correct.

        The first drive to a waypoint faces the direction of travel, as the simulator's controller
        does: that is the drive the motion planner checked, and reversing instead would swing the arm,
        and what it holds, to the other side of the path. Corrections (and drives shorter than
        CORRECTION_MAX_M) may reverse when that turns less.
        """
        wx, wy, wtheta = waypoint
        for attempt in range(MAX_ATTEMPTS):
            pose = self.pose()
            distance = math.hypot(wx - pose.x, wy - pose.y)
            if distance > TRANSLATE_TOLERANCE_M / 2:
                travel = math.atan2(wy - pose.y, wx - pose.x)
                may_reverse = attempt > 0 or distance <= CORRECTION_MAX_M
                reverse = may_reverse and abs(wrap_angle(travel - pose.theta)) > math.pi / 2
                facing = wrap_angle(travel + math.pi) if reverse else travel
                reason = yield from self._rotate_to(facing, profile)
                if reason:
                    return reason
                pose = self.pose()
                distance = math.hypot(wx - pose.x, wy - pose.y)
                reason = yield from self._translate(-distance if reverse else distance, profile)
                if reason:
                    return reason
            reason = yield from self._rotate_to(wtheta, profile)
            if reason:
                return reason
            if within_thresholds(self.pose(), waypoint):
                return None
        pose = self.pose()
        return (f"not within {POSITION_THRESHOLD_M} m / {HEADING_THRESHOLD_RAD} rad of "
                f"({wx:.3f}, {wy:.3f}, {wtheta:.3f}) after {MAX_ATTEMPTS} attempts "
                f"(at {pose.x:.3f}, {pose.y:.3f}, {pose.theta:.3f})")

    def _rotate_to(self, heading: float, profile: SpeedProfile) -> Ticks:
        turn = wrap_angle(heading - self.pose().theta)
        if abs(turn) < ROTATE_TOLERANCE_RAD:
            return None
        self.robot.base.rotate_by(turn, v_r=profile.base_rad_s, a_r=profile.base_accel_rad_s2)
        self.robot.push_command()
        return (yield from self._wait_wheels(timeout_s(turn, profile.base_rad_s, profile.base_accel_rad_s2),
                                             f"rotate_by({turn:.3f} rad)"))

    def _translate(self, x_m: float, profile: SpeedProfile) -> Ticks:
        self.robot.base.translate_by(x_m, v_m=profile.base_m_s, a_m=profile.base_accel_m_s2)
        self.robot.push_command()
        return (yield from self._wait_wheels(timeout_s(x_m, profile.base_m_s, profile.base_accel_m_s2),
                                             f"translate_by({x_m:.3f} m)"))

    def _wait_wheels(self, limit_s: float, what: str) -> Ticks:
        """Until both wheel steppers' motion generators stopped (the waypoint loop then re-measures the pose)."""
        elapsed, seen_moving = 0.0, False
        while True:
            yield
            elapsed += self._dt[0]
            base = self.robot.get_status()["base"]
            wheels = (base["left_wheel"], base["right_wheel"])
            moving = any(w["is_mg_moving"] or w["is_moving"] for w in wheels)
            seen_moving = seen_moving or moving
            if any(w["in_guarded_event"] for w in wheels):
                return f"{what}: the base stopped on contact"
            if not moving and (seen_moving or elapsed > START_GRACE_S):
                return None if seen_moving else f"{what}: the base did not start moving"
            if elapsed > limit_s:
                return f"{what} did not finish within {limit_s:.1f} s"

    # -- the gripper -----------------------------------------------------------------

    def _gripper_target_m(self, cmd: m.RobotCommand) -> float | None:
        """The aperture the command closes or opens to (None: it leaves the gripper alone)."""
        if cmd.kind == "grip":
            obj = self._objects.get(cmd.object)
            width = sm.grip_width_m(obj) if obj is not None else sm.GRIPPER_MIN_M
            return max(sm.GRIPPER_MIN_M, width - GRIP_SQUEEZE_M)
        if cmd.kind == "ungrip":
            return cmd.trajectory.gripper_m if cmd.trajectory.gripper_m is not None else sm.GRIPPER_MAX_M
        return cmd.trajectory.gripper_m

    def _gripper_phase(self, cmd: m.RobotCommand, profile: SpeedProfile) -> Ticks:
        """Grip closes to the object's width (minus a squeeze); ungrip and gripper_m open to an aperture."""
        target = self._gripper_target_m(cmd)
        if target is None:
            return None
        gripper = self._gripper()
        rad_per_pct = abs(gripper.pct_to_world_rad(1.0) - gripper.pct_to_world_rad(0.0))
        v_r = profile.gripper_m_s / gripper.gripper_conversion.robotis_to_aperture_slope * rad_per_pct
        start = self._aperture_m(self.robot.get_status())
        self.robot.end_of_arm.move_to("stretch_gripper", self._aperture_to_pct(target), v_r=v_r,
                                      a_r=v_r / GRIPPER_RAMP_S)
        self.robot.push_command()
        limit_s = timeout_s(target - start, profile.gripper_m_s, profile.gripper_m_s / GRIPPER_RAMP_S)
        if cmd.kind == "grip":
            reason = yield from self._close_on(cmd.object, start, target, limit_s)
            if reason is None:
                self._held = (cmd.object, cmd.grasp_loc or 1)
            return reason
        reason = yield from self._open_to(target, limit_s)
        if reason is None and cmd.kind == "ungrip":
            self._held = None
        return reason

    def _gripper_stopped(self, still_s: list[float]) -> tuple[dict[str, Any], bool]:
        """The gripper's status, and whether its velocity stayed below stall speed for STILL_S."""
        status = self.robot.get_status()["end_of_arm"]["stretch_gripper"]
        slow = abs(float(status["vel"])) < float(self._gripper().params["stall_min_vel"])
        still_s[0] = still_s[0] + self._dt[0] if slow else 0.0
        return status, still_s[0] >= STILL_S

    def _open_to(self, target: float, limit_s: float) -> Ticks:
        elapsed, still = 0.0, [0.0]
        while True:
            yield
            elapsed += self._dt[0]
            status, stopped = self._gripper_stopped(still)
            aperture = float(status["gripper_conversion"]["aperture_m"])
            if stopped and abs(aperture - target) < APERTURE_TOLERANCE_M:
                return None
            if stopped and elapsed > START_GRACE_S:
                return f"gripper stopped at {aperture:.3f} m, not at {target:.3f} m"
            if elapsed > limit_s:
                return f"gripper did not reach {target:.3f} m within {limit_s:.1f} s (at {aperture:.3f} m)"

    def _close_on(self, name: str, start: float, target: float, limit_s: float) -> Ticks:
        """Succeeds only if the fingers moved and stopped on the object: short of the target, at its width, loaded."""
        width = target + GRIP_SQUEEZE_M
        elapsed, still = 0.0, [0.0]
        while True:
            yield
            elapsed += self._dt[0]
            status, stopped = self._gripper_stopped(still)
            if not stopped and elapsed <= limit_s:
                continue
            closed_m = start - float(status["gripper_conversion"]["aperture_m"])
            if elapsed <= START_GRACE_S and closed_m < GRIP_MIN_TRAVEL_M:
                continue  # not started yet
            aperture = float(status["gripper_conversion"]["aperture_m"])
            return grip_verdict(name, start, aperture, target, width, abs(float(status["effort"])))


register_backend("stretch", lambda opts: StretchBodyBackend.from_installed(opts.scene))

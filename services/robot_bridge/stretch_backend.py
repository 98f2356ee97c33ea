"""The real Stretch through Hello Robot's stretch_body (``pip install '.[stretch]'``).

The same interface as the simulator, mapped onto stretch_body's API (as of
hello-robot-stretch-body 0.7):

- ``Robot()``, ``startup()``; ``push_command()`` sends what the joints were told;
- ``base.translate_by(x_m, v_m)`` / ``base.rotate_by(x_r, v_r)``: metres / radians, relative;
- ``lift.move_to(x_m, v_m)``, ``arm.move_to(x_m, v_m)``: absolute metres;
- ``end_of_arm.move_to('stretch_gripper', pct)``: the gripper in stretch_body's unit-less
  "pct" (0: fingertips touching, about 70: 9 cm open; its GripperConversion is linear);
- ``get_status()``: ``base`` x/y/theta odometry (m, rad, since startup), ``lift``/``arm``
  ``pos`` (m), ``end_of_arm``/``stretch_gripper`` ``pos_pct``;
- ``base.set_velocity(v_m, w_r)``: used with zeros to halt; ``stop()`` shuts stretch_body
  down and is only called on close.

Base waypoints become rotate_by / translate_by / rotate_by segments computed from the
measured pose (odometry relative to the scene's start pose), and the robot is
re-measured after each waypoint and corrected while outside the thresholds.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Generator
from typing import Any

from services.bus import messages as m
from services.robot_bridge import stretch_model as sm
from services.robot_bridge.backend import BackendUnavailable, Outcome, RobotStatus
from services.robot_bridge.base_controller import (
    HEADING_THRESHOLD_RAD,
    POSITION_THRESHOLD_M,
    within_thresholds,
)
from services.robot_bridge.geometry import wrap_angle
from services.robot_bridge.safety import CommandContext
from services.scene.model import Scene

INSTALL_HINT = ("--backend stretch needs Hello Robot's stretch_body: pip install '.[stretch]' "
                "(or pip install hello-robot-stretch-body) on the robot's computer")

PCT_PER_M = 70.0 / 0.09
"""stretch_body's GripperConversion: 0 pct closed (0 m), 70 pct open (0.09 m), linear."""
GRIP_SQUEEZE_M = 0.01
"""A grip commands this much less than the object's width, so the fingers press on it."""
JOINT_TOLERANCE_M = 0.005
ROTATE_TOLERANCE_RAD = 0.01
TRANSLATE_TOLERANCE_M = 0.01
SETTLE_S = 5.0
"""Extra time a motion may take beyond distance / speed before it counts as failed."""
MAX_ATTEMPTS = 4

Ticks = Generator[None, None, str | None]


def aperture_to_pct(aperture_m: float) -> float:
    """Finger aperture in metres to stretch_body's gripper pct."""
    return aperture_m * PCT_PER_M


def pct_to_aperture(pct: float) -> float:
    """stretch_body's gripper pct to finger aperture in metres."""
    return pct / PCT_PER_M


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


class StretchBodyBackend:
    """Drives a stretch_body Robot (or anything with its API, e.g. a test fake) at the bridge's rate."""

    simulated = False

    def __init__(self, robot: Any, scene: Scene | None = None,
                 pose_source: Callable[[], m.BaseState | None] | None = None) -> None:
        self.robot = robot
        self.scene = scene
        start = scene.robot.pose if scene is not None else None
        self._origin = m.BaseState(x=start.x, y=start.y, theta=start.theta) if start else m.BaseState(0, 0, 0)
        self.pose_source = pose_source
        self._objects = {o.name: o for o in scene.objects} if scene else {}
        self._dt = [0.02]
        self._job: Generator[None, None, tuple[str, str]] | None = None
        self._command: m.RobotCommand | None = None
        self._outcomes: list[Outcome] = []
        self._held: tuple[str, int] | None = None

    @classmethod
    def from_installed(cls, scene: Scene | None) -> StretchBodyBackend:
        """A backend on the installed stretch_body, or BackendUnavailable saying what to install."""
        try:
            import stretch_body.robot  # type: ignore[import-not-found]
        except ImportError:
            raise BackendUnavailable(INSTALL_HINT) from None
        return cls(stretch_body.robot.Robot(), scene)

    # -- the backend interface -------------------------------------------------

    @property
    def busy(self) -> bool:
        return self._job is not None

    @property
    def command_id(self) -> str | None:
        return self._command.command_id if self._command is not None else None

    def start(self) -> None:
        if self.robot.startup() is False:
            raise BackendUnavailable("stretch_body could not start the robot (powered on and homed? "
                                     "run stretch_robot_home.py)")

    def close(self) -> None:
        self.stop("bridge shutting down")
        self.robot.stop()

    def execute(self, command: m.RobotCommand) -> None:
        if command.kind == "stop":
            self.stop(f"stop command {command.command_id}")
            self._outcomes.append(Outcome(command.command_id, "succeeded"))
            return
        self._command = command
        self._job = self._run(command)

    def step(self, dt_s: float) -> None:
        self._dt[0] = dt_s
        if self._job is None:
            return
        try:
            next(self._job)
        except StopIteration as done:
            self._finish(*done.value)

    def stop(self, reason: str) -> None:
        """Halt: zero base velocity, hold lift and arm where they are."""
        status = self.robot.get_status()
        self.robot.base.set_velocity(0.0, 0.0)
        self.robot.lift.move_to(float(status["lift"]["pos"]))
        self.robot.arm.move_to(float(status["arm"]["pos"]))
        self.robot.push_command()
        if self._job is not None:
            self._job.close()
            self._finish("stopped", reason)

    def state(self) -> RobotStatus:
        status = self.robot.get_status()
        pct = float(status["end_of_arm"]["stretch_gripper"]["pos_pct"])
        return RobotStatus(
            base=self.pose(status),
            arm=m.ArmState(lift_m=float(status["lift"]["pos"]), extension_m=float(status["arm"]["pos"]),
                           gripper_m=min(max(pct_to_aperture(pct), sm.GRIPPER_MIN_M), sm.GRIPPER_MAX_M)),
            held=self._held[0] if self._held else None, held_loc=self._held[1] if self._held else None,
            moving=self.busy, command_id=self.command_id or "")

    def outcomes(self) -> list[Outcome]:
        done, self._outcomes = self._outcomes, []
        return done

    def context(self, now_ns: int) -> CommandContext:
        """What the safety check knows: the scene's objects (mocap tells the planner if one is gone)."""
        state = self.state()
        return CommandContext(
            now_ns=now_ns, base=state.base, running_command_id=self.command_id, held=state.held,
            objects={name: len(o.affordances) for name, o in self._objects.items()},
            object_widths_m={name: sm.grip_width_m(o) for name, o in self._objects.items()},
            boundary=list(self.scene.environment.boundary) if self.scene is not None else None)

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

    # -- command execution -------------------------------------------------------

    def _finish(self, status: str, reason: str) -> None:
        assert self._command is not None
        self._outcomes.append(Outcome(self._command.command_id, status, reason))
        self._job = None
        self._command = None

    def _wait(self, done: Callable[[], bool], timeout_s: float, what: str) -> Ticks:
        elapsed = 0.0
        while not done():
            if elapsed > timeout_s:
                return f"{what} did not finish within {timeout_s:.1f} s"
            elapsed += self._dt[0]
            yield
        return None

    def _run(self, cmd: m.RobotCommand) -> Generator[None, None, tuple[str, str]]:
        traj = cmd.trajectory
        reason = yield from self._arm(traj.pre_arm, cmd.speeds)
        if reason:
            return "failed", f"pre_arm: {reason}"
        for index, waypoint in enumerate(traj.base):
            reason = yield from self._base_waypoint(waypoint, cmd.speeds)
            if reason:
                return "failed", f"base waypoint {index}: {reason}"
        phases = [self._arm(traj.arm, cmd.speeds), self._gripper(cmd)]
        if traj.gripper_first:
            phases.reverse()
        for phase in phases:
            reason = yield from phase
            if reason:
                return "failed", reason
        return "succeeded", ""

    def _arm(self, waypoints: list[tuple[float, float]], speeds: dict[str, float]) -> Ticks:
        """Each [z, d]: the joint that gains clearance first, as in the simulator."""
        for index, (z, d) in enumerate(waypoints):
            lift_now = float(self.robot.get_status()["lift"]["pos"])
            moves = [("lift", z, speeds.get("lift_m_s"), sm.LIFT_MAX_SPEED_M_S),
                     ("arm", d, speeds.get("arm_m_s"), sm.ARM_MAX_SPEED_M_S)]
            if z < lift_now:
                moves.reverse()
            for joint, target, cap, vmax in moves:
                device = getattr(self.robot, joint)
                start = float(self.robot.get_status()[joint]["pos"])
                if cap:
                    device.move_to(target, v_m=cap)
                else:
                    device.move_to(target)
                self.robot.push_command()
                reason = yield from self._wait(
                    lambda j=joint, t=target: abs(self._joint_m(j) - t) < JOINT_TOLERANCE_M,
                    abs(target - start) / (cap or vmax) + SETTLE_S, f"{joint} move to {target:.3f} m")
                if reason:
                    return f"arm waypoint {index}: {reason}"
        return None

    def _joint_m(self, joint: str) -> float:
        return float(self.robot.get_status()[joint]["pos"])

    def _base_waypoint(self, waypoint: tuple[float, float, float], speeds: dict[str, float]) -> Ticks:
        """rotate_by, translate_by, rotate_by from the measured pose; re-measure and correct."""
        wx, wy, wtheta = waypoint
        v_m, v_r = speeds.get("base_m_s"), speeds.get("base_rad_s")
        for _attempt in range(MAX_ATTEMPTS):
            pose = self.pose()
            distance = math.hypot(wx - pose.x, wy - pose.y)
            if distance > TRANSLATE_TOLERANCE_M / 2:
                travel = math.atan2(wy - pose.y, wx - pose.x)
                reverse = abs(wrap_angle(travel - pose.theta)) > math.pi / 2
                facing = wrap_angle(travel + math.pi) if reverse else travel
                reason = yield from self._rotate_to(facing, v_r)
                if reason:
                    return reason
                pose = self.pose()
                distance = math.hypot(wx - pose.x, wy - pose.y)
                reason = yield from self._translate(-distance if reverse else distance, (wx, wy), v_m)
                if reason:
                    return reason
            reason = yield from self._rotate_to(wtheta, v_r)
            if reason:
                return reason
            if within_thresholds(self.pose(), waypoint):
                return None
        pose = self.pose()
        return (f"not within {POSITION_THRESHOLD_M} m / {HEADING_THRESHOLD_RAD} rad of "
                f"({wx:.3f}, {wy:.3f}, {wtheta:.3f}) after {MAX_ATTEMPTS} attempts "
                f"(at {pose.x:.3f}, {pose.y:.3f}, {pose.theta:.3f})")

    def _rotate_to(self, heading: float, v_r: float | None) -> Ticks:
        turn = wrap_angle(heading - self.pose().theta)
        if abs(turn) < ROTATE_TOLERANCE_RAD:
            return None
        if v_r:
            self.robot.base.rotate_by(turn, v_r=v_r)
        else:
            self.robot.base.rotate_by(turn)
        self.robot.push_command()
        return (yield from self._wait(
            lambda: abs(wrap_angle(heading - self.pose().theta)) < ROTATE_TOLERANCE_RAD,
            abs(turn) / (v_r or sm.BASE_MAX_RATE_RAD_S) + SETTLE_S, f"rotate_by({turn:.3f} rad)"))

    def _translate(self, x_m: float, goal: tuple[float, float], v_m: float | None) -> Ticks:
        if v_m:
            self.robot.base.translate_by(x_m, v_m=v_m)
        else:
            self.robot.base.translate_by(x_m)
        self.robot.push_command()

        def arrived() -> bool:
            pose = self.pose()
            return math.hypot(goal[0] - pose.x, goal[1] - pose.y) < TRANSLATE_TOLERANCE_M

        return (yield from self._wait(arrived, abs(x_m) / (v_m or sm.BASE_MAX_SPEED_M_S) + SETTLE_S,
                                      f"translate_by({x_m:.3f} m)"))

    def _gripper(self, cmd: m.RobotCommand) -> Ticks:
        """Grip closes to the object's width (minus a squeeze); ungrip and gripper_m open to an aperture.

        The real gripper has no grasp sensing here, so a grip succeeds once the fingers
        stop; mocap tells the planner whether the object actually came along.
        """
        if cmd.kind == "grip":
            obj = self._objects.get(cmd.object)
            width = sm.grip_width_m(obj) if obj is not None else sm.GRIPPER_MIN_M
            target = max(sm.GRIPPER_MIN_M, width - GRIP_SQUEEZE_M)
        elif cmd.kind == "ungrip":
            target = cmd.trajectory.gripper_m if cmd.trajectory.gripper_m is not None else sm.GRIPPER_MAX_M
        elif cmd.trajectory.gripper_m is not None:
            target = cmd.trajectory.gripper_m
        else:
            return None
        self.robot.end_of_arm.move_to("stretch_gripper", aperture_to_pct(target))
        self.robot.push_command()
        last: list[float] = []

        def settled() -> bool:
            pct = float(self.robot.get_status()["end_of_arm"]["stretch_gripper"]["pos_pct"])
            last.append(pct)
            # closing on an object never reaches the target: done when the fingers stop moving
            return abs(pct_to_aperture(pct) - target) < JOINT_TOLERANCE_M or (
                len(last) >= 10 and max(last[-10:]) - min(last[-10:]) < 0.5)

        reason = yield from self._wait(settled, SETTLE_S, "gripper")
        if reason:
            return reason
        if cmd.kind == "grip":
            self._held = (cmd.object, cmd.grasp_loc or 1)
        elif cmd.kind == "ungrip":
            self._held = None
        return None

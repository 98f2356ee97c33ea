"""The differential-drive base and its "drive then align" waypoint controller (paper III-D, IV-A).

The base is integrated with speed and acceleration limits. To reach a waypoint the
controller turns to face it, drives with a feedback-linearisation controller on a
point a distance L ahead of the axle (behind it when reversing), then turns in place
to the waypoint heading. It is aligned when position and heading are within their
thresholds; if a rotation in place slid the base out of the position threshold it
corrects, approaching in whichever direction needs the smaller final turn, so each
correction turns (and slides) less than the one before. The first drive to a waypoint,
unless it is shorter than ``CORRECTION_MAX_M``, faces the direction of travel: that is the
drive the motion planner checked (services/motion/drive.py), and reversing instead swings
the arm, and what it holds, to the other side of the path.

Controllers are generators: each ``next()`` is one control tick of ``dt_s``; the
generator's return value is None on success or the reason it failed.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np

from services.kernel import messages as m
from services.kernel import stretch as sm
from services.kernel.pose import wrap_angle
from services.robot_bridge.faults import FaultModel

Ticks = Generator[None, None, str | None]

POSITION_THRESHOLD_M = 0.02
HEADING_THRESHOLD_RAD = 0.03
FACE_TOLERANCE_RAD = 0.05
"""Turn to face the goal before driving if the heading is off by more than this."""
FINE_POSITION_M = 0.002
FINE_HEADING_RAD = 0.002
LOOKAHEAD_M = 0.10
"""L: the controlled point's distance ahead of the axle."""
GAIN_POSITION = 2.0
GAIN_HEADING = 3.0
MAX_ATTEMPTS = 8
CORRECTION_MAX_M = 0.05
"""A first drive up to this long (to a waypoint the base is already close to) may reverse when that
turns less, as corrections may; a longer one is the planner's drive and goes forward."""
MIN_DRIVE_TIMEOUT_S = 10.0


@dataclass
class DriveLimits:
    """Speed and acceleration limits of the base (caps from a command may lower the speeds)."""

    speed_m_s: float = sm.BASE_MAX_SPEED_M_S
    rate_rad_s: float = sm.BASE_MAX_RATE_RAD_S
    accel_m_s2: float = sm.BASE_MAX_ACCEL_M_S2
    angular_accel_rad_s2: float = sm.BASE_MAX_ANGULAR_ACCEL_RAD_S2


class DiffDrive:
    """Kinematic differential-drive base: pose, current speeds, and the drift of turning in place."""

    def __init__(self, x: float, y: float, theta: float, faults: FaultModel) -> None:
        self.x, self.y, self.theta = x, y, theta
        self.v_m_s = 0.0
        self.w_rad_s = 0.0
        self.faults = faults
        self.limits = DriveLimits()

    @property
    def pose(self) -> m.BaseState:
        return m.BaseState(x=self.x, y=self.y, theta=self.theta)

    @property
    def moving(self) -> bool:
        return self.v_m_s != 0.0 or self.w_rad_s != 0.0

    def halt(self) -> None:
        """Stop dead (an emergency stop; the simulator allows it)."""
        self.v_m_s = self.w_rad_s = 0.0

    def step(self, v_m_s: float, w_rad_s: float, dt_s: float) -> None:
        """Move toward the commanded speeds within the limits, then integrate one tick."""
        lim = self.limits
        v_m_s = float(np.clip(v_m_s, -lim.speed_m_s, lim.speed_m_s))
        w_rad_s = float(np.clip(w_rad_s, -lim.rate_rad_s, lim.rate_rad_s))
        self.v_m_s += float(np.clip(v_m_s - self.v_m_s, -lim.accel_m_s2 * dt_s, lim.accel_m_s2 * dt_s))
        self.w_rad_s += float(np.clip(w_rad_s - self.w_rad_s, -lim.angular_accel_rad_s2 * dt_s,
                                      lim.angular_accel_rad_s2 * dt_s))
        turned = self.w_rad_s * dt_s
        mid = self.theta + turned / 2.0
        forward = self.v_m_s * dt_s
        if abs(self.v_m_s) < 1e-3:
            forward += self.faults.rotation_drift_m(turned)  # the Stretch does not turn exactly in place
        self.x += forward * math.cos(mid)
        self.y += forward * math.sin(mid)
        self.theta = wrap_angle(self.theta + turned)


def _profile(error: float, vmax: float, accel: float, gain: float) -> float:
    """Speed toward a goal ``error`` away that can still stop in time (and settles exponentially)."""
    return min(vmax, math.sqrt(2.0 * accel * error), gain * error)


def _settle(drive: DiffDrive, dt_s: float) -> Generator[None, None, None]:
    """Brake to a standstill within the acceleration limits."""
    while drive.moving:
        drive.step(0.0, 0.0, dt_s)
        if abs(drive.v_m_s) < 1e-4 and abs(drive.w_rad_s) < 1e-4:
            drive.halt()
        yield


def rotate_to(drive: DiffDrive, heading_rad: float, dt: list[float]) -> Ticks:
    """Turn in place to a heading (dt[0] is the current tick length, set by the caller)."""
    lim = drive.limits
    timeout_s = abs(wrap_angle(heading_rad - drive.theta)) / lim.rate_rad_s + MIN_DRIVE_TIMEOUT_S
    elapsed = 0.0
    while True:
        error = wrap_angle(heading_rad - drive.theta)
        if abs(error) < FINE_HEADING_RAD:
            break
        if elapsed > timeout_s:
            return f"base did not turn to {heading_rad:.3f} rad within {timeout_s:.1f} s"
        rate = _profile(abs(error), lim.rate_rad_s, lim.angular_accel_rad_s2, GAIN_HEADING)
        drive.step(0.0, math.copysign(rate, error), dt[0])
        elapsed += dt[0]
        yield
    yield from _settle(drive, dt[0])
    return None


def drive_to(drive: DiffDrive, goal: np.ndarray, reverse: bool, dt: list[float]) -> Ticks:
    """Feedback linearisation: steer the point L ahead (behind, reversing) to goal + L * direction."""
    lim = drive.limits
    axle = np.array([drive.x, drive.y])
    distance = float(np.linalg.norm(goal - axle))
    direction = (goal - axle) / distance if distance > 1e-9 else np.array([math.cos(drive.theta),
                                                                           math.sin(drive.theta)])
    lookahead = -LOOKAHEAD_M if reverse else LOOKAHEAD_M
    target = goal + LOOKAHEAD_M * direction
    timeout_s = distance / lim.speed_m_s + MIN_DRIVE_TIMEOUT_S
    elapsed = 0.0
    while True:
        c, s = math.cos(drive.theta), math.sin(drive.theta)
        point = np.array([drive.x + lookahead * c, drive.y + lookahead * s])
        error = target - point
        norm = float(np.linalg.norm(error))
        if norm < FINE_POSITION_M / 2.0:
            break
        if elapsed > timeout_s:
            return f"base did not reach ({goal[0]:.3f}, {goal[1]:.3f}) within {timeout_s:.1f} s"
        speed = _profile(norm, lim.speed_m_s, lim.accel_m_s2, GAIN_POSITION)
        px, py = error / norm * speed
        v = c * px + s * py
        w = (-s * px + c * py) / lookahead
        scale = max(1.0, abs(v) / lim.speed_m_s, abs(w) / lim.rate_rad_s)
        drive.step(v / scale, w / scale, dt[0])
        elapsed += dt[0]
        yield
    yield from _settle(drive, dt[0])
    return None


def within_thresholds(pose: m.BaseState, waypoint: tuple[float, float, float]) -> bool:
    """The paper's "aligned": position and heading both within their thresholds."""
    return (math.hypot(pose.x - waypoint[0], pose.y - waypoint[1]) <= POSITION_THRESHOLD_M
            and abs(wrap_angle(pose.theta - waypoint[2])) <= HEADING_THRESHOLD_RAD)


def go_to_waypoint(drive: DiffDrive, waypoint: tuple[float, float, float], dt: list[float],
                   backing_out: bool = False) -> Ticks:
    """Face, drive, align; correct while out of the thresholds (bounded attempts).

    backing_out: the base stands against an obstacle, so the first drive goes the way the base
    already points, reversing if the waypoint is behind it: turning in place first would sweep
    its corners through what it touches.
    """
    faults = drive.faults
    wx, wy, wtheta = waypoint
    for attempt in range(MAX_ATTEMPTS):
        goal = np.array([wx, wy]) + faults.position_offset()
        heading = wtheta + faults.align_offset()
        axle = np.array([drive.x, drive.y])
        delta = goal - axle
        if float(np.linalg.norm(delta)) > FINE_POSITION_M:
            travel = math.atan2(delta[1], delta[0])
            forward_turns = abs(wrap_angle(travel - drive.theta)) + abs(wrap_angle(heading - travel))
            back = travel + math.pi
            reverse_turns = abs(wrap_angle(back - drive.theta)) + abs(wrap_angle(heading - back))
            if backing_out and attempt == 0:
                reverse = abs(wrap_angle(travel - drive.theta)) > math.pi / 2
            else:
                may_reverse = attempt > 0 or float(np.linalg.norm(delta)) <= CORRECTION_MAX_M
                reverse = may_reverse and reverse_turns < forward_turns
            facing = back if reverse else travel
            if abs(wrap_angle(facing - drive.theta)) > FACE_TOLERANCE_RAD:
                reason = yield from rotate_to(drive, facing, dt)
                if reason:
                    return reason
            reason = yield from drive_to(drive, goal, reverse, dt)
            if reason:
                return reason
        reason = yield from rotate_to(drive, heading, dt)
        if reason:
            return reason
        if within_thresholds(drive.pose, waypoint):
            return None
    pose = drive.pose
    return (f"base did not align to waypoint ({wx:.3f}, {wy:.3f}, {wtheta:.3f}) within "
            f"{POSITION_THRESHOLD_M} m / {HEADING_THRESHOLD_RAD} rad after {MAX_ATTEMPTS} attempts "
            f"(at {pose.x:.3f}, {pose.y:.3f}, {pose.theta:.3f})")


def follow_waypoints(drive: DiffDrive, waypoints: list[tuple[float, float, float]], dt: list[float],
                     backing_out: bool = False) -> Ticks:
    """Visit base waypoints in order; ``backing_out``: the first leg that moves backs away (see go_to_waypoint)."""
    for index, waypoint in enumerate(waypoints):
        moves = math.hypot(waypoint[0] - drive.x, waypoint[1] - drive.y) > FINE_POSITION_M
        reason = yield from go_to_waypoint(drive, waypoint, dt, backing_out=backing_out and moves)
        if reason:
            return f"base waypoint {index}: {reason}"
        backing_out = backing_out and not moves
    return None

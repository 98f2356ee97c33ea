"""Is the real Stretch ready to be commanded? Read from stretch_body's own status, with what to do when not.

``tamp bridge --backend stretch --check`` prints this report and exits 0 (ready) or 1 (not);
the bridge runs the same check at start and again while idle, and refuses every command with
the reasons until they are gone. Each reason is one line: what is wrong, then what to do.

It also puts each joint's range next to the planner's model of the Stretch
(services.kernel.stretch) and the speed profile next to the fastest stretch_body allows,
since the robot silently clips both: a planner that assumes more range plans reaches the
robot will refuse, and a profile above the robot's maximum would make timeouts too short.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from services.kernel import stretch as sm
from services.kernel.speed_profile import SpeedProfile

NOT_STARTED = ("startup failed: stretch_body could not start the robot (see its messages above): power it on, "
               "and run stretch_free_robot_process.py if another process holds it, then restart the bridge")
NOT_HOMED = "not homed: run stretch_robot_home.py"
RUNSTOP = "runstop: the runstop is active: press the runstop button to release it"


@dataclass
class Preflight:
    """The report: table rows (what, value) and the reasons the robot is not ready (empty: ready)."""

    rows: list[tuple[str, str]] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    """Things worth knowing that do not stop the robot (a narrower range, a clipped speed)."""

    @property
    def ready(self) -> bool:
        return not self.reasons

    def text(self) -> str:
        """The table, then the notes, then one line per reason and the verdict."""
        width = max(len(what) for what, _ in self.rows) if self.rows else 0
        lines = [f"{what:<{width}}  {value}" for what, value in self.rows]
        lines += [f"note: {note}" for note in self.notes]
        lines += self.reasons
        lines.append("ready" if self.ready else "not ready")
        return "\n".join(lines)


def robot_max_profile(robot: Any) -> SpeedProfile:
    """The fastest stretch_body will move each joint (its ``motion.max`` parameters), as a profile."""
    base, lift, arm = robot.base.params, robot.lift.params, robot.arm.params
    half_track_m = base["wheel_separation_m"] / 2.0
    return SpeedProfile(
        base_m_s=base["motion"]["max"]["vel_m"], base_accel_m_s2=base["motion"]["max"]["accel_m"],
        base_rad_s=base["motion"]["max"]["vel_m"] / half_track_m,
        base_accel_rad_s2=base["motion"]["max"]["accel_m"] / half_track_m,
        lift_m_s=lift["motion"]["max"]["vel_m"], lift_accel_m_s2=lift["motion"]["max"]["accel_m"],
        arm_m_s=arm["motion"]["max"]["vel_m"], arm_accel_m_s2=arm["motion"]["max"]["accel_m"],
        gripper_m_s=sm.GRIPPER_SPEED_M_S)


def effective_profile(robot: Any, profile: SpeedProfile) -> tuple[SpeedProfile, list[str]]:
    """The profile as the robot will really move (stretch_body clips at its maximum), and what was clipped."""
    limit = robot_max_profile(robot)
    clipped: dict[str, float] = {}
    notes = []
    for name, value in profile.as_dict().items():
        cap = getattr(limit, name)
        if value > cap + 1e-9:
            clipped[name] = cap
            notes.append(f"speed profile {name} {value:g} is above stretch_body's maximum {cap:.3g}: "
                         f"the robot moves at {cap:.3g} and the timeouts assume it")
    return replace(profile, **clipped), notes


def gripper_range_m(robot: Any) -> tuple[float, float]:
    """The finger apertures the gripper servo's soft limits allow (closed past touching counts as 0 m)."""
    gripper = robot.end_of_arm.get_joint("stretch_gripper")
    apertures = sorted(gripper.gripper_conversion.robotis_to_aperture(gripper.world_rad_to_pct(r))
                       for r in gripper.get_soft_motion_limits())
    return max(apertures[0], 0.0), apertures[1]


def _range_row(name: str, robot_range: tuple[float, float], planner: tuple[float, float],
               notes: list[str]) -> tuple[str, str]:
    lo, hi = robot_range
    text = f"{lo:.3f}..{hi:.3f} m (planner {planner[0]:.3f}..{planner[1]:.3f} m)"
    if lo > planner[0] + 1e-3 or hi < planner[1] - 1e-3:
        notes.append(f"{name} range {lo:.3f}..{hi:.3f} m is narrower than the planner's "
                     f"{planner[0]:.3f}..{planner[1]:.3f} m: targets outside it are refused")
    return f"{name} range", text


def check_robot(robot: Any, started: bool, profile: SpeedProfile, startup_error: str = "") -> Preflight:
    """Read the robot's state through stretch_body and say whether it may be commanded."""
    from stretch_body.version import __version__

    report = Preflight()
    report.rows.append(("stretch_body", __version__))
    report.rows.append(("startup", "ok" if started else f"failed {startup_error}".strip()))
    if not started:
        report.reasons.append(NOT_STARTED)
        return report
    status = robot.get_status()
    pimu = status["pimu"]
    homed = bool(robot.is_homed())
    report.rows.append(("homed", "yes" if homed else "no"))
    if not homed:
        report.reasons.append(NOT_HOMED)
    runstop = bool(pimu["runstop_event"])
    report.rows.append(("runstop", "active" if runstop else "released"))
    if runstop:
        report.reasons.append(RUNSTOP)
    voltage_v, alert_v = float(pimu["voltage"]), float(robot.pimu.config["low_voltage_alert"])
    report.rows.append(("battery", f"{voltage_v:.1f} V (low below {alert_v:.1f} V)"))
    if voltage_v < alert_v or pimu.get("low_voltage_alert"):
        report.reasons.append(f"battery low: {voltage_v:.1f} V, below {alert_v:.1f} V: plug in the charger")
    report.rows.append(_range_row("lift", tuple(robot.lift.get_soft_motion_limits()),
                                  (sm.LIFT_MIN_M, sm.LIFT_MAX_M), report.notes))
    report.rows.append(_range_row("arm", tuple(robot.arm.get_soft_motion_limits()),
                                  (sm.ARM_MIN_M, sm.ARM_MAX_M), report.notes))
    report.rows.append(_range_row("gripper", gripper_range_m(robot), (sm.GRIPPER_MIN_M, sm.GRIPPER_MAX_M),
                                  report.notes))
    effective, clipped = effective_profile(robot, profile)
    report.notes += clipped
    e = effective
    report.rows.append(("speed profile", f"base {e.base_m_s:.3g} m/s {e.base_accel_m_s2:.3g} m/s2, "
                        f"{e.base_rad_s:.3g} rad/s {e.base_accel_rad_s2:.3g} rad/s2; "
                        f"lift {e.lift_m_s:.3g} m/s {e.lift_accel_m_s2:.3g} m/s2; "
                        f"arm {e.arm_m_s:.3g} m/s {e.arm_accel_m_s2:.3g} m/s2; gripper {e.gripper_m_s:.3g} m/s"))
    return report

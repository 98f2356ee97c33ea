"""The simulated Stretch: base, lift, arm and gripper controllers acting on a world of scene objects.

A command becomes a generator of control ticks (see base_controller): ``step``
advances it by one tick, so the whole simulation is a deterministic function of
the scene, the fault seed, the commands and the tick length. While a push command runs
(its step is ``push TOOL loc OBJ``), every tick the held tool's tip slides OBJ
(world.SimWorld.push, the model in push_model.py).
"""

from __future__ import annotations

import numpy as np

from services.kernel import messages as m
from services.kernel import stretch as sm
from services.kernel.pose import Frame, yaw_matrix
from services.kernel.scene import Scene, SimFaults
from services.kernel.speed_profile import SpeedProfile
from services.robot_bridge.arm_controller import ArmJoints, follow_arm_waypoints, move_joint
from services.robot_bridge.backend import (
    CommandRunner,
    Job,
    RobotStatus,
    Ticks,
    arm_and_gripper,
    register_backend,
)
from services.robot_bridge.base_controller import (
    HEADING_THRESHOLD_RAD,
    POSITION_THRESHOLD_M,
    DiffDrive,
    DriveLimits,
    follow_waypoints,
)
from services.robot_bridge.contact import (
    ContactMonitor,
    RobotPose,
    collision_message,
    collision_reason,
    sim_roles,
)
from services.robot_bridge.events import ScheduledEvent
from services.robot_bridge.faults import FaultModel
from services.robot_bridge.push_model import Pushed, PushRun
from services.robot_bridge.safety import CommandContext
from services.robot_bridge.world import SimWorld

GRASP_TOLERANCE_M = 0.03
"""The gripper point must be this close to the object's grasp point for a grip to hold."""


class SimStretch(CommandRunner):
    """A kinematic Stretch in a simulated world (the default backend)."""

    simulated = True

    def __init__(self, scene: Scene | None, faults: SimFaults | None = None) -> None:
        super().__init__()
        self.scene = scene
        self.world = SimWorld(scene) if scene is not None else None
        faults = faults if faults is not None else (scene.sim if scene is not None else SimFaults())
        start = scene.robot.pose if scene is not None else None
        self.drive = DiffDrive(start.x if start else 0.0, start.y if start else 0.0,
                               start.theta if start else 0.0,
                               FaultModel(faults, POSITION_THRESHOLD_M, HEADING_THRESHOLD_RAD))
        self.joints = ArmJoints.stretch()
        self.profile = SpeedProfile.of_scene(scene)
        """What every motion moves at: the planner's speeds, or the scene's robot.speed_profile."""
        self._speeds: dict[str, float] = {}
        self._dt = [0.02]
        self.grip_fails: set[str] = set()
        self.contact = ContactMonitor(scene) if scene is not None else None
        self._collisions: list[m.Collision] = []
        self._push: PushRun | None = None
        """The running push command's noise and progress (None: the command is no push)."""
        self.pushed: list[Pushed] = []
        """What the running (or last) push command moved, tick by tick."""

    # -- the backend interface -------------------------------------------------

    not_ready: list[str] = []
    """A simulator is always ready."""

    def start(self) -> None:
        """Nothing to connect to."""

    def report(self) -> str:
        return f"simulated Stretch, scene {self.scene.name if self.scene else '(from tamp/scene)'}"

    def refusal(self, command: m.RobotCommand) -> str | None:
        """The safety check knows the simulator's limits: nothing more to refuse."""
        return None

    def observe(self, world: m.WorldState) -> None:
        """The simulator is the truth mocap sees: nothing to learn from it."""

    def simulation(self) -> SimStretch:
        return self

    def close(self) -> None:
        self.stop("bridge shutting down")

    def execute(self, command: m.RobotCommand) -> None:
        """Start a checked command (a stop ends the running one at once)."""
        if command.kind == "stop":
            self.stop(f"stop command {command.command_id}")
            self._acknowledge(command)
            return
        profile = self.profile.capped(command.speeds)
        self.drive.limits = DriveLimits(speed_m_s=profile.base_m_s, rate_rad_s=profile.base_rad_s,
                                        accel_m_s2=profile.base_accel_m_s2,
                                        angular_accel_rad_s2=profile.base_accel_rad_s2)
        self.joints.lift.max_accel_m_s2 = profile.lift_accel_m_s2
        self.joints.arm.max_accel_m_s2 = profile.arm_accel_m_s2
        self._speeds = {"lift_m_s": profile.lift_m_s, "arm_m_s": profile.arm_m_s,
                        "gripper_m_s": profile.gripper_m_s}
        self._push = self._push_run(command)
        if self._push is not None:
            self.pushed = []
        self._begin(command, self._run(command))

    def step(self, dt_s: float) -> None:
        """One control tick: advance the running command, carry the held object."""
        self._dt[0] = dt_s
        # the contact this tick makes is judged under the command that made it; while idle, under the last
        # one: after a gofromto the open fingers stay around the object its grip will close on
        moved_by = self._command or self._last_command
        pushing = self._command if self._push is not None else None
        tip_before = self.world.tip_point() if pushing is not None and self.world is not None else None
        self._advance()
        self._carry()
        if pushing is not None and tip_before is not None:
            self._push_with_tip(pushing.object, tip_before)
        self._check_contact(moved_by)

    def stop(self, reason: str) -> None:
        """Halt every joint now; the running command ends as stopped."""
        self.drive.halt()
        self.joints.halt()
        self._abort(reason)

    def state(self) -> RobotStatus:
        grasp = self.world.grasp if self.world is not None else None
        return RobotStatus(
            base=self.drive.pose,
            arm=m.ArmState(lift_m=self.joints.lift.position_m, extension_m=self.joints.arm.position_m,
                           gripper_m=self.joints.gripper.position_m),
            held=grasp.name if grasp else None, held_loc=grasp.loc if grasp else None,
            moving=self.busy or self.drive.moving or self.joints.moving,
            command_id=self.command_id or "")

    def collisions(self) -> list[m.Collision]:
        """Collisions found since the last call, in order (the bridge publishes them)."""
        done, self._collisions = self._collisions, []
        return done

    # -- what the bridge needs beyond the interface ----------------------------

    def context(self, now_ns: int) -> CommandContext:
        """What the safety check needs to know about the robot and the world now."""
        objects: dict[str, int] = {}
        widths: dict[str, float] = {}
        if self.world is not None:
            for name, body in self.world.bodies.items():
                if body.present:
                    objects[name] = len(body.spec.affordances)
                    widths[name] = sm.grip_width_m(body.spec)
        state = self.state()
        return CommandContext(now_ns=now_ns, base=state.base, running_command_id=self.command_id,
                              held=state.held, objects=objects, object_widths_m=widths,
                              boundary=list(self.scene.environment.boundary) if self.scene else None)

    def truth(self) -> tuple[m.Pose, list[m.TruthBody]]:
        """Ground truth: the robot's 3-D pose and every body."""
        pose = self.drive.pose
        robot = Frame.from_base(pose).pose()
        return robot, self.world.truth_bodies() if self.world is not None else []

    def gripper_frame(self) -> Frame:
        """The gripper point, turned with the base."""
        return self._gripper_frame_at(self.drive.pose, self.joints.lift.position_m, self.joints.arm.position_m)

    @staticmethod
    def _gripper_frame_at(base: m.BaseState, lift_m: float, extension_m: float) -> Frame:
        point = sm.gripper_position(base, lift_m, extension_m)
        return Frame(yaw_matrix(base.theta), np.asarray(point, dtype=float))

    def apply_event(self, event: ScheduledEvent) -> str:
        """Apply an injected world event; returns the line to log."""
        text = event.describe()
        if self.world is None or event.object not in self.world.bodies:
            return f"{text}: ignored, no such object"
        body = self.world.bodies[event.object]
        if event.kind == "move" and event.position is not None:
            if self.world.forget_grasp_of(event.object):
                text += " (taken out of the gripper)"
            body.frame = Frame(body.frame.R, np.asarray(event.position, dtype=float))
        elif event.kind == "remove":
            body.present = False
            if self.world.forget_grasp_of(event.object):
                text += " (it was in the gripper)"
        elif event.kind == "spill":
            lost = sorted(body.has)
            body.has.clear()
            text += f" (lost {', '.join(lost) or 'nothing'})"
        elif event.kind == "grip_fail":
            self.grip_fails.add(event.object)
        return text

    # -- command execution -------------------------------------------------------

    def _finish(self, status: str, reason: str) -> None:
        super()._finish(status, reason)
        self.drive.limits = DriveLimits()

    def _check_contact(self, moved_by: m.RobotCommand | None) -> None:
        """The robot's URDF links against the world (contact.py): a collision stops it and fails the command."""
        if self.contact is None or self.world is None:
            return
        status = self.state()
        hits = self.contact.check(RobotPose.of(status.base, status.arm), self.world.bodies,
                                  sim_roles(self.world, moved_by))
        if not hits:
            return
        self._collisions += [collision_message(h, status.base, status.arm, self.command_id or "") for h in hits]
        self.drive.halt()
        self.joints.halt()
        if self._job is not None:
            self._job.close()
            self._finish("failed", collision_reason(hits[0]))

    def _carry(self) -> None:
        if self.world is not None:
            self.world.follow(self.gripper_frame())

    def _push_run(self, cmd: m.RobotCommand) -> PushRun | None:
        """A push command's run: its noise, drawn now (once per command), and where its waypoints put the tip."""
        if cmd.step is None or cmd.step.kind != "push" or self.world is None:
            return None
        return PushRun(noise=self.drive.faults.push_noise(), tip_ends=self._tip_at_waypoints(cmd.trajectory))

    def _tip_at_waypoints(self, traj: m.Trajectory) -> list[np.ndarray]:
        """Where the held tool's tip is at each waypoint (pre_arm, base, arm, in execution order).

        The push noise needs how far the push goes before it is over (push_model.py); the
        waypoints say it, up to the controllers' thresholds.
        """
        tip = self.world.tip_in_gripper() if self.world is not None else None
        if tip is None:
            return []
        base, joints = self.drive.pose, (self.joints.lift.position_m, self.joints.arm.position_m)
        poses = [(base, z_d) for z_d in traj.pre_arm]
        joints = traj.pre_arm[-1] if traj.pre_arm else joints
        poses += [(m.BaseState(x=x, y=y, theta=theta), joints) for x, y, theta in traj.base]
        base = poses[-1][0] if traj.base else base
        poses += [(base, z_d) for z_d in traj.arm]
        return [self._gripper_frame_at(b, z, d).apply(tip) for b, (z, d) in poses]

    def _push_with_tip(self, name: str, tip_before: np.ndarray) -> None:
        """This tick's push: the tip moved from ``tip_before`` to where the gripper carried it now."""
        assert self.world is not None and self._push is not None
        tip_after = self.world.tip_point()
        if tip_after is None or not name:
            return
        pushed = self.world.push(name, tip_before, tip_after, self._push)
        if pushed is not None:
            self.pushed.append(pushed)

    def _run(self, cmd: m.RobotCommand) -> Job:
        """pre_arm, base, then arm and gripper in the order the trajectory asks."""
        traj, dt, speeds = cmd.trajectory, self._dt, self._speeds
        reason = yield from follow_arm_waypoints(self.joints, traj.pre_arm, dt, speeds)
        if reason:
            return "failed", f"pre_arm: {reason}"
        # a robot standing against an obstacle backs away from it rather than turning in place into it
        backing_out = self.contact is not None and self.contact.colliding
        reason = yield from follow_waypoints(self.drive, traj.base, dt, backing_out=backing_out)
        if reason:
            return "failed", reason
        reason = yield from arm_and_gripper(traj, self._arm_phase(cmd), self._gripper_phase(cmd))
        return ("failed", reason) if reason else ("succeeded", "")

    def _arm_phase(self, cmd: m.RobotCommand) -> Ticks:
        reason = yield from follow_arm_waypoints(self.joints, cmd.trajectory.arm, self._dt, self._speeds)
        if reason:
            return reason
        if cmd.effect:
            self._carry()
            if self.world is None:
                return "no scene loaded, so no affordance effects"
            return self.world.apply_effect(cmd.effect)
        return None

    def _gripper_phase(self, cmd: m.RobotCommand) -> Ticks:
        cap = self._speeds.get("gripper_m_s")
        if cmd.kind == "grip":
            return (yield from self._grip(cmd))
        if cmd.kind == "ungrip":
            target = cmd.trajectory.gripper_m if cmd.trajectory.gripper_m is not None else sm.GRIPPER_MAX_M
            reason = yield from move_joint(self.joints.gripper, target, self._dt, cap)
            if self.world is not None:
                self.world.release()
            return reason
        if cmd.trajectory.gripper_m is not None:
            return (yield from move_joint(self.joints.gripper, cmd.trajectory.gripper_m, self._dt, cap))
        return None

    def _grip(self, cmd: m.RobotCommand) -> Ticks:
        """Close on the object if the gripper is at its grasp point; the object is held from then on."""
        world, name = self.world, cmd.object
        if world is None or not world.present(name):
            return f"grip {name}: it is no longer there"
        if name in self.grip_fails:
            self.grip_fails.discard(name)
            return f"grip {name}: the object slipped out of the gripper (injected grip_fail)"
        loc = cmd.grasp_loc or 1
        gripper = self.gripper_frame().t
        grasp = world.grasp_point(name, loc)
        distance = world.grasp_miss_m(name, loc, gripper)
        if not distance <= GRASP_TOLERANCE_M:
            return (f"grip {name}: gripper at ({gripper[0]:.3f}, {gripper[1]:.3f}, {gripper[2]:.3f}) is "
                    f"{distance:.3f} m from grasp point loc{loc} ({grasp[0]:.3f}, {grasp[1]:.3f}, "
                    f"{grasp[2]:.3f}); tolerance {GRASP_TOLERANCE_M} m")
        width = sm.grip_width_m(world.bodies[name].spec)
        if self.joints.gripper.position_m + 1e-9 < width:
            return (f"grip {name}: the gripper is open {self.joints.gripper.position_m:.3f} m, "
                    f"narrower than the object ({width:.3f} m)")
        reason = yield from move_joint(self.joints.gripper, width, self._dt, self._speeds.get("gripper_m_s"))
        if reason:
            return f"grip {name}: {reason}"
        world.attach(name, loc, self.gripper_frame())
        return None


register_backend("sim", lambda opts: SimStretch(opts.scene, opts.faults))

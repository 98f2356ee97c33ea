"""What `tamp view` draws, from bus messages: one module for the log view and the live view.

Both front ends (services.replay.view for a log, services.replay.view_live for the bus) hand
every message to :class:`EpisodeView` in the order they have it, so the same messages draw
the same recording. Entities: ``world/environment`` (boundary, free-space alley), ``world/objects/<name>``
(shape, pose over time, coloured by affordance state), ``world/robot/urdf/<link>`` (the
Stretch drawn from its URDF meshes, services.kernel.stretch_urdf, each link posed from
the logged base, lift, extension and gripper), ``world/robot/{base,mast,lift}`` (the
motion planner's box model of it, hidden at first: tick it in the blueprint panel to
compare), ``world/plan/...`` (base paths and arm waypoints of each step, the latest
motion reply), ``world/contacts`` and ``contact`` (collisions: the links red in 3-D, a red
lane on the timeline, from `tamp audit`'s recomputation and the simulator's reports),
``plan`` (the plan as text with the active step) and ``logs/...`` (service logs, replans
and their causes, world events, collisions). Poses are sampled at ``--rate-hz`` (30 Hz),
not at the mocap's 240 Hz. Everything is on the ``sim_time`` timeline (the header stamps) and
the ``receive_time`` one (when the message was received: by the recorder, or by the live view).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.pose import quat_from_rpy, quat_from_yaw, transform_from_object_pose
from services.kernel.scene import MeshShape, Scene, SceneObject
from services.kernel.scene_loader import load_scene
from services.kernel.stretch_urdf import StretchUrdf, stretch_model
from services.motion.free_space import free_space_alley
from services.motion.geometry import build_geometry
from services.recorder.logfile import LoggedMessage
from services.replay import view_geometry as g
from services.replay.audit import ContactChange, OverlapSpan

APP_ID = "tamp_view"
SIM_TIMELINE = "sim_time"
RECEIVE_TIMELINE = "receive_time"
"""When the message was received (by the recorder, or by the live view). Not "log_time": Rerun sets a timeline
of that name itself, to the wall-clock time of each log call, over the one a recording gives it."""
PATH_COLOR = (60, 200, 90, 255)
ARM_COLOR = g.ROBOT_COLORS["gripper"]
ACTIVE_COLOR = (250, 250, 250, 255)
INFEASIBLE_COLOR = (230, 60, 60, 255)
BOUNDARY_COLOR = (170, 170, 170, 255)
ALLEY_COLOR = (90, 200, 250, 255)
CLEAR_COLOR = (70, 160, 90, 255)
PLANNER_MODEL = ("world/robot/base", "world/robot/mast", "world/robot/lift")
"""The planner's box model of the Stretch: drawn, but hidden until ticked in the blueprint panel."""

_LEVELS = {"debug": rr.TextLogLevel.DEBUG, "info": rr.TextLogLevel.INFO, "warning": rr.TextLogLevel.WARN,
           "error": rr.TextLogLevel.ERROR}


def blueprint(scene: Scene | None = None, eye: rrb.EyeControls3D | None = None) -> rrb.Blueprint:
    """3-D world and its contact lane on the left; the plan and the logs on the right; the timeline below.

    The side panels start collapsed so the episode gets the window, and with a scene the
    camera starts above the room's front-left corner looking at its centre (the viewer's own
    guess sits too close to whichever object is nearest the origin), unless ``eye`` places it.
    """
    eye = eye or (_eye(scene) if scene is not None else None)
    hidden = {path: rrb.EntityBehavior(visible=False) for path in PLANNER_MODEL}
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="world", name="world", eye_controls=eye, overrides=hidden),
                         rrb.StateTimelineView(origin="contact", name="contact"), row_shares=[9, 1]),
            rrb.Vertical(rrb.TextDocumentView(origin="plan", name="plan"),
                         rrb.TextLogView(origin="logs", name="logs"), row_shares=[2, 3]),
            column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=SIM_TIMELINE))


def _eye(scene: Scene) -> rrb.EyeControls3D | None:
    """An orbit camera framing the scene's boundary from the front (-y side), above it."""
    corners = np.array([*scene.environment.boundary] if scene.environment.boundary else
                       [o.pose.position[:2] for o in scene.objects], dtype=float).reshape(-1, 2)
    if len(corners) == 0:
        return None
    (x0, y0), (x1, y1) = corners.min(axis=0), corners.max(axis=0)
    cx, cy, span = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0, 1.0)
    return rrb.EyeControls3D(kind="orbital", position=(cx - 0.1 * span, y0 - 0.45 * span, 0.8 * span),
                             look_target=(cx, cy - 0.05 * span, 0.2), eye_up=(0.0, 0.0, 1.0))


def _boxes(boxes: list[g.Box], color: g.Rgba, label: str | None = None) -> rr.Boxes3D:
    return rr.Boxes3D(centers=[b.center for b in boxes], half_sizes=[b.half_size for b in boxes],
                      colors=[color] * len(boxes), fill_mode="solid",
                      labels=[label] + [""] * (len(boxes) - 1) if label else None)


@dataclass
class EpisodeView:
    """Turns logged messages, in order, into Rerun log calls on one recording."""

    rec: rr.RecordingStream
    rate_hz: float = 30.0
    scene: Scene | None = None
    robot: m.BaseState | None = None
    plan: m.PlanMsg | None = None
    status: m.EpisodeStatus | None = None
    filled: dict[str, list[str]] = field(default_factory=dict)
    held: str | None = None
    skipped: int = 0
    _last_pose_ns: dict[str, int] = field(default_factory=dict)
    _meshes: dict[str, Any] = field(default_factory=dict)
    _strips: list[g.StepStrips] = field(default_factory=list)
    _active: tuple[int, int] | None = None
    _bridge_seen: bool = False
    urdf: StretchUrdf | None = None
    _link_poses: dict[str, tuple[float, ...]] = field(default_factory=dict)
    _contacts: set[int] = field(default_factory=set)
    _shown: dict[str, tuple[float, ...]] = field(default_factory=dict)
    _contact_parts: dict[int, str] = field(default_factory=dict)
    _when: tuple[int, int] | None = None
    """The (sim, receive) time of the message being drawn, not yet set on the recording (see ``log``)."""

    def log(self, path: str, entity: Any, static: bool = False) -> None:
        """``rec.log`` at the time of the message being drawn.

        The time is set on the recording at the message's first log call, not when the message comes: most
        messages log nothing (the mocap frames between two of the view's, a state at rest) and setting two
        timelines for each of them was an eighth of `tamp view`'s time.
        """
        if self._when is not None:
            sim_ns, log_ns = self._when
            self._when = None
            self.rec.set_time(SIM_TIMELINE, duration=np.timedelta64(sim_ns, "ns"))
            self.rec.set_time(RECEIVE_TIMELINE, timestamp=np.datetime64(log_ns, "ns"))
        self.rec.log(path, entity, static=static)

    # -- dispatch -----------------------------------------------------------------------

    def draw(self, logged: LoggedMessage) -> None:
        """:meth:`add`, counting instead of raising: one odd message must not cost the whole view."""
        try:
            self.add(logged)
        except Exception as exc:
            self.skipped += 1
            self.log("logs/view", rr.TextLog(f"{logged.topic} seq {logged.seq}: not shown ({exc})",
                                             level=rr.TextLogLevel.WARN))

    def add(self, logged: LoggedMessage) -> None:
        """Log one message at its sim time (publish stamp) and receive time."""
        self._when = (logged.publish_time_ns, logged.log_time_ns)
        topic = m.topic_for_key(logged.topic)
        if topic is None or logged.message_encoding != "json":
            return  # foxglove transforms duplicate the poses the JSON messages carry
        handler = _HANDLERS.get(topic.key)
        if handler is None:
            return  # not drawn (motion requests, commands, truth...): not worth decoding at 240 Hz
        try:
            msg = m.decode(logged.data, topic.type)
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            self.log("logs/view", rr.TextLog(f"{logged.topic} seq {logged.seq}: undecodable ({exc})",
                                             level=rr.TextLogLevel.WARN))
            return
        handler(self, msg, logged)

    def _due(self, key: str, stamp_ns: int) -> bool:
        """Decimate high-rate poses to rate_hz of sim time."""
        last = self._last_pose_ns.get(key)
        if last is not None and stamp_ns - last < 1e9 / self.rate_hz and stamp_ns >= last:
            return False
        self._last_pose_ns[key] = stamp_ns
        return True

    # -- scene ----------------------------------------------------------------------------

    def on_scene(self, msg: m.SceneMsg, logged: LoggedMessage) -> None:
        scene = msg.scene
        self.scene = scene
        self.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        boundary = [(x, y, 0.0) for x, y in scene.environment.boundary]
        self.log("world/environment/boundary",
                 rr.LineStrips3D([[*boundary, boundary[0]]], colors=[BOUNDARY_COLOR], radii=0.015),
                 static=True)
        alley = _alley_strips(scene)
        if alley:
            self.log("world/environment/alley", rr.LineStrips3D(alley, colors=[ALLEY_COLOR],
                                                                radii=0.006), static=True)
        for obj in scene.objects:
            self._log_object_pose(obj.name, obj.pose.position, quat_from_rpy(*obj.pose.rpy))
            self._log_object_shape(obj)
        self.robot = m.BaseState(scene.robot.pose.x, scene.robot.pose.y, scene.robot.pose.theta)
        for name, box in g.robot_static_boxes().items():
            self.log(f"world/robot/{name}", _boxes([box], g.ROBOT_COLORS[name]), static=True)
        self._log_urdf_meshes()
        self._log_robot(self.robot, m.ArmState())

    def _log_urdf_meshes(self) -> None:
        """Each URDF link's visual mesh once, in its link frame (the links move by their transforms)."""
        if self.urdf is not None:
            return
        self.urdf = stretch_model()
        for link in self.urdf.links:
            mesh = self.urdf.display_mesh(link)
            self.log(f"world/robot/urdf/{link}", rr.Mesh3D(
                vertex_positions=mesh.vertices, triangle_indices=mesh.faces, vertex_normals=mesh.normals),
                static=True)
            self.log(f"world/robot/urdf/{link}", rr.Mesh3D.from_fields(albedo_factor=g.link_color(link)))

    def _log_object_shape(self, obj: SceneObject) -> None:
        filled = self.filled.get(obj.name, [])
        color = g.object_color(obj, filled, obj.name == self.held)
        label = f"{obj.name} (held)" if obj.name == self.held else obj.name
        content = g.content_box(obj)
        if content is not None:
            if filled:
                self.log(f"world/objects/{obj.name}/content",
                         _boxes([content], g.affordance_color(filled[0])))
            else:
                self.log(f"world/objects/{obj.name}/content", rr.Clear(recursive=False))
        path = f"world/objects/{obj.name}/shape"
        if isinstance(obj.shape, MeshShape):
            mesh = self._mesh(obj.shape.mesh)
            if mesh is not None:
                self.log(path, rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.faces,
                                         albedo_factor=color))
                return
        self.log(path, _boxes(g.object_boxes(obj), color, label))

    def _mesh(self, path: str) -> Any:
        if path not in self._meshes:
            try:
                import trimesh

                self._meshes[path] = trimesh.load(path, force="mesh")
            except Exception as exc:  # a missing mesh is drawn as its bounding box
                self.log("logs/view", rr.TextLog(f"mesh {path}: {exc}; drawing its box",
                                                 level=rr.TextLogLevel.WARN))
                self._meshes[path] = None
        return self._meshes[path]

    def _log_object_pose(self, name: str, position: g.Vec3, quaternion: tuple[float, ...]) -> None:
        path = f"world/objects/{name}"
        if self._changed(path, (*position, *quaternion)):
            self.log(path, rr.Transform3D(translation=position, quaternion=quaternion))

    def _changed(self, path: str, value: tuple[float, ...]) -> bool:
        """Whether ``value`` differs from what ``path`` shows: an object at rest is not logged again at 30 Hz.

        A Rerun log call costs about as much as the rest of drawing a message: skipping repeats is what
        lets the live view keep up with an episode (and it changes nothing the viewer shows at any time).
        """
        key = tuple(round(float(v), 6) for v in value)
        if self._shown.get(path) == key:
            return False
        self._shown[path] = key
        return True

    # -- world ----------------------------------------------------------------------------

    def on_world_state(self, msg: m.WorldState, logged: LoggedMessage) -> None:
        for obj in msg.objects:
            self._log_object_pose(obj.name, obj.pose.position, obj.pose.orientation)
        self._set_object_states(g.filled_affordances(msg.facts), msg.held)
        if not self._bridge_seen:
            # the world state's arm is the latest robot state the mocap had, not the one at its
            # frame's stamp; drawing both made the arm jump, so the bridge's own state wins
            self.robot = msg.robot
            self._log_robot(msg.robot, msg.arm)

    def _set_object_states(self, filled: dict[str, list[str]], held: str | None) -> None:
        if (filled, held) == (self.filled, self.held) or self.scene is None:
            return
        changed = {n for n in set(filled) | set(self.filled) if filled.get(n) != self.filled.get(n)}
        changed |= {n for n in (held, self.held) if n and held != self.held}
        self.filled, self.held = filled, held
        for obj in self.scene.objects:
            if obj.name in changed:
                self._log_object_shape(obj)

    def on_mocap_frame(self, msg: m.MocapFrame, logged: LoggedMessage) -> None:
        if self.scene is None or not self._due("mocap", msg.header.stamp_ns):
            return
        names = {obj.name for obj in self.scene.objects}
        for body in msg.bodies:
            if body.name in names and body.tracked:
                self._log_object_pose(body.name, body.pose.position, body.pose.orientation)

    def on_world_event(self, msg: m.WorldEvent, logged: LoggedMessage) -> None:
        text = f"{msg.kind} {msg.object}" + (f": {msg.detail}" if msg.detail else "")
        self.log("logs/world", rr.TextLog(text, level=rr.TextLogLevel.INFO))

    # -- robot ----------------------------------------------------------------------------

    def on_robot_state(self, msg: m.RobotState, logged: LoggedMessage) -> None:
        self._bridge_seen = True
        if not self._due("robot", msg.header.stamp_ns):
            return
        self.robot = msg.base
        self._log_robot(msg.base, msg.arm)

    def _log_robot(self, base: m.BaseState, arm: m.ArmState) -> None:
        if self._changed("world/robot", (base.x, base.y, base.theta)):
            self.log("world/robot", rr.Transform3D(translation=(base.x, base.y, 0.0),
                                                   quaternion=quat_from_yaw(base.theta)))
        if self._changed("world/robot/lift", (arm.lift_m,)):
            self.log("world/robot/lift", rr.Transform3D(translation=(0.0, 0.0, arm.lift_m)))
        if self._changed("world/robot/lift/*", (arm.extension_m, arm.gripper_m)):
            for name, box in g.lift_boxes(arm.extension_m, arm.gripper_m).items():
                self.log(f"world/robot/lift/{name}", _boxes([box], g.ROBOT_COLORS[name]))
        if self.urdf is None or not self._changed("world/robot/urdf/*", (arm.lift_m, arm.extension_m, arm.gripper_m)):
            return
        poses = self.urdf.link_poses((0.0, 0.0, 0.0), arm.lift_m, arm.extension_m, arm.gripper_m)
        for link in self.urdf.links:
            pose = poses[link]
            key = tuple(round(float(v), 6) for v in pose[:3].ravel())
            if self._link_poses.get(link) == key:
                continue  # the base's links, and the fingers between grips, stand still in the base frame
            self._link_poses[link] = key
            self.log(f"world/robot/urdf/{link}", rr.Transform3D(translation=pose[:3, 3], mat3x3=g.mat3(pose)))

    def on_collision(self, msg: m.Collision, logged: LoggedMessage) -> None:
        """The simulator's report: an error line in the logs, a red mark where it stopped the robot."""
        part = f"{msg.link} (held)" if msg.held else msg.link
        text = (f"collision: {part} with {msg.object}, depth {msg.depth_m * 1000:.1f} mm at "
                "({:.3f}, {:.3f}, {:.3f})".format(*msg.position)
                + (f", stopped {msg.command_id}" if msg.command_id else ""))
        self.log("logs/collisions", rr.TextLog(text, level=rr.TextLogLevel.ERROR))
        self.log("world/contacts/stopped", rr.Points3D([msg.position], colors=[g.COLLISION], radii=0.03,
                                                        labels=[f"{part} / {msg.object}"]))

    def start_contact_lane(self) -> None:
        """The contact lane, clear from sim time 0 until the audit finds an overlap."""
        self.log("contact", rr.StateConfiguration(values=["clear", "collision"],
                                                  colors=[CLEAR_COLOR, g.COLLISION]), static=True)
        self._at_sim_time(0)
        self.log("contact", rr.StateChange(state="clear"))

    def log_contacts(self, spans: list[OverlapSpan]) -> None:
        """A whole log's overlaps: the lane, then each start and end in time order."""
        self.start_contact_lane()
        for change in contact_changes(spans):
            self.contact_changed(change)
        for span in spans:
            if span.cleared_s is None:
                self.contact_lasted(span)

    def contact_lasted(self, span: OverlapSpan) -> None:
        """An overlap still on at the end: its line in the logs at its last sample."""
        self._at_sim_time(round(span.end_s * 1e9))
        self.log("logs/audit", rr.TextLog(f"overlap {span.describe()}", level=rr.TextLogLevel.ERROR))

    def contact_changed(self, change: ContactChange) -> None:
        """An overlap began or ended: the lane red while any lasts, its link red, its contact point."""
        span, i = change.span, change.index
        self._at_sim_time(round(change.t_s * 1e9))
        was = bool(self._contacts)
        (self._contacts.add if change.opened else self._contacts.discard)(i)
        if bool(self._contacts) != was:
            self.log("contact", rr.StateChange(state="collision" if self._contacts else "clear"))
        self._contact_parts[i] = span.part
        links = {self._contact_parts[j] for j in self._contacts}
        if self.urdf is not None and span.part in self.urdf.links:
            color = g.COLLISION if span.part in links else g.link_color(span.part)
            self.log(f"world/robot/urdf/{span.part}", rr.Mesh3D.from_fields(albedo_factor=color))
        path = f"world/contacts/audit/{i:03d}"
        if change.opened:
            self.log(path, rr.Points3D([span.position], colors=[g.COLLISION], radii=0.02,
                                       labels=[f"{span.part} / {span.object}"]))
        else:  # its line once it is over: how long, how deep, where (a live view knows it only then)
            self.log(path, rr.Clear(recursive=False))
            self.log("logs/audit", rr.TextLog(f"overlap {span.describe()}", level=rr.TextLogLevel.ERROR))

    def _at_sim_time(self, stamp_ns: int) -> None:
        """Log at a sim time alone (the audit's times have no receive time)."""
        self._when = None
        self.rec.reset_time()
        self.rec.set_time(SIM_TIMELINE, duration=np.timedelta64(stamp_ns, "ns"))

    # -- plans and motion -----------------------------------------------------------------

    def on_plan(self, msg: m.PlanMsg, logged: LoggedMessage) -> None:
        self.plan = msg
        self.log("world/plan/steps", rr.Clear(recursive=True))
        start = self.robot or m.BaseState(0.0, 0.0, 0.0)
        self._strips = g.step_strips(msg.motions, start)
        for i, strips in enumerate(self._strips):
            self._log_strips(f"world/plan/steps/{i:02d}", strips, PATH_COLOR, ARM_COLOR, 0.01,
                             label=f"{i + 1} {strips.step}")
        self._active = None
        self._log_active_step()
        event = f"plan {msg.plan_id} ({msg.cause}): {msg.status}, cost {msg.cost}, {len(msg.steps)} steps"
        if msg.reason:
            event += f" - {msg.reason}"
        rejected = [it for it in msg.iterations if not it.feasible]
        if rejected:
            event += f"; {len(rejected)} candidate plans rejected"
        level = rr.TextLogLevel.INFO if msg.cause == "initial" else rr.TextLogLevel.WARN
        self.log("logs/plans", rr.TextLog(event, level=level))
        for it in rejected:
            self.log("logs/plans", rr.TextLog(
                f"  rejected at step {it.failed_step}: {it.reason}", level=rr.TextLogLevel.DEBUG))
        self._log_plan_text()

    def on_motion_reply(self, msg: m.MotionReply, logged: LoggedMessage) -> None:
        start = msg.request.world.robot if msg.request is not None else (self.robot or m.BaseState(0, 0, 0))
        color = PATH_COLOR if msg.feasible else INFEASIBLE_COLOR
        [strips] = g.step_strips([m.StepMotion(step=msg.step, trajectory=msg.trajectory)], start)
        self.log("world/plan/motion", rr.Clear(recursive=True))
        # unlabelled: the plan's own paths carry the step names, twice would only clutter
        self._log_strips("world/plan/motion", strips, color, color, 0.008)
        if msg.samples:
            self.log("world/plan/motion/samples",
                     rr.Points3D([(x, y, 0.02) for x, y, _ in msg.samples], colors=[color], radii=0.015))
        if not msg.feasible:
            self.log("logs/motion", rr.TextLog(f"{msg.step}: infeasible at {msg.stage} ({msg.reason})",
                                               level=rr.TextLogLevel.WARN))

    def _log_strips(self, path: str, strips: g.StepStrips, base_color: g.Rgba, arm_color: g.Rgba,
                    radius_m: float, label: str | None = None) -> None:
        """A step's base path as a line; its gripper waypoints as points, joined where they follow on."""
        if len(strips.base) >= 2:
            self.log(f"{path}/base", rr.LineStrips3D([strips.base], colors=[base_color], radii=radius_m,
                                                     labels=[label] if label else None))
        arm = [s for s in (strips.pre_arm, strips.arm) if s]
        if arm:
            self.log(f"{path}/arm", rr.LineStrips3D(arm, colors=[arm_color] * len(arm),
                                                    radii=radius_m * 0.6))
            self.log(f"{path}/arm_waypoints", rr.Points3D([p for s in arm for p in s], colors=[arm_color],
                                                          radii=radius_m * 1.5))

    def _log_active_step(self) -> None:
        """The executing step's paths drawn again, white and thicker, so it stands out of the plan."""
        index = self.status.step_index if self.status is not None else -1
        key = (self.plan.plan_id if self.plan is not None else -1, index)
        if key == self._active:
            return
        self._active = key
        self.log("world/plan/active", rr.Clear(recursive=True))
        if 0 <= index < len(self._strips):
            self._log_strips("world/plan/active", self._strips[index], ACTIVE_COLOR, ACTIVE_COLOR, 0.018)

    def on_status(self, msg: m.EpisodeStatus, logged: LoggedMessage) -> None:
        self.status = msg
        self._log_plan_text()
        self._log_active_step()

    def _log_plan_text(self) -> None:
        lines: list[str] = []
        steps = list(self.status.plan) if self.status and self.status.plan else list(
            self.plan.steps if self.plan else [])
        if self.plan is not None:
            lines.append(f"## Plan {self.plan.plan_id} ({self.plan.cause}): {self.plan.status}, "
                         f"cost {self.plan.cost}")
        if self.status is not None:
            reason = f" - {self.status.reason}" if self.status.reason else ""
            lines.append(f"**{self.status.state}**{reason}")
        lines.append("")
        active = self.status.step_index if self.status else -1
        for i, step in enumerate(steps):
            lines.append(f"{i + 1}. **▶ {step}**" if i == active else f"{i + 1}. {step}")
        self.log("plan", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN))

    # -- logs -----------------------------------------------------------------------------

    def on_log(self, msg: m.LogRecord, logged: LoggedMessage) -> None:
        service = logged.topic.rsplit("/", 1)[-1]
        level = _LEVELS.get(msg.level, rr.TextLogLevel.INFO)
        self.log(f"logs/{service}", rr.TextLog(msg.text, level=level))


_HANDLERS = {
    m.SCENE.key: EpisodeView.on_scene,
    m.WORLD_STATE.key: EpisodeView.on_world_state,
    m.MOCAP_FRAME.key: EpisodeView.on_mocap_frame,
    m.WORLD_EVENT.key: EpisodeView.on_world_event,
    m.ROBOT_STATE.key: EpisodeView.on_robot_state,
    m.PLAN.key: EpisodeView.on_plan,
    m.MOTION_REPLY.key: EpisodeView.on_motion_reply,
    m.EPISODE_STATUS.key: EpisodeView.on_status,
    m.LOG.key: EpisodeView.on_log,
    m.SIM_COLLISION.key: EpisodeView.on_collision,
}
DRAWN_KEYS: tuple[str, ...] = tuple(_HANDLERS)
"""The keys the view draws (what the live view subscribes to, with those the contact audit reads)."""


def _alley_strips(scene: Scene) -> list[list[g.Vec3]]:
    """Outlines of the free-space alley as the motion planner computes it (none if a mesh cannot be read)."""
    try:
        footprints = [build_geometry(o, transform_from_object_pose(o.pose)).footprint() for o in scene.objects]
    except (OSError, ValueError):  # a mesh file gone since the episode: draw the rest
        return []
    bounds = scene.environment.alley
    alley = free_space_alley(scene.environment, footprints, st.BASE_RADIUS_M,
                             bounds.min_clearance_m, bounds.max_clearance_m)
    polygons = getattr(alley, "geoms", [alley])
    strips: list[list[g.Vec3]] = []
    for poly in polygons:
        for ring in [getattr(poly, "exterior", None), *getattr(poly, "interiors", [])]:
            if ring is not None and not ring.is_empty:
                strips.append([(float(x), float(y), 0.005) for x, y in ring.coords])
    return strips


def contact_changes(spans: list[OverlapSpan]) -> list[ContactChange]:
    """Every start and end of a log's overlaps in time order (ends first at equal times), numbered in start order."""
    changes = [ContactChange(span.start_s, True, i, span) for i, span in enumerate(spans)]
    changes += [ContactChange(span.cleared_s, False, i, span) for i, span in enumerate(spans)
                if span.cleared_s is not None]
    return sorted(changes, key=lambda c: (c.t_s, c.opened, c.index))


def scene_file_message(path: str, stamp_ns: int = 0, log_ns: int = 0) -> LoggedMessage:
    """A tamp/scene message made from a scene file (``--scene FILE``), for a log or a bus without one."""
    scene = load_scene(path)  # a bad scene is an InputError: `tamp view` prints it, exit 2
    msg = m.SceneMsg(episode_id="", scene=scene)
    msg.header = m.Header(sender="view", seq=0, stamp_ns=stamp_ns)
    return LoggedMessage(topic=m.SCENE.key, sender="view", seq=0, log_time_ns=log_ns,
                         publish_time_ns=stamp_ns, schema_name=m.schema_name(m.SceneMsg), data=m.encode(msg))

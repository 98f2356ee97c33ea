"""`tamp view LOG`: the episode as a Rerun recording on the log's sim-time timeline.

Entities: ``world/environment`` (boundary, free-space alley), ``world/objects/<name>``
(shape, pose over time, coloured by affordance state), ``world/robot/...`` (base,
mast, lift carriage, telescoping arm, gripper), ``world/plan/...`` (base paths and
arm waypoints of each step, the latest motion reply), ``plan`` (the plan as text with
the active step) and ``logs/...`` (service logs, replans and their causes, world events).
Poses are sampled at ``--rate-hz`` (30 Hz), not at the mocap's 240 Hz.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from services.bus import messages as m
from services.recorder.logfile import LoggedMessage
from services.replay import view_geometry as g
from services.scene.model import MeshShape, Scene, SceneObject

APP_ID = "tamp_view"
SIM_TIMELINE = "sim_time"
LOG_TIMELINE = "log_time"
PATH_COLOR = (60, 200, 90, 255)
ARM_COLOR = g.ROBOT_COLORS["gripper"]
ACTIVE_COLOR = (250, 250, 250, 255)
INFEASIBLE_COLOR = (230, 60, 60, 255)
BOUNDARY_COLOR = (170, 170, 170, 255)
ALLEY_COLOR = (90, 200, 250, 255)

_LEVELS = {"debug": rr.TextLogLevel.DEBUG, "info": rr.TextLogLevel.INFO, "warning": rr.TextLogLevel.WARN,
           "error": rr.TextLogLevel.ERROR}


def blueprint(scene: Scene | None = None) -> rrb.Blueprint:
    """3-D world on the left; the plan and the logs on the right; the sim-time timeline below.

    The side panels start collapsed so the episode gets the window, and with a scene the
    camera starts above the room's front-left corner looking at its centre (the viewer's own
    guess sits too close to whichever object is nearest the origin).
    """
    eye = _eye(scene) if scene is not None else None
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="world", eye_controls=eye),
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


def first_scene(messages: list[LoggedMessage]) -> Scene | None:
    """The scene of the first valid tamp/scene message (None if there is none)."""
    for logged in messages:
        if logged.topic == m.SCENE.key:
            try:
                return msgspec.convert(m.decode(logged.data, m.SceneMsg).scene, Scene)
            except (msgspec.ValidationError, msgspec.DecodeError):
                continue
    return None


def _boxes(boxes: list[g.Box], color: g.Rgba, label: str | None = None) -> rr.Boxes3D:
    return rr.Boxes3D(centers=[b.center for b in boxes], half_sizes=[b.half_size for b in boxes],
                      colors=[color] * len(boxes), fill_mode="solid",
                      labels=[label] + [""] * (len(boxes) - 1) if label else None)


@dataclass
class EpisodeView:
    """Turns logged messages, in order, into Rerun log calls on one recording."""

    rec: rr.RecordingStream
    rate_hz: float = 30.0
    dims: g.StretchDims = field(default_factory=g.stretch_dims)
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

    # -- dispatch -----------------------------------------------------------------------

    def add(self, logged: LoggedMessage) -> None:
        """Log one message at its sim time (publish stamp) and receive time."""
        self.rec.set_time(SIM_TIMELINE, duration=np.timedelta64(logged.publish_time_ns, "ns"))
        self.rec.set_time(LOG_TIMELINE, timestamp=np.datetime64(logged.log_time_ns, "ns"))
        topic = m.topic_for_key(logged.topic)
        if topic is None or logged.message_encoding != "json":
            return  # foxglove transforms duplicate the poses the JSON messages carry
        try:
            msg = m.decode(logged.data, topic.type)
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            self.rec.log("logs/view", rr.TextLog(f"{logged.topic} seq {logged.seq}: undecodable ({exc})",
                                                 level=rr.TextLogLevel.WARN))
            return
        handler = _HANDLERS.get(topic.key)
        if handler is not None:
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
        try:
            scene = msgspec.convert(msg.scene, Scene)
        except msgspec.ValidationError as exc:
            self.rec.log("logs/view", rr.TextLog(f"scene message not a valid scene: {exc}",
                                                 level=rr.TextLogLevel.ERROR))
            return
        self.scene = scene
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        boundary = [(x, y, 0.0) for x, y in scene.environment.boundary]
        self.rec.log("world/environment/boundary",
                     rr.LineStrips3D([[*boundary, boundary[0]]], colors=[BOUNDARY_COLOR], radii=0.015),
                     static=True)
        alley = _alley_strips(scene)
        if alley:
            self.rec.log("world/environment/alley", rr.LineStrips3D(alley, colors=[ALLEY_COLOR],
                                                                    radii=0.006), static=True)
        for obj in scene.objects:
            self._log_object_pose(obj.name, obj.pose.position, g.rpy_quaternion(obj.pose.rpy))
            self._log_object_shape(obj)
        self.robot = m.BaseState(scene.robot.pose.x, scene.robot.pose.y, scene.robot.pose.theta)
        for name, box in g.robot_static_boxes(self.dims).items():
            self.rec.log(f"world/robot/{name}", _boxes([box], g.ROBOT_COLORS[name]), static=True)
        self._log_robot(self.robot, m.ArmState())

    def _log_object_shape(self, obj: SceneObject) -> None:
        filled = self.filled.get(obj.name, [])
        color = g.object_color(obj, filled, obj.name == self.held)
        label = f"{obj.name} (held)" if obj.name == self.held else obj.name
        content = g.content_box(obj)
        if content is not None:
            if filled:
                self.rec.log(f"world/objects/{obj.name}/content",
                             _boxes([content], g.affordance_color(filled[0])))
            else:
                self.rec.log(f"world/objects/{obj.name}/content", rr.Clear(recursive=False))
        path = f"world/objects/{obj.name}/shape"
        if isinstance(obj.shape, MeshShape):
            mesh = self._mesh(obj.shape.mesh)
            if mesh is not None:
                self.rec.log(path, rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.faces,
                                             albedo_factor=color))
                return
        self.rec.log(path, _boxes(g.object_boxes(obj), color, label))

    def _mesh(self, path: str) -> Any:
        if path not in self._meshes:
            try:
                import trimesh

                self._meshes[path] = trimesh.load(path, force="mesh")
            except Exception as exc:  # a missing mesh is drawn as its bounding box
                self.rec.log("logs/view", rr.TextLog(f"mesh {path}: {exc}; drawing its box",
                                                     level=rr.TextLogLevel.WARN))
                self._meshes[path] = None
        return self._meshes[path]

    def _log_object_pose(self, name: str, position: g.Vec3, quaternion: tuple[float, ...]) -> None:
        self.rec.log(f"world/objects/{name}", rr.Transform3D(translation=position, quaternion=quaternion))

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
        self.rec.log("logs/world", rr.TextLog(text, level=rr.TextLogLevel.INFO))

    # -- robot ----------------------------------------------------------------------------

    def on_robot_state(self, msg: m.RobotState, logged: LoggedMessage) -> None:
        self._bridge_seen = True
        if not self._due("robot", msg.header.stamp_ns):
            return
        self.robot = msg.base
        self._log_robot(msg.base, msg.arm)

    def _log_robot(self, base: m.BaseState, arm: m.ArmState) -> None:
        self.rec.log("world/robot", rr.Transform3D(translation=(base.x, base.y, 0.0),
                                                   quaternion=g.yaw_quaternion(base.theta)))
        self.rec.log("world/robot/lift", rr.Transform3D(translation=(0.0, 0.0, arm.lift_m)))
        for name, box in g.lift_boxes(self.dims, arm.extension_m).items():
            self.rec.log(f"world/robot/lift/{name}", _boxes([box], g.ROBOT_COLORS[name]))

    # -- plans and motion -----------------------------------------------------------------

    def on_plan(self, msg: m.PlanMsg, logged: LoggedMessage) -> None:
        self.plan = msg
        self.rec.log("world/plan/steps", rr.Clear(recursive=True))
        start = self.robot or m.BaseState(0.0, 0.0, 0.0)
        self._strips = g.step_strips(msg.motions, start, self.dims)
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
        self.rec.log("logs/plans", rr.TextLog(event, level=level))
        for it in rejected:
            self.rec.log("logs/plans", rr.TextLog(
                f"  rejected at step {it.failed_step}: {it.reason}", level=rr.TextLogLevel.DEBUG))
        self._log_plan_text()

    def on_motion_reply(self, msg: m.MotionReply, logged: LoggedMessage) -> None:
        start = msg.request.world.robot if msg.request is not None else (self.robot or m.BaseState(0, 0, 0))
        color = PATH_COLOR if msg.feasible else INFEASIBLE_COLOR
        [strips] = g.step_strips([m.StepMotion(step=msg.step, trajectory=msg.trajectory)], start, self.dims)
        self.rec.log("world/plan/motion", rr.Clear(recursive=True))
        # unlabelled: the plan's own paths carry the step names, twice would only clutter
        self._log_strips("world/plan/motion", strips, color, color, 0.008)
        if msg.samples:
            self.rec.log("world/plan/motion/samples",
                         rr.Points3D([(x, y, 0.02) for x, y, _ in msg.samples], colors=[color], radii=0.015))
        if not msg.feasible:
            self.rec.log("logs/motion", rr.TextLog(f"{msg.step}: infeasible at {msg.stage} ({msg.reason})",
                                                   level=rr.TextLogLevel.WARN))

    def _log_strips(self, path: str, strips: g.StepStrips, base_color: g.Rgba, arm_color: g.Rgba,
                    radius_m: float, label: str | None = None) -> None:
        """A step's base path as a line; its gripper waypoints as points, joined where they follow on."""
        if len(strips.base) >= 2:
            self.rec.log(f"{path}/base", rr.LineStrips3D([strips.base], colors=[base_color], radii=radius_m,
                                                         labels=[label] if label else None))
        arm = [s for s in (strips.pre_arm, strips.arm) if s]
        if arm:
            self.rec.log(f"{path}/arm", rr.LineStrips3D(arm, colors=[arm_color] * len(arm),
                                                        radii=radius_m * 0.6))
            self.rec.log(f"{path}/arm_waypoints", rr.Points3D([p for s in arm for p in s], colors=[arm_color],
                                                              radii=radius_m * 1.5))

    def _log_active_step(self) -> None:
        """The executing step's paths drawn again, white and thicker, so it stands out of the plan."""
        index = self.status.step_index if self.status is not None else -1
        key = (self.plan.plan_id if self.plan is not None else -1, index)
        if key == self._active:
            return
        self._active = key
        self.rec.log("world/plan/active", rr.Clear(recursive=True))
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
        self.rec.log("plan", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN))

    # -- logs -----------------------------------------------------------------------------

    def on_log(self, msg: m.LogRecord, logged: LoggedMessage) -> None:
        service = logged.topic.rsplit("/", 1)[-1]
        level = _LEVELS.get(msg.level, rr.TextLogLevel.INFO)
        self.rec.log(f"logs/{service}", rr.TextLog(msg.text, level=level))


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
}


def _alley_strips(scene: Scene) -> list[list[g.Vec3]]:
    """Outlines of the free-space alley, if services.motion can compute it (else nothing)."""
    try:
        from services.motion.free_space import free_space_alley
        from services.motion.geometry import build_geometry, transform_from_object_pose
        from services.motion.stretch import BASE_RADIUS_M

        footprints = [build_geometry(o, transform_from_object_pose(o.pose)).footprint()
                      for o in scene.objects]
        bounds = scene.environment.alley
        alley = free_space_alley(scene.environment, footprints, BASE_RADIUS_M,
                                 bounds.min_clearance_m, bounds.max_clearance_m)
    except Exception:  # the view works without the motion package, or with a scene it cannot use
        return []
    polygons = getattr(alley, "geoms", [alley])
    strips: list[list[g.Vec3]] = []
    for poly in polygons:
        for ring in [getattr(poly, "exterior", None), *getattr(poly, "interiors", [])]:
            if ring is not None and not ring.is_empty:
                strips.append([(float(x), float(y), 0.005) for x, y in ring.coords])
    return strips


def build_view(messages: list[LoggedMessage], rec: rr.RecordingStream, rate_hz: float = 30.0) -> EpisodeView:
    """Log every message of an episode into ``rec``."""
    view = EpisodeView(rec=rec, rate_hz=rate_hz)
    for logged in messages:
        try:
            view.add(logged)
        except Exception as exc:  # one odd message must not cost the whole view
            view.skipped += 1
            rec.log("logs/view", rr.TextLog(f"{logged.topic} seq {logged.seq}: not shown ({exc})",
                                            level=rr.TextLogLevel.WARN))
    return view


def _scene_message(path: str, messages: list[LoggedMessage]) -> LoggedMessage | None:
    """A logged-looking tamp/scene message from a scene file, at the log's start (None: error printed)."""
    from services.scene.load import SceneError, load_scene, scene_to_dict

    try:
        scene = load_scene(path)
    except (SceneError, OSError) as exc:
        print(f"tamp view: {exc}", file=sys.stderr)
        return None
    msg = m.SceneMsg(episode_id="", scene=scene_to_dict(scene))
    log_ns = min((x.log_time_ns for x in messages), default=0)
    stamp_ns = min((x.publish_time_ns for x in messages), default=0)
    msg.header = m.Header(sender="view", seq=0, stamp_ns=stamp_ns)
    return LoggedMessage(topic=m.SCENE.key, sender="view", seq=0, log_time_ns=log_ns,
                         publish_time_ns=stamp_ns, schema_name=m.schema_name(m.SceneMsg), data=m.encode(msg))


def run_view(args: argparse.Namespace) -> int:
    """`tamp view`: build the recording, then save it (--save), serve it (--web) or spawn the viewer."""
    from services.replay.replayer import load_log

    if args.rate_hz <= 0:
        print(f"tamp view: --rate-hz {args.rate_hz}: must be > 0", file=sys.stderr)
        return 2
    loaded = load_log(args.log, prog="tamp view")
    if loaded is None:
        return 2
    messages, _ = loaded
    if args.scene:
        scene_msg = _scene_message(args.scene, messages)
        if scene_msg is None:
            return 2
        messages = [scene_msg, *messages]
    elif not any(msg.topic == m.SCENE.key for msg in messages):
        print("tamp view: the log has no tamp/scene message; objects are drawn without their shapes "
              "(give the scene with --scene FILE)", file=sys.stderr)
    if args.web:
        args.serve = True
    wants_window = not (args.save or args.serve or args.connect or args.stdout or args.headless)
    if wants_window and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("tamp view: no display to open the viewer on; use --save OUT.rrd, --web or --connect",
              file=sys.stderr)
        return 2
    rec = rr.script_setup(args, APP_ID, default_blueprint=blueprint(first_scene(messages)))
    view = build_view(messages, rec, rate_hz=args.rate_hz)
    rec.flush()
    if view.skipped:
        print(f"tamp view: {view.skipped} messages could not be shown (see logs/view)", file=sys.stderr)
    if args.save:
        rec.disconnect()
        print(f"tamp view: wrote {args.save} ({len(messages)} messages)", file=sys.stderr)
    rr.script_teardown(args)
    return 0

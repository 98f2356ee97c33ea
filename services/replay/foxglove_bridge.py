"""`tamp foxglove`: the bus served over Foxglove's WebSocket protocol (foxglove-sdk), for the Foxglove app.

Every tamp/** key becomes a channel of the same name: a JSON message with its JSON Schema
(services.kernel.messages.json_schema, the schema the recorder writes into MCAP), and
tamp/viz/transforms, the poses mocap already publishes as ``foxglove.FrameTransforms``
protobuf, passed through as it is. The scene is drawn for the 3-D panel as
``foxglove.SceneUpdate`` boxes on ``tamp/viz/scene``: one entity per object in the object's
own frame (the transforms move it), coloured like the Rerun view (services.replay.view_geometry:
by what it has, yellow while held), the room's boundary, and the planner's box model of the
Stretch in its ``stretch`` frame.

It only subscribes: no capability lets a client publish, call a service or set a parameter, it
never publishes on the bus, and under the secure profile it runs as the read-only user
``foxglove``. It joins at any moment like the live Rerun view (services.replay.live_feed: it
asks the publishers for the latest scene, plan, world state and status), and a Foxglove client
that subscribes late gets the latest message of those channels and of the scene boxes at once.
Message times are the header stamps (sim time), like the transforms' own timestamps.
"""

from __future__ import annotations

import argparse
import json
import queue
import signal
import sys
import threading

import foxglove
import zenoh
from foxglove import messages as fm
from foxglove.channels import SceneUpdateChannel
from foxglove.websocket import Capability, ChannelView, Client, ServerListener

from services.bus import viz
from services.bus.config import BusConfigError, build_config, options_from_args, zenoh_reason
from services.bus.session import Bus
from services.kernel import messages as m
from services.kernel.scene import Scene
from services.recorder.logfile import LoggedMessage
from services.replay import view_geometry as g
from services.replay.live_feed import LiveFeed

SERVICE = "foxglove"
SCENE_UPDATE_TOPIC = "tamp/viz/scene"
"""foxglove.SceneUpdate boxes of the scene (made here from tamp/scene; not a bus key)."""
TIME_PERIOD_NS = 50_000_000
"""The server's clock (sim time) is broadcast when it moved this much: the app's time follows the episode."""


def _color(rgba: g.Rgba) -> fm.Color:
    return fm.Color(r=rgba[0] / 255, g=rgba[1] / 255, b=rgba[2] / 255, a=rgba[3] / 255)


def _cube(box: g.Box, rgba: g.Rgba) -> fm.CubePrimitive:
    return fm.CubePrimitive(pose=fm.Pose(position=fm.Vector3(x=box.center[0], y=box.center[1], z=box.center[2]),
                                         orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                            size=fm.Vector3(x=2 * box.half_size[0], y=2 * box.half_size[1], z=2 * box.half_size[2]),
                            color=_color(rgba))


def scene_update(scene: Scene, filled: dict[str, list[str]], held: str | None, stamp_ns: int) -> fm.SceneUpdate:
    """The scene as boxes: each object in its own frame, the boundary in the world, the Stretch in its frame."""
    stamp = fm.Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)
    entities = []
    for obj in scene.objects:
        has = filled.get(obj.name, [])
        cubes = [_cube(box, g.object_color(obj, has, obj.name == held)) for box in g.object_boxes(obj)]
        content = g.content_box(obj)
        if content is not None and has:
            cubes.append(_cube(content, g.affordance_color(has[0])))
        label = fm.TextPrimitive(pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=obj.properties.height + 0.05),
                                              orientation=fm.Quaternion(w=1.0)),
                                 billboard=True, font_size=12.0, scale_invariant=True,
                                 color=_color((255, 255, 255, 255)), text=obj.name)
        entities.append(fm.SceneEntity(timestamp=stamp, frame_id=obj.name, id=f"objects/{obj.name}",
                                       frame_locked=True, cubes=cubes, texts=[label]))
    boundary = [fm.Point3(x=x, y=y, z=0.0) for x, y in scene.environment.boundary]
    if boundary:
        line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop, thickness=0.02, points=boundary,
                                color=_color((170, 170, 170, 255)), pose=fm.Pose(orientation=fm.Quaternion(w=1.0)))
        entities.append(fm.SceneEntity(timestamp=stamp, frame_id=viz.WORLD_FRAME, id="environment/boundary",
                                       frame_locked=True, lines=[line]))
    robot = [_cube(box, g.ROBOT_COLORS[name]) for name, box in g.robot_static_boxes().items()]
    entities.append(fm.SceneEntity(timestamp=stamp, frame_id="stretch", id="robot", frame_locked=True, cubes=robot))
    return fm.SceneUpdate(entities=entities)


def _json_channel(key: str, msg_type: type, context: foxglove.Context) -> foxglove.Channel:
    schema = foxglove.Schema(name=m.schema_name(msg_type), encoding="jsonschema",
                             data=json.dumps(m.json_schema(msg_type), sort_keys=True).encode())
    return foxglove.Channel(key, schema=schema, message_encoding="json", context=context)


class FoxgloveBridge:
    """Bus messages, in arrival order, onto Foxglove channels; the latest state-like ones kept for late clients."""

    def __init__(self, context: foxglove.Context) -> None:
        self.context = context
        self.channels: dict[str, foxglove.Channel] = {}
        self.forwarded = 0
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[bytes, int]] = {}  # channel topic -> (payload, log time) for late clients
        self._latest_scene: tuple[fm.SceneUpdate, int] | None = None
        self._scene: Scene | None = None
        self._state: tuple[dict[str, list[str]], str | None] = ({}, None)
        self._clock_ns = -1
        self.server: foxglove.WebSocketServer | None = None
        for topic in m.TOPICS:
            if "*" not in topic.key:  # a wildcard's keys get their channel when they first appear
                self.channels[topic.key] = _json_channel(topic.key, topic.type, context)
        transforms = foxglove.Schema(name=viz.TRANSFORMS_SCHEMA, encoding="protobuf", data=viz.file_descriptor_set())
        self.channels[m.VIZ_TRANSFORMS_KEY] = foxglove.Channel(m.VIZ_TRANSFORMS_KEY, schema=transforms,
                                                               message_encoding="protobuf", context=context)
        self.scene_channel = SceneUpdateChannel(SCENE_UPDATE_TOPIC, context=context)

    def forward(self, logged: LoggedMessage) -> None:
        """One bus message to its channel (made on first use for tamp/log/<s> and tamp/drops/<s>)."""
        channel = self.channels.get(logged.topic)
        if channel is None:
            topic = m.topic_for_key(logged.topic)
            if topic is None:
                return
            channel = self.channels[logged.topic] = _json_channel(logged.topic, topic.type, self.context)
        stamp = logged.publish_time_ns
        channel.log(logged.data, log_time=stamp)
        self.forwarded += 1
        topic = m.topic_for_key(logged.topic)
        if topic is not None and topic.latest:
            with self._lock:
                self._latest[logged.topic] = (logged.data, stamp)
        if logged.topic in (m.SCENE.key, m.WORLD_STATE.key):
            self._scene_changed(logged)
        if self.server is not None and stamp - self._clock_ns >= TIME_PERIOD_NS:
            self._clock_ns = stamp
            self.server.broadcast_time(stamp)

    def _scene_changed(self, logged: LoggedMessage) -> None:
        """A new scene, or a world state that changes what an object has or what is held: the boxes again."""
        try:
            msg = m.decode(logged.data, m.topic_for_key(logged.topic).type)
        except Exception:  # the channel showed it as it came; the boxes keep the last good state
            return
        if isinstance(msg, m.SceneMsg):
            self._scene = msg.scene
        elif isinstance(msg, m.WorldState):
            state = (g.filled_affordances(msg.facts), msg.held)
            if state == self._state:
                return
            self._state = state
        if self._scene is not None:
            self._log_scene(logged.publish_time_ns)

    def _log_scene(self, stamp_ns: int) -> None:
        update = scene_update(self._scene, *self._state, stamp_ns)
        self.scene_channel.log(update, log_time=stamp_ns)
        with self._lock:
            self._latest_scene = (update, stamp_ns)

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        """A client subscribed: give it (and the others, harmlessly) the channel's latest state at once."""
        with self._lock:
            latest = self._latest.get(channel.topic)
            scene = self._latest_scene
        if channel.topic == SCENE_UPDATE_TOPIC and scene is not None:
            self.scene_channel.log(scene[0], log_time=scene[1])
        elif latest is not None and channel.topic in self.channels:
            self.channels[channel.topic].log(latest[0], log_time=latest[1])


class _Listener(ServerListener):
    """foxglove-sdk's ServerListener: the subscription callback, for late clients (the rest do nothing)."""

    def __init__(self, bridge: FoxgloveBridge) -> None:
        self.bridge = bridge

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.bridge.on_subscribe(client, channel)


def run_foxglove(args: argparse.Namespace) -> int:
    """`tamp foxglove`: serve the bus until SIGINT/SIGTERM; 2 for bad flags, no bus or a port in use."""
    if not 0 <= args.port <= 65535:
        print(f"tamp foxglove: --port {args.port}: must be 0..65535", file=sys.stderr)
        return 2
    try:
        bus = Bus(SERVICE, build_config(options_from_args(args)))
    except BusConfigError as exc:
        print(f"tamp foxglove: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:
        print(f"tamp foxglove: cannot open the bus: {zenoh_reason(exc)}", file=sys.stderr)
        return 2
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    context = foxglove.Context()
    bridge = FoxgloveBridge(context)
    try:
        try:
            server = foxglove.start_server(name="tamp", host=args.host, port=args.port, context=context,
                                           capabilities=[Capability.Time], server_listener=_Listener(bridge))
        except Exception as exc:  # the port is taken, or the address is not this host's
            print(f"tamp foxglove: cannot serve on {args.host}:{args.port}: {exc}", file=sys.stderr)
            return 2
        bridge.server = server
        feed = LiveFeed(bus, [f"{m.ROOT}/**"])
        feed.start()
        bus.declare_health()
        print(f"tamp foxglove: serving ws://{args.host}:{server.port} (caught up on {feed.caught_up} messages); "
              "open it in the Foxglove app", file=sys.stderr, flush=True)
        while not stop.is_set():
            try:
                bridge.forward(feed.messages.get(timeout=0.2))
            except queue.Empty:
                continue
        server.stop()
    finally:
        bus.close()
    print(f"tamp foxglove: forwarded {bridge.forwarded} messages", file=sys.stderr)
    return 0

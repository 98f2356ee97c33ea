"""A small OptiTrack Motive stand-in: answers NatNet clients and streams scripted or recorded poses.

It speaks NatNet 4.0/4.1 over UDP (see :mod:`services.mocap.natnet_protocol`):
the command port answers NAT_CONNECT with the server info, NAT_REQUEST_MODELDEF
with the rigid-body descriptions, NAT_REQUEST_FRAMEOFDATA with the current
frame, NAT_KEEPALIVE silently and string commands with NAT_RESPONSE 0. Frames
go to every unicast client that connected or sent a keep-alive (from the command
port, as Motive does) or, in multicast mode, to the group's data port.

Poses come from a JSON script (``--poses``), the tamp/mocap/frame channel of
an MCAP log (``--log``) or a scene file's object poses (``--scene``). After the
last scripted frame the emulator keeps streaming the last poses (as a still
scene does), or starts over with ``--loop``.
"""

from __future__ import annotations

import bisect
import logging
import socket
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import msgspec

from services.kernel.errors import InputError
from services.kernel.pose import quat_from_rpy, quat_from_yaw
from services.kernel.scene import Scene
from services.mocap import natnet_protocol as proto
from services.mocap.frames import ROBOT_BODY, Frame

log = logging.getLogger(__name__)


class PoseScriptError(InputError):
    """A pose script is wrong: which file, which field, what is wrong."""


class ScriptBody(msgspec.Struct, forbid_unknown_fields=True):
    """One body's pose in a script frame (position m, orientation quaternion x, y, z, w)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    tracked: bool = True


class ScriptFrame(msgspec.Struct, forbid_unknown_fields=True):
    """t_s: seconds from the start of the script; bodies by streaming name."""

    t_s: float
    bodies: dict[str, ScriptBody]


class ScriptFile(msgspec.Struct, forbid_unknown_fields=True):
    """A pose script: frames in time order; ids: NatNet ids by name (default: 1, 2, ... in name order)."""

    frames: list[ScriptFrame]
    ids: dict[str, int] = msgspec.field(default_factory=dict)


@dataclass
class PoseScript:
    """What the emulator streams: descriptions and timed frames of body samples."""

    descriptions: list[proto.BodyDescription]
    frames: list[tuple[float, list[proto.BodySample]]]


def script_from_struct(script: ScriptFile, source: str = "<script>") -> PoseScript:
    """A streamable script; ids are assigned in name order unless the file gives them."""
    if not script.frames:
        raise PoseScriptError(f"{source}: $.frames: needs at least one frame")
    names = sorted({name for frame in script.frames for name in frame.bodies})
    ids = dict(script.ids)
    next_id = max(ids.values(), default=0) + 1
    for name in names:
        if name not in ids:
            ids[name] = next_id
            next_id += 1
    last_t = None
    frames = []
    for i, frame in enumerate(script.frames):
        if last_t is not None and frame.t_s < last_t:
            raise PoseScriptError(f"{source}: $.frames[{i}].t_s: {frame.t_s} is before the previous frame")
        last_t = frame.t_s
        samples = [proto.BodySample(id=ids[n], position=b.position, orientation=b.orientation,
                                    tracked=b.tracked) for n, b in sorted(frame.bodies.items())]
        frames.append((frame.t_s, samples))
    descriptions = [proto.BodyDescription(name=n, id=ids[n]) for n in sorted(ids, key=lambda n: ids[n])]
    return PoseScript(descriptions=descriptions, frames=frames)


def load_pose_script(path: str | Path) -> PoseScript:
    """Read a JSON pose script; errors name the file and the field."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise PoseScriptError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        script = msgspec.json.decode(raw, type=ScriptFile)
    except msgspec.ValidationError as exc:  # (a DecodeError subclass: catch it first)
        raise PoseScriptError(f"{path}: {_name_the_body(raw) or exc}") from None
    except msgspec.DecodeError as exc:
        raise PoseScriptError(f"{path}: {exc}") from None
    return script_from_struct(script, str(path))


def _name_the_body(raw: bytes) -> str | None:
    """msgspec writes a dict key as `[...]`; find the bad body again so the message can name it."""
    try:
        frames = msgspec.json.decode(raw).get("frames", [])
        for i, frame in enumerate(frames):
            for name, body in (frame.get("bodies") or {}).items():
                try:
                    msgspec.convert(body, ScriptBody)
                except msgspec.ValidationError as exc:
                    return str(exc).replace("`$", f"`$.frames[{i}].bodies.{name}")
    except (AttributeError, TypeError, msgspec.DecodeError):
        return None
    return None


def script_from_frames(frames: Iterable[Frame]) -> PoseScript:
    """A script that replays recorded mocap frames (names and ids as recorded)."""
    ids: dict[str, int] = {}
    timed = []
    start_ns = None
    for frame in frames:
        start_ns = frame.stamp_ns if start_ns is None else start_ns
        samples = []
        for body in frame.bodies:
            ids.setdefault(body.name, body.id)
            samples.append(proto.BodySample(id=ids[body.name], position=body.pose.position,
                                            orientation=body.pose.orientation, tracked=body.tracked,
                                            error_m=body.error_m))
        timed.append(((frame.stamp_ns - start_ns) / 1e9, samples))
    if not timed:
        raise PoseScriptError("the log has no mocap frames to stream")
    return PoseScript(descriptions=[proto.BodyDescription(name=n, id=i) for n, i in sorted(ids.items())],
                      frames=timed)


def script_from_scene(scene: Scene) -> PoseScript:
    """A still scene: every object at its scene pose and the robot ("stretch") at its start pose."""
    bodies = {ROBOT_BODY: ScriptBody(position=(scene.robot.pose.x, scene.robot.pose.y, 0.0),
                                     orientation=quat_from_yaw(scene.robot.pose.theta))}
    for obj in scene.objects:
        bodies[obj.name] = ScriptBody(position=tuple(obj.pose.position),  # type: ignore[arg-type]
                                      orientation=quat_from_rpy(*obj.pose.rpy))
    return script_from_struct(ScriptFile(frames=[ScriptFrame(t_s=0.0, bodies=bodies)]), scene.name)


@dataclass
class EmulatorOptions:
    """Where to serve and how. rate_hz: frames per wall second (Motive: 240)."""

    host: str = "127.0.0.1"
    command_port: int = proto.DEFAULT_COMMAND_PORT
    data_port: int = proto.DEFAULT_DATA_PORT
    multicast: bool = False
    multicast_group: str = proto.DEFAULT_MULTICAST_GROUP
    version: tuple[int, int] = proto.DEFAULT_VERSION
    rate_hz: float = 240.0
    loop: bool = False


class NatNetEmulator:
    """The emulator server. ``start()`` binds and runs two threads; ``stop()`` ends them.

    Use as a context manager in tests; ``command_port`` is the bound port (pass 0 for a free one).
    """

    def __init__(self, script: PoseScript, options: EmulatorOptions | None = None) -> None:
        self.script = script
        self.options = options or EmulatorOptions()
        self.version = self.options.version
        self.clients: set[tuple[str, int]] = set()
        self.requests: dict[int, int] = {}
        self.frames_sent = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._command: socket.socket | None = None
        self._data: socket.socket | None = None
        self._frame_number = 0
        self._current: list[proto.BodySample] = script.frames[0][1]

    @property
    def command_port(self) -> int:
        assert self._command is not None, "not started"
        return self._command.getsockname()[1]

    def start(self) -> NatNetEmulator:
        """Bind the command socket and start answering and streaming."""
        self._command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self._command.bind((self.options.host, self.options.command_port))
        self._command.settimeout(0.1)
        if self.options.multicast:
            self._data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
            self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            self._data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                                  socket.inet_aton(self.options.host))
        for target in (self._serve_commands, self._stream):
            thread = threading.Thread(target=target, name=f"natnet-emulator-{target.__name__}", daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self) -> None:
        """Stop both threads and close the sockets (idempotent)."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads = []
        for sock in (self._command, self._data):
            if sock is not None:
                sock.close()
        self._command = self._data = None

    def __enter__(self) -> NatNetEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- command port ---------------------------------------------------------

    def _reply(self, datagram: bytes, addr: tuple[str, int]) -> None:
        if self._command is not None:
            self._command.sendto(datagram, addr)

    def _serve_commands(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self._command.recvfrom(65536)  # type: ignore[union-attr]
            except (TimeoutError, OSError):
                continue
            request = proto.parse_request(data)
            if request is None:
                log.warning("natnet emulator: malformed request of %d bytes from %s", len(data), addr)
                continue
            self.handle(request[0], request[1], addr)

    def handle(self, message_id: int, text: str, addr: tuple[str, int]) -> None:
        """Answer one request from ``addr``."""
        with self._lock:
            self.requests[message_id] = self.requests.get(message_id, 0) + 1
        if message_id == proto.NAT_CONNECT:
            # The server info goes first, as Motive's does: a client streamed to before it knows the server's
            # NatNet version cannot parse the frame (the `natnet` package's client then raises TypeError).
            self._reply(proto.server_info(self.version, self.options.data_port, self.options.multicast,
                                          self.options.multicast_group), addr)
            with self._lock:
                self.clients.add(addr)
        elif message_id == proto.NAT_KEEPALIVE:
            with self._lock:
                self.clients.add(addr)
        elif message_id == proto.NAT_REQUEST_MODELDEF:
            self._reply(proto.model_definitions(self.script.descriptions, self.version), addr)
        elif message_id == proto.NAT_REQUEST_FRAMEOFDATA:
            self._reply(self._encode_current(), addr)
        elif message_id == proto.NAT_DISCONNECT:
            with self._lock:
                self.clients.discard(addr)
        elif message_id == proto.NAT_REQUEST:
            self._reply(proto.response(self._command_result(text)), addr)
        else:
            self._reply(proto.unrecognized(), addr)

    def _command_result(self, text: str) -> int:
        """String commands: "Bitstream,X.Y" switches the stream version; the rest are acknowledged."""
        if text.startswith("Bitstream,"):
            try:
                major, minor = (int(x) for x in text.split(",", 1)[1].split(".")[:2])
            except ValueError:
                return -1
            if (major, minor) not in proto.SUPPORTED_VERSIONS:
                return -1
            self.version = (major, minor)
        return 0

    # -- streaming ------------------------------------------------------------

    def _encode_current(self) -> bytes:
        with self._lock:
            number, bodies = self._frame_number, self._current
        return proto.frame_of_data(number, bodies, number / self.options.rate_hz, self.version)

    def send_raw(self, datagram: bytes) -> None:
        """Send any datagram to the stream's receivers (tests inject broken packets with this)."""
        if self.options.multicast and self._data is not None:
            self._data.sendto(datagram, (self.options.multicast_group, self.options.data_port))
            return
        with self._lock:
            clients = sorted(self.clients)
        for addr in clients:
            self._reply(datagram, addr)

    def _stream(self) -> None:
        period_s = 1.0 / self.options.rate_hz
        frames = self.script.frames
        times = [t - frames[0][0] for t, _ in frames]
        duration_s = times[-1] + period_s
        next_due = time.monotonic()
        while not self._stop.is_set():
            # the script advances with stream time, so a 50 Hz script plays at its own pace
            t = self._frame_number * period_s
            if self.options.loop:
                t %= duration_s
            with self._lock:
                self._current = frames[bisect.bisect_right(times, t) - 1][1]
            try:
                self.send_raw(self._encode_current())
            except OSError as exc:
                log.warning("natnet emulator: send failed: %s", exc)
            self.frames_sent += 1
            with self._lock:
                self._frame_number += 1
            next_due += period_s
            delay = next_due - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_due = time.monotonic()  # fell behind (a busy machine): do not burst to catch up

"""The viewers live, against a real episode: `tamp up --view-save`, a `tamp view --live` joining late, `tamp foxglove`.

One demo 1 episode (`tamp up ... --speed 0`, every service its own process) runs with
`tamp view --live --save LIVE.rrd` started by `tamp up --view-save` before the services
(so it hears everything), a second `tamp view --live --save LATE.rrd` started once the robot
executes the plan (it has to catch up on the scene, the plan and the world), and
`tamp foxglove` with a client speaking Foxglove's WebSocket protocol subscribed to the
transforms, the scene boxes and the plan. Afterwards `tamp view LOG --save LOG.rrd` draws the
recorder's log of the same episode, and the recordings are compared.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pytest
import rerun as rr
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from services.bus import viz
from services.bus.config import BusOptions, build_config
from services.bus.follow import Follower
from services.bus.session import Bus
from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.kernel.stretch_urdf import stretch_model
from services.recorder.logfile import read_messages
from tests.netutil import free_port, wait_listening, wait_until
from tests.replay.foxglove_client import FoxgloveSession, open_session

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("live_viewers")]
"""One worker runs the whole module (pytest-xdist --dist loadgroup): the episode of the module-scoped fixture
is then run once, not once per worker that draws one of these tests."""

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "scenes" / "soup_demo1.json"
EPISODE_TIMEOUT_S = 400


def tamp_process(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "services.cli", *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@dataclass
class Output:
    """A process's output lines, read as they come (so a test can wait for one)."""

    proc: subprocess.Popen
    lines: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def has(self, text: str) -> bool:
        return any(text in line for line in self.lines)

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def stop(self, timeout_s: float = 60.0) -> int:
        """SIGINT (a user's Ctrl-C), then wait; only called once the process said it runs (its handler is set)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"{self.proc.args[3]} did not stop on SIGINT:\n{self.text[-3000:]}") from None


@dataclass
class Run:
    log: Path
    live: Path
    late: Path
    from_log: Path
    up: Output
    late_view: Output
    foxglove: Output
    client: FoxgloveSession


def _rerun_cli() -> str:
    return str(Path(sys.executable).parent / "rerun")


class SimHold:
    """A bus client that holds the simulator (services.bus.follow) from the first step until released."""

    def __init__(self, endpoint: str) -> None:
        self.bus = Bus("hold", build_config(BusOptions(connect=[endpoint])))
        self.bus.declare_health()  # the simulator waits only for followers whose token it sees
        self.follower = Follower(self.bus, "hold")
        self.held = threading.Event()
        self.bus.subscribe(m.ROBOT_STATE, self._on_state)

    def _on_state(self, state: m.RobotState) -> None:
        if state.command_id and not self.held.is_set():
            self.follower.handled(state.header.stamp_ns)
            self.held.set()

    def release(self) -> None:
        self.follower.release()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    tmp = tmp_path_factory.mktemp("live")
    log, live, late, from_log = tmp / "d1.mcap", tmp / "live.rrd", tmp / "late.rrd", tmp / "log.rrd"
    port, ws_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    up = Output(tamp_process("up", str(SCENE), "--speed", "0", "--log", str(log), "--listen", endpoint,
                             "--view-save", str(live), "--timeout", str(EPISODE_TIMEOUT_S - 60)))
    late_view = foxglove = client = hold = None
    try:
        wait_listening("127.0.0.1", port, 60)
        # at --speed 0 demo 1 could end before a late `tamp view --live` has started and asked for what it
        # missed (it would catch up on nothing): the simulator is held from the first step until it has
        hold = SimHold(endpoint)
        foxglove = Output(tamp_process("foxglove", "--port", str(ws_port), "--connect", endpoint))
        wait_until(lambda: foxglove.has("serving ws://"), 60, f"tamp foxglove serving\n{foxglove.text}")
        client = open_session(f"ws://127.0.0.1:{ws_port}")
        client.subscribe({1: m.VIZ_TRANSFORMS_KEY, 2: "tamp/viz/scene", 3: m.PLAN.key})

        def pump_until(condition, timeout_s: float, what: str) -> None:
            client.wait_for(lambda: condition() or up.proc.poll() is not None, timeout_s, what)

        pump_until(lambda: up.has("[1/"), 240, "the first step of the plan")
        assert up.proc.poll() is None, f"the episode ended before the late view could join:\n{up.text[-3000:]}"
        late_view = Output(tamp_process("view", "--live", "--connect", endpoint, "--save", str(late)))
        pump_until(lambda: late_view.has("tamp view: live"), 120, "the late view")
        assert up.proc.poll() is None, f"the episode ended before the late view caught up:\n{up.text[-3000:]}"
        assert hold.held.is_set(), "the simulator was not held for the late view"
        hold.release()
        pump_until(lambda: False, EPISODE_TIMEOUT_S, "the end of the episode")
        assert up.proc.wait(60) == 0, up.text[-4000:]
        late_view.stop()
        foxglove.stop()
        done = subprocess.run([sys.executable, "-m", "services.cli", "view", str(log), "--save", str(from_log)],
                              cwd=REPO, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        yield Run(log, live, late, from_log, up, late_view, foxglove, client)
    finally:
        for proc in (up, late_view, foxglove):
            if proc is not None and proc.proc.poll() is None:
                # SIGINT first: a killed `tamp up` would leave its services running (each has its own session)
                try:
                    proc.stop()
                except AssertionError:
                    pass
        if client is not None:
            client.ws.close()
        if hold is not None:
            hold.bus.close()


def _entities(rrd: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(rrd).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def _final_translation(batches: list) -> tuple[float, ...]:
    """The translation logged at the latest sim time (the pose the viewer shows at the end)."""
    rows = []
    for batch in batches:
        if "sim_time" not in batch.schema.names or "Transform3D:translation" not in batch.schema.names:
            continue
        times = batch.column("sim_time").cast(pa.int64()).to_pylist()  # ns (a duration column)
        for t, value in zip(times, batch.column("Transform3D:translation").to_pylist(), strict=True):
            if t is not None and value:
                rows.append((t, tuple(value[0])))
    assert rows
    last = max(t for t, _ in rows)
    return [v for t, v in rows if t == last][-1]


def _texts(batches: list) -> str:
    """Every text logged on the entity, sorted (chunks may batch rows differently in two recordings)."""
    return " ".join(sorted(str(v) for b in batches for name in b.schema.names if "text" in name.lower()
                           for v in b.column(name).to_pylist() if v))


@pytest.mark.parametrize("name", ["live", "late"])
def test_the_live_recordings_are_valid(run: Run, name: str) -> None:
    rrd = getattr(run, name)
    verified = subprocess.run([_rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=300)
    assert verified.returncode == 0, verified.stdout + verified.stderr


def test_the_live_view_draws_what_the_log_view_draws(run: Run) -> None:
    live, logged = _entities(run.live), _entities(run.from_log)
    assert set(live) == set(logged), (f"only live: {sorted(set(live) - set(logged))}; "
                                      f"only from the log: {sorted(set(logged) - set(live))}")
    scene = load_scene(str(SCENE))
    for link in stretch_model().links:  # the Stretch, link by link from its URDF
        assert f"/world/robot/urdf/{link}" in live, link
    for obj in scene.objects:
        assert f"/world/objects/{obj.name}/shape" in live, obj.name
    for path in ["/world/robot", *(f"/world/objects/{o.name}" for o in scene.objects)]:
        assert _final_translation(live[path]) == pytest.approx(_final_translation(logged[path]), abs=1e-9), path
    plan = _texts(live["/plan"])
    assert "grip ladle" in plan and "succeeded" in plan
    assert _texts(live["/plan"]) == _texts(logged["/plan"])  # the plan and its active step, each time alike
    assert run.up.has("view up")


def test_a_view_joining_mid_episode_catches_up_on_scene_plan_and_world(run: Run) -> None:
    late = _entities(run.late)
    caught = next(line for line in run.late_view.lines if "caught up on" in line)
    assert int(caught.split("caught up on ")[1].split()[0]) >= 3, caught  # scene, plan, world state, status
    scene = load_scene(str(SCENE))
    for obj in scene.objects:  # published once, long before it joined
        assert f"/world/objects/{obj.name}/shape" in late, obj.name
    assert "/world/environment/boundary" in late and "/world/plan/steps/00/base" in late
    assert "grip ladle" in _texts(late["/plan"])
    logged = _entities(run.from_log)
    for path in ["/world/robot", *(f"/world/objects/{o.name}" for o in scene.objects)]:
        assert _final_translation(late[path]) == pytest.approx(_final_translation(logged[path]), abs=1e-9), path


def test_foxglove_serves_every_topic_with_its_schema_and_the_transforms(run: Run) -> None:
    channels = run.client.channels
    for topic in m.TOPICS:
        if "*" in topic.key:
            continue
        channel = channels[topic.key]
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema", channel
        assert channel["schemaName"] == m.schema_name(topic.type)
        assert json.loads(channel["schema"]) == json.loads(json.dumps(m.json_schema(topic.type)))
    transforms = channels[m.VIZ_TRANSFORMS_KEY]
    assert transforms["encoding"] == "protobuf" and transforms["schemaName"] == "foxglove.FrameTransforms"
    received = run.client.messages.get(1, [])
    assert len(received) > 10, f"{len(received)} transforms received"
    children = {tf.child_frame_id for _, data in received for tf in viz.decode_transforms(data).transforms}
    scene = load_scene(str(SCENE))
    assert {"stretch", *(o.name for o in scene.objects)} <= children
    log_time, data = received[-1]
    [first, *_] = viz.decode_transforms(data).transforms
    assert log_time == first.timestamp.ToNanoseconds()  # the message time is the sim time of the poses
    [(_, boxes), *_] = run.client.messages[2]
    update = SceneUpdate.FromString(boxes)
    frames = {entity.frame_id for entity in update.entities}
    assert {o.name for o in scene.objects} <= frames and all(e.cubes or e.lines for e in update.entities)
    assert json.loads(run.client.messages[3][-1][1])["status"] == "solved"


def test_the_viewers_never_publish(run: Run) -> None:
    senders = {msg.sender for msg in read_messages(run.log)}
    assert senders and not senders & {"view", "foxglove"}, senders
    assert "forwarded" in run.foxglove.text and "drew" in run.late_view.text

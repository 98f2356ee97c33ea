"""Issue 2: malformed payloads on every key the services listen to; everyone stays up and counts them.

The real services run as processes on a real Zenoh router (recorder, mocap, motion, bridge,
planner). A probe publishes every kind of :mod:`tests.fuzz.malformed` payload on ten keys, a
few odd-but-valid ones, payloads with broken attachments, and well-formed messages that are
semantically wrong. Then: every process is alive and healthy, a valid MotionRequest still gets
a feasible reply, a valid RobotCommand still runs to success, mocap still publishes frames,
each semantically wrong request got a refusal that says why, and each service's DropReport
on tamp/drops/<service> counts exactly the refused payloads on the keys it subscribes to. The
recorder drops exactly the refused payloads and the broken attachments, and its log reads back.

The planner runs a scene whose goal already holds, so its episode is over at once and the
bridge is idle: the refusal reasons checked below are then the commands' own faults, not "busy".
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import pytest

from services.bus.config import BusOptions, build_config
from services.bus.session import Bus
from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.recorder.logfile import read_messages
from tests.fuzz.malformed import accepted_oddities, refused_payloads
from tests.motion.worlds import initial_world
from tests.netutil import holds_within, router_in_thread

REPO = Path(__file__).resolve().parents[2]
DEMO_SCENE = REPO / "scenes" / "soup_demo1.json"
SERVICES = ("recorder", "mocap", "motion", "bridge", "planner")
START_TIMEOUT_S = 120.0
REPLY_TIMEOUT_S = 30.0

TARGETS = (m.ROBOT_COMMAND, m.MOTION_REQUEST, m.MOTION_REPLY, m.WORLD_STATE, m.WORLD_EVENT, m.SIM_TRUTH,
           m.ROBOT_STATE, m.ROBOT_FEEDBACK, m.SIM_CLOCK, m.SCENE)
"""The keys the malformed payloads go to: every key one of the services decodes."""

SUBSCRIBED: dict[str, set[str]] = {
    "bridge": {m.ROBOT_COMMAND.key},
    "motion": {m.MOTION_REQUEST.key, m.SIM_CLOCK.key},
    "mocap": {m.SIM_TRUTH.key, m.ROBOT_STATE.key, m.SCENE.key},
    "planner": {m.WORLD_STATE.key, m.WORLD_EVENT.key, m.ROBOT_FEEDBACK.key, m.ROBOT_STATE.key,
                m.MOTION_REPLY.key},
}
"""What each service subscribes to (read from its service module), hence where it must count drops. Mocap and
the planner take the time base from the robot state's stamps (Bus.follow_stamps), not from tamp/sim/clock."""

pytestmark = pytest.mark.integration

BROKEN_ATTACHMENTS = (b"\xff\xfe not utf-8", b"fuzzer\x1f-1\x1f-5", None)
"""Attachments the recorder cannot use (undecodable, negative seq and stamp, none at all)."""


def wait_for(predicate: Callable[[], bool], timeout_s: float) -> bool:
    return holds_within(predicate, timeout_s, poll_s=0.05)


@dataclass
class Probe:
    """The test's own bus client: publishes the payloads, collects replies, feedback and drop reports."""

    bus: Bus
    lock: threading.Lock = field(default_factory=threading.Lock)
    drops: dict[str, m.DropReport] = field(default_factory=dict)
    replies: dict[str, m.MotionReply] = field(default_factory=dict)
    feedback: dict[str, list[m.RobotFeedback]] = field(default_factory=dict)
    sim_ns: int = 0
    mocap_frames: int = 0

    def start(self) -> None:
        self.bus.subscribe(m.MOCAP_FRAME, self._on_frame)
        self.bus.subscribe(m.DROPS, self._on_drops)
        self.bus.subscribe(m.MOTION_REPLY, self._on_reply)
        self.bus.subscribe(m.ROBOT_FEEDBACK, self._on_feedback)
        self.bus.subscribe(m.SIM_CLOCK, self._on_clock)

    def _on_frame(self, msg: m.MocapFrame) -> None:
        with self.lock:
            self.mocap_frames += 1

    def _on_drops(self, msg: m.DropReport) -> None:
        with self.lock:
            self.drops[msg.header.sender] = msg

    def _on_reply(self, msg: m.MotionReply) -> None:
        with self.lock:
            self.replies[msg.request_id] = msg

    def _on_feedback(self, msg: m.RobotFeedback) -> None:
        with self.lock:
            self.feedback.setdefault(msg.command_id, []).append(msg)

    def _on_clock(self, msg: m.SimClock) -> None:
        # only the bridge's clock: the probe itself sends odd clocks from "fuzzer"
        if msg.header.sender == "bridge":
            self.sim_ns = max(self.sim_ns, msg.sim_time_ns)

    def dropped(self, service: str) -> dict[str, int] | None:
        with self.lock:
            report = self.drops.get(service)
        return dict(report.dropped) if report is not None else None


@dataclass
class System:
    procs: dict[str, subprocess.Popen]
    logs: dict[str, Path]
    probe: Probe
    log_path: Path

    def tails(self) -> str:
        return "\n".join(f"--- {name} (exit {self.procs[name].poll()}):\n"
                         + "\n".join(path.read_text(errors="replace").splitlines()[-15:])
                         for name, path in self.logs.items())


def _goal_holds_scene(tmp_path: Path) -> Path:
    """soup_demo1 with a goal that holds at the start (the episode ends at once)."""
    data = json.loads(DEMO_SCENE.read_text())
    data["task"]["goal"] = ["not is_robot_carrying"]
    path = tmp_path / "goal_holds.json"
    path.write_text(json.dumps(data))
    return path


def _stop(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


@pytest.fixture
def system(tmp_path: Path) -> Iterator[System]:
    with router_in_thread() as endpoint:
        yield from _system_on(endpoint, tmp_path)


def _system_on(endpoint: str, tmp_path: Path) -> Iterator[System]:
    scene = str(_goal_holds_scene(tmp_path))
    log_path = tmp_path / "episode.mcap"
    argvs = {
        "recorder": ["record", "-o", str(log_path)],
        "mocap": ["mocap", "--source", "sim", "--scene", scene],
        "motion": ["motion"],
        "bridge": ["bridge", "--scene", scene, "--speed", "0"],
        "planner": ["planner", "--scene", scene],
    }
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Path] = {}
    probe = Probe(Bus("fuzzer", build_config(BusOptions(connect=[endpoint]))))
    probe.start()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        for name in SERVICES:
            logs[name] = tmp_path / f"{name}.log"
            with logs[name].open("wb") as out:
                procs[name] = subprocess.Popen(
                    [sys.executable, "-m", "services.cli", *argvs[name], "--connect", endpoint],
                    cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        system = System(procs, logs, probe, log_path)
        missing = probe.bus.wait_for_services(set(SERVICES), START_TIMEOUT_S)
        assert not missing, f"not up: {missing}\n{system.tails()}"
        assert wait_for(lambda: probe.sim_ns > 0, 30.0), "no sim clock from the bridge"
        yield system
    finally:
        probe.bus.close()
        for name in reversed(SERVICES):
            if name in procs:
                _stop(procs[name])


# -- well-formed but semantically wrong inputs ---------------------------------------------------


def _world() -> m.MotionWorld:
    scene = load_scene(DEMO_SCENE)
    return initial_world(scene)


def bad_motion_requests() -> dict[str, m.MotionRequest]:
    """Requests that decode but cannot be planned: each must be answered infeasible, with a reason."""
    world = _world()
    replace = msgspec.structs.replace
    far = [m.ObjectState(name="ladle", pose=m.Pose(position=(1e300, 1e300, 1e300)))]
    worlds_and_steps = {
        "unknown_object": (world, "gofromto idle loc1 unicorn loc1", 0),
        "missing_location": (world, "gofromto idle loc1 ladle loc99", 0),
        "object_at_1e300": (replace(world, objects=far), "gofromto idle loc1 ladle loc1", 0),
        "holding_a_ghost": (replace(world, held="ghost", held_loc=99), "ungrip ghost", 0),
        "negative_seed": (world, "gofromto idle loc1 ladle loc1", -1),
    }
    return {f"bad/{name}": m.MotionRequest(request_id=f"bad/{name}", step=Step.parse(step), mode="simulate", seed=seed,
                                           world=w)
            for name, (w, step, seed) in worlds_and_steps.items()}


def bad_commands() -> dict[str, tuple[m.RobotCommand, str]]:
    """Commands that decode but must be refused, with a fragment the refusal reason must contain."""
    traj = m.Trajectory
    cases = {
        "lift_too_high": (dict(kind="trajectory", trajectory=traj(arm=[(3.0, 0.0)])), "trajectory.arm[0].z"),
        "arm_negative": (dict(kind="trajectory", trajectory=traj(pre_arm=[(0.5, -1.0)])),
                         "trajectory.pre_arm[0].d"),
        "gripper_huge": (dict(kind="trajectory", trajectory=traj(gripper_m=5.0)), "trajectory.gripper_m"),
        "base_off_the_map": (dict(kind="trajectory", trajectory=traj(base=[(100.0, 100.0, 0.0)])),
                             "trajectory.base[0]"),
        "base_at_1e300": (dict(kind="trajectory", trajectory=traj(base=[(1e300, -1e300, 0.0)])),
                          "trajectory.base[0]"),
        "grip_unknown_object": (dict(kind="grip", object="unicorn"), "unicorn"),
        "unknown_speed_cap": (dict(kind="trajectory", speeds={"warp_m_s": 1.0}), "speeds.warp_m_s"),
        "negative_speed_cap": (dict(kind="trajectory", speeds={"base_m_s": -1.0}), "speeds.base_m_s"),
        "bad_effect": (dict(kind="trajectory", effect={"kind": "explode"}), "effect.kind"),
        "grasp_loc_out_of_range": (dict(kind="grip", object="ladle", grasp_loc=99), "grasp_loc 99"),
        "ungrip_not_held": (dict(kind="ungrip", object="ladle"), "ungrip ladle"),
    }
    return {f"bad/{name}": (m.RobotCommand(command_id=f"bad/{name}", **kw), fragment)
            for name, (kw, fragment) in cases.items()}


# -- the test ----------------------------------------------------------------------------------


def _decodes(payload: bytes, msg_type: type) -> bool:
    try:
        m.decode(payload, msg_type)
    except (msgspec.ValidationError, msgspec.DecodeError):
        return False
    return True


def _send_everything(probe: Probe) -> tuple[int, int]:
    """Publish every payload; returns (refused payloads per key, payloads sent in all)."""
    per_key = 0
    sent = 0
    for topic in TARGETS:
        payloads = refused_payloads(topic.type)
        per_key = len(payloads)
        for payload in payloads.values():
            probe.bus.publish_raw(topic.key, payload, encoding="application/json")
            sent += 1
    # odd but valid clocks (sim time 7 ns is long past, so followed clocks do not move)
    for payload in accepted_oddities(m.SimClock).values():
        probe.bus.publish_raw(m.SIM_CLOCK.key, payload, encoding="application/json")
        sent += 1
    valid_clock = m.encode(m.SimClock(sim_time_ns=0, speed=1.0))
    for attachment in BROKEN_ATTACHMENTS:
        probe.bus.session.put(m.SIM_CLOCK.key, valid_clock, attachment=attachment)
        sent += 1
    return per_key, sent


def test_services_survive_and_count_malformed_payloads(system: System) -> None:
    probe = system.probe
    assert wait_for(lambda: all(probe.dropped(s) == {} for s in SUBSCRIBED), 15.0), (
        f"services report drops before any bad payload: {probe.drops}")

    per_key, _ = _send_everything(probe)
    assert per_key >= 30

    motion_requests = bad_motion_requests()
    for request in motion_requests.values():
        probe.bus.publish(m.MOTION_REQUEST, request)
    commands = bad_commands()
    for command, _fragment in commands.values():
        probe.bus.publish(m.ROBOT_COMMAND, command, stamp_ns=probe.sim_ns)

    # everyone is still there and still answers
    for name, proc in system.procs.items():
        assert proc.poll() is None, f"{name} died\n{system.tails()}"
    assert not probe.bus.wait_for_services(set(SERVICES), 10.0), system.tails()
    valid = m.MotionRequest(request_id="valid", step=Step.parse("gofromto idle loc1 ladle loc1"),
                              mode="simulate", seed=0,
                            world=_world())
    probe.bus.publish(m.MOTION_REQUEST, valid)
    assert wait_for(lambda: "valid" in probe.replies, REPLY_TIMEOUT_S), system.tails()
    assert probe.replies["valid"].feasible, probe.replies["valid"].reason
    # the bridge still runs a good command, and mocap still turns the simulator's truth into frames
    frames_before = probe.mocap_frames
    probe.bus.publish(m.ROBOT_COMMAND, m.RobotCommand(command_id="good", kind="trajectory",
                                                      trajectory=m.Trajectory(arm=[(0.5, 0.1)])),
                      stamp_ns=probe.sim_ns)
    assert wait_for(lambda: [f.status for f in probe.feedback.get("good", [])] == ["accepted", "succeeded"],
                    REPLY_TIMEOUT_S), (probe.feedback.get("good"), system.tails())
    assert wait_for(lambda: probe.mocap_frames > frames_before, REPLY_TIMEOUT_S), system.tails()

    # semantically wrong requests and commands: refusals that say why, not crashes
    assert wait_for(lambda: all(rid in probe.replies for rid in motion_requests), REPLY_TIMEOUT_S), (
        sorted(set(motion_requests) - set(probe.replies)))
    for rid in motion_requests:
        reply = probe.replies[rid]
        assert not reply.feasible and reply.reason and reply.stage, (rid, reply)
    assert wait_for(lambda: all(cid in probe.feedback for cid in commands), REPLY_TIMEOUT_S), (
        sorted(set(commands) - set(probe.feedback)))
    for cid, (_command, fragment) in commands.items():
        statuses = [(f.status, f.reason) for f in probe.feedback[cid]]
        assert len(statuses) == 1 and statuses[0][0] == "refused", (cid, statuses)
        assert fragment in statuses[0][1], (cid, statuses)

    # every service counted exactly the refused payloads on the keys it decodes
    # the odd clocks count only if this schema refuses them (today it accepts all: see tests.fuzz.malformed)
    odd_refused = sum(1 for p in accepted_oddities(m.SimClock).values() if not _decodes(p, m.SimClock))
    expected = {service: {key: per_key + (odd_refused if key == m.SIM_CLOCK.key else 0)
                          for key in sorted(keys)}
                for service, keys in SUBSCRIBED.items()}
    assert wait_for(lambda: all(probe.dropped(s) == expected[s] for s in SUBSCRIBED), 20.0), [
        f"{s} {key}: counted {probe.dropped(s).get(key)}, expected {want}"
        for s in SUBSCRIBED for key, want in expected[s].items() if probe.dropped(s).get(key) != want]
    for name, proc in system.procs.items():
        assert proc.poll() is None, f"{name} died\n{system.tails()}"

    # the recorder: refused every malformed payload, kept the rest, and its log is readable
    assert _stop(system.procs["recorder"]) == 0, system.tails()
    summary = system.logs["recorder"].read_text()
    dropped = dict(re.findall(r"(malformed|unknown_key|no_attachment) (\d+)", summary.splitlines()[-1]))
    assert dropped == {"malformed": str(per_key * len(TARGETS) + odd_refused), "unknown_key": "0",
                       "no_attachment": str(len(BROKEN_ATTACHMENTS))}, summary
    logged = list(read_messages(system.log_path))
    logged_commands = {msgspec.json.decode(x.data).get("command_id") for x in logged
                       if x.topic == m.ROBOT_COMMAND.key}
    assert set(commands) <= logged_commands
    fuzzer_clocks = [x for x in logged if x.topic == m.SIM_CLOCK.key and x.sender == "fuzzer"]
    assert len(fuzzer_clocks) == len(accepted_oddities(m.SimClock)) - odd_refused

"""Run `tamp up` as a user would (a subprocess) and read back what its log holds.

``run_up`` runs an episode to its end. ``LiveEpisode`` follows one while it runs, so a test can act
when something happens (a service's pid printed, the robot moving in a step) instead of after a
fixed time: it reads the launcher's lines and hears the bus through a probe client of its own.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from services.bus.config import BusOptions, build_config
from services.bus.follow import Follower
from services.bus.session import Bus
from services.kernel import messages as m
from services.recorder.logfile import read_messages
from tests.netutil import free_port

REPO = Path(__file__).resolve().parents[2]
EPISODE_TIMEOUT_S = 480
"""Wall-clock bound on one episode: it only decides when a hung episode is given up. soup_and_sugar, the
longest (14 steps), takes about 5 minutes on 2 cores loaded by other jobs; demo 1 about one."""


@dataclass
class Episode:
    """A finished `tamp up` run: exit code, printed lines, and its log by topic.

    A topic's messages are decoded when a test first asks for them (``of``): a log is mostly mocap frames
    and sim samples that few tests read, and decoding all of them was a second of CPU per episode.
    """

    code: int
    out: str
    log: Path
    raw: dict[str, list[tuple[str, bytes]]] = field(default_factory=lambda: defaultdict(list), repr=False)
    """topic -> (message encoding, payload) of every message, in log order."""
    stamps: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list), repr=False)
    keys: set[tuple[str, str, int]] = field(default_factory=set, repr=False)
    _decoded: dict[str, list[Any]] = field(default_factory=dict, repr=False)

    def of(self, topic: m.Topic) -> list[Any]:
        """The topic's messages, typed (protobuf ones as bytes)."""
        if topic.key not in self._decoded:
            self._decoded[topic.key] = [m.decode(data, topic.type) if encoding == "json" else data
                                        for encoding, data in self.raw.get(topic.key, [])]
        return self._decoded[topic.key]

    def log_lines(self, service: str) -> list[str]:
        """What ``service`` logged on tamp/log/<service>, as "level: text"."""
        return [f"{r.level}: {r.text}" for _, data in self.raw.get(m.log_key(service), [])
                for r in [m.decode(data, m.LogRecord)]]

    def lockstep_stalls(self) -> list[str]:
        """The bridge's warnings that it let a stalled follower go (services.bus.follow): a follower that held
        the simulator and then said nothing for 10 s, which no episode should have."""
        return [line for line in self.log_lines("bridge") if "lockstep:" in line]

    def why(self, limit: int = 12) -> str:
        """The launcher's lines, then what the log says went wrong: each plan (its cause and first steps), the
        infeasible motion replies (step, stage, reason) and the feedback that was not a success.

        For an assertion's message: a run that fails once in a while in CI leaves only what pytest
        prints, and "infeasible: goal unreachable" alone does not say whether the world, the motion
        planner or the timing was wrong.
        """
        lines = [self.out, "--- from the log:"]
        for plan in self.of(m.PLAN):
            lines.append(f"plan {plan.plan_id} ({plan.status}, cause {plan.cause!r}, world revision "
                         f"{plan.world_revision}): {', '.join(str(s) for s in plan.steps[:3])}")
        refused = [r for r in self.of(m.MOTION_REPLY) if not r.feasible]
        for reply in refused[:limit]:
            lines.append(f"motion {reply.request_id} '{reply.step}': {reply.stage}: {reply.reason}")
        if len(refused) > limit:
            lines.append(f"... and {len(refused) - limit} more infeasible motion replies")
        for fb in self.of(m.ROBOT_FEEDBACK):
            if fb.status not in ("accepted", "succeeded"):
                lines.append(f"feedback {fb.command_id} {fb.status} at {fb.header.stamp_ns / 1e9:.2f} s: {fb.reason}")
        return "\n".join(lines)

    @property
    def topics(self) -> set[str]:
        """Every topic the log holds a message on."""
        return set(self.raw)

    def metadata(self) -> dict[str, dict[str, str]]:
        with open(self.log, "rb") as f:
            return {rec.name: dict(rec.metadata) for rec in make_reader(f).iter_metadata()}

    def channels(self) -> list[tuple[str, str, bytes]]:
        """(topic, schema name, schema data) of every channel."""
        with open(self.log, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None, "the log has no summary: it was not finished cleanly"
        return [(ch.topic, summary.schemas[ch.schema_id].name, summary.schemas[ch.schema_id].data)
                for ch in summary.channels.values()]


def up_argv(scene: str | Path, log: Path, endpoint: str, *extra: str) -> list[str]:
    """`tamp up SCENE --speed 0 --log LOG --listen ENDPOINT EXTRA`; a scene name means scenes/<name>.json.

    A later ``--speed`` in ``extra`` wins (argparse keeps the last), for the tests whose property needs
    simulated time to pass at a bounded rate; they say why.
    """
    path = scene if isinstance(scene, Path) else REPO / "scenes" / f"{scene}.json"
    return [sys.executable, "-m", "services.cli", "up", str(path), "--speed", "0", "--log", str(log),
            "--listen", endpoint, *extra]


def run_up(scene: str | Path, log: Path, *extra: str, endpoint: str | None = None) -> Episode:
    """`tamp up scenes/<scene>.json --speed 0 --log LOG ...`, then the log decoded by topic.

    endpoint: where its router listens (default a free TCP port of this machine).
    """
    argv = up_argv(scene, log, endpoint or f"tcp/127.0.0.1:{free_port()}", *extra)
    proc = subprocess.Popen(argv, cwd=REPO, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        out, _ = proc.communicate(timeout=EPISODE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        out = stop_launcher(proc)
        raise AssertionError(f"tamp up did not finish within {EPISODE_TIMEOUT_S} s:\n{out[-4000:]}") from None
    finally:
        # also when pytest-timeout or Ctrl-C interrupts the test: SIGINT, as a user's Ctrl-C, makes the
        # launcher stop its services (each in a session of its own, so a SIGKILL of the launcher alone would
        # leave them running, and loading the machine, for the rest of the suite)
        if proc.poll() is None:
            stop_launcher(proc)
    return read_episode(proc.returncode, out, log)


def stop_launcher(proc: subprocess.Popen) -> str:
    """Stop a `tamp up` that is still running the way Ctrl-C does, so it stops its services; what it printed."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""


def read_episode(code: int, out: str, log: Path) -> Episode:
    """An Episode with its log read by topic (decoded when a test asks, see Episode.of)."""
    episode = Episode(code, out, log)
    if log.exists():
        for msg in read_messages(log):
            episode.keys.add((msg.topic, msg.sender, msg.seq))
            episode.raw[msg.topic].append((msg.message_encoding, msg.data))
            episode.stamps[msg.topic].append(msg.publish_time_ns)
    return episode


def rate_hz(stamps_ns: list[int]) -> float:
    """Messages per second of the time base over the span they cover."""
    span = (max(stamps_ns) - min(stamps_ns)) / 1e9
    return (len(stamps_ns) - 1) / span


def plan_causes(episode: Episode) -> list[str]:
    return [p.cause for p in episode.of(m.PLAN)]


def dump(obj: Any) -> str:
    return json.dumps(obj, indent=1, default=str)[:4000]


_STARTED = re.compile(r"tamp up: (\w+) (?:up|died \(code -?\d+\); restarted) \(pid (\d+)\)")


class LiveEpisode:
    """`tamp up` while it runs: its lines, each service's pid, and what a probe client hears on the bus.

    Every wait is on an event (a line printed, a message heard, the launcher's exit) with a deadline
    that only decides when to give up, never a fixed time for something to happen.
    """

    def __init__(self, scene: str | Path, log: Path, *extra: str) -> None:
        self.log = log
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.lines: list[str] = []
        self.pids: dict[str, int] = {}
        self.robot: m.RobotState | None = None
        self.statuses: list[m.EpisodeStatus] = []
        self.feedback: list[m.RobotFeedback] = []
        self.clock_ns = 0
        self._changed = threading.Condition()
        self._probe: Bus | None = None
        self._follower: Follower | None = None
        self.proc = subprocess.Popen(up_argv(scene, log, self.endpoint, *extra), cwd=REPO, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self._reader = threading.Thread(target=self._read_lines, name="tamp-up-lines", daemon=True)
        self._reader.start()

    # -- what happens, as it happens --------------------------------------------------

    def _read_lines(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith("tamp up: router up") and self._probe is None:
                try:
                    self._open_probe()  # the router listens: the probe connects before any service starts
                except Exception as exc:  # noqa: BLE001 - reported by wait_for; the lines must still be read
                    self.lines.append(f"(the test's probe could not connect: {exc})\n")
            with self._changed:
                self.lines.append(line)
                started = _STARTED.search(line)
                if started:
                    self.pids[started.group(1)] = int(started.group(2))
                self._changed.notify_all()
        self.proc.wait()
        with self._changed:
            self._changed.notify_all()

    def _open_probe(self) -> None:
        bus = Bus("probe", build_config(BusOptions(connect=[self.endpoint])))
        bus.subscribe(m.ROBOT_STATE, self._heard("robot"))
        bus.subscribe(m.EPISODE_STATUS, self._heard("statuses"))
        bus.subscribe(m.ROBOT_FEEDBACK, self._heard("feedback"))
        bus.subscribe(m.SIM_CLOCK, self._on_clock)
        bus.declare_health()  # the simulator waits for a follower only while its health token is there
        self._follower = Follower(bus, "probe")
        self._probe = bus

    def _heard(self, attribute: str) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            with self._changed:
                held = getattr(self, attribute)
                if isinstance(held, list):
                    held.append(msg)
                else:
                    setattr(self, attribute, msg)
                self._changed.notify_all()
        return callback

    def _on_clock(self, msg: m.SimClock) -> None:
        with self._changed:
            if msg.header.sender == "bridge":
                self.clock_ns = max(self.clock_ns, msg.sim_time_ns)

    def wait_for(self, condition: Callable[[], bool], what: str, timeout_s: float = EPISODE_TIMEOUT_S) -> None:
        """Block until ``condition`` holds (checked whenever a line or a message arrives).

        The probe follows the simulator (services.bus.follow) meanwhile: each robot state the condition was
        found false on is reported handled, and once it holds the simulator is held within the lockstep lead
        of that state until the test acts (``kill``, ``release``). So the test's action lands within 1 s of
        sim time of what it waited for, however late the test's thread gets to run.
        Fails naming ``what`` with the launcher's output if the episode ends first or the deadline passes.
        """

        def met() -> bool:
            if condition():
                return True
            if self.robot is not None and self._follower is not None:
                self._follower.handled(self.robot.header.stamp_ns)
            return False

        with self._changed:
            ended = self._changed.wait_for(lambda: met() or self.proc.poll() is not None, timeout_s)
            if ended and condition():
                return
        raise AssertionError(f"{'the episode ended' if ended else f'{timeout_s:.0f} s passed'} before {what}:\n"
                             + "".join(self.lines[-40:]))

    def robot_in(self, command_id: str, moving: bool = True) -> bool:
        """The latest robot state runs ``command_id`` (and moves); call inside wait_for's condition."""
        return self.robot is not None and self.robot.command_id == command_id and self.robot.moving == moving

    def kill(self, service: str) -> int:
        """SIGKILL a service of the episode (its pid as the launcher printed it); the sim time it happened."""
        with self._changed:
            pid = self.pids.pop(service)
            at_ns = self.clock_ns
        os.kill(pid, signal.SIGKILL)
        self.release()
        return at_ns

    def release(self) -> None:
        """Let the simulator run on without the probe (it held it since its last ``wait_for`` was met)."""
        if self._follower is not None:
            self._follower.release()

    def finish(self, timeout_s: float = EPISODE_TIMEOUT_S) -> Episode:
        """Wait for `tamp up` to end; the episode with its log decoded."""
        self.release()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.close()
            raise AssertionError(f"tamp up did not finish within {timeout_s:.0f} s:\n"
                                 + "".join(self.lines[-40:])) from None
        self._reader.join(10)
        self.close()
        return read_episode(self.proc.returncode, "".join(self.lines), self.log)

    def close(self) -> None:
        """Stop the launcher if it still runs (SIGINT: it stops its services) and drop the probe (idempotent)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._probe is not None:
            self._probe.close()
            self._probe = None

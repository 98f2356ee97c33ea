"""Soak and reaction: 30 bodies at 240 Hz into the recorder, and how fast the planner reacts to a change.

Two measurements on `scenes/clutter30.json` (demo 1 plus 22 boxes: 29 objects and the robot, so
30 rigid bodies in every mocap frame), both with the real processes over Zenoh:

- **Soak.** A router, `tamp record`, `tamp mocap` and `tamp bridge --speed 4` (an idle robot, so
  simulated time runs 4x real time) until the mocap frames cover 60 s of simulated time (240 Hz:
  14,400 frames of 30 bodies). A probe in this process counts the frames mocap published from
  their header sequence numbers (it reads only the attachment, not the JSON). Figures: frames
  kept by the recorder / frames mocap published; messages recorded per wall second, against the
  recorder's 20,000 msg/s zero-loss target; and mocap's capacity, frames per CPU second of the
  mocap process (from /proc), against the 240 Hz it must sustain: the ratio is the speed factor
  mocap could keep up with on its own.
- **Reaction.** `tamp up scenes/clutter30.json --speed 1` with `--event T:move:ladle:...` timed
  to land while the robot drives to the ladle; the executive must stop the robot and replan. The
  latency is from the recorder's receive time (MCAP log_time) of the first `tamp/mocap/frame` in
  which the ladle is displaced, to the log_time of the first `tamp/robot/command` "stop" after it
  (and to the first `tamp/episode/status` "planning" with a "world changed" reason). Both times
  come from the one recorder clock, so the difference is the end-to-end reaction: mocap, world
  state, executive, command. From the first displaced frame (the simulated mocap shows a teleport
  whole from the next 240 Hz frame, see JUMP_SPEED_M_S in services/mocap/sim_source.py; counting
  from the first visible change would never flatter a partial one). Target
  100 ms (ratio < 1 meets it). Baseline from the same log: the mocap stage alone, frame to the
  "moved ladle" world event, so the ratio says how much the executive adds on a noisy machine.
  Each episode is cut off by `--timeout` once its changes are over (exit 1 is expected).

Without --quick: 60 s of soak and 3 episodes of 3 changes each; with --quick: 20 s of soak and one
episode of 2 changes.

    python benchmarks/bench_soak.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.reader import make_reader

from services.bench import free_port, report, standalone_arguments
from services.bus.config import BusOptions, build_config
from services.bus.session import Bus, parse_attachment
from services.kernel import messages as m
from services.recorder.logfile import LogReader

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "clutter30.json"
BODIES = 30
FRAME_RATE_HZ = 240
SOAK_SPEED = 4.0
TARGET_MS = 100.0
RECORDER_TARGET_MSG_S = 20_000.0
"""bench_recorder's zero-loss target: the soak's share of what the recorder is meant to take."""
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 15.0
QUIET_S = 1.0
"""After the bridge stops, mocap has published everything once no frame came for this long."""
TOOL = "ladle"
MOVE_M = 1e-3
"""A frame-to-frame move of the ladle above this (before it is gripped) is an injected change."""
EPISODES = (
    # (events, --timeout s): moves of the ladle along its table while the robot drives to it
    (("6:move:ladle:1.25,3.1,0.6", "11:move:ladle:1.05,3.1,0.6", "16:move:ladle:1.3,3.1,0.6"), 21.0),
    (("7:move:ladle:1.2,3.1,0.6", "12:move:ladle:0.85,3.1,0.6", "17:move:ladle:1.15,3.1,0.6"), 22.0),
    (("6.5:move:ladle:0.8,3.1,0.6", "11.5:move:ladle:1.2,3.1,0.6", "16.5:move:ladle:0.9,3.1,0.6"), 21.5),
)
QUICK_EPISODE = (("7:move:ladle:1.2,3.1,0.6", "12:move:ladle:0.85,3.1,0.6"), 17.0)


def _tamp(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


# --- processes --------------------------------------------------------------


@dataclass
class Services:
    """The processes of one run, each writing its output to DIR/<name>.log; stopped in reverse order."""

    log_dir: Path
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    _outs: list[IO[bytes]] = field(default_factory=list)

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        out = (self.log_dir / f"{name}.log").open("wb")
        self._outs.append(out)
        proc = subprocess.Popen(argv, cwd=REPO, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)
        self.procs[name] = proc
        return proc

    def tail(self, name: str, lines: int = 15) -> str:
        path = self.log_dir / f"{name}.log"
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:]) if path.exists() else ""

    def stop(self, name: str) -> int | None:
        """SIGINT (the services' clean stop), SIGKILL if it does not end in time; the exit code."""
        proc = self.procs.get(name)
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def stop_all(self) -> None:
        for name in reversed(list(self.procs)):
            self.stop(name)
        for out in self._outs:
            out.close()


def _wait_listening(port: int, services: Services) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            if services.procs["router"].poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the router did not listen on {port}:\n{services.tail('router')}") from None
            time.sleep(0.05)


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process so far (Linux /proc), None elsewhere."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# --- soak -------------------------------------------------------------------


class FrameProbe:
    """Counts tamp/mocap/frame samples from their attachments (sender, seq, stamp), never the JSON."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.count = 0
        self.first_seq: int | None = None
        self.last_seq: int | None = None
        self.first_stamp_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.first_wall_s: float | None = None
        self.last_wall_s = 0.0
        self.out_of_order = 0

    def on_sample(self, sample: Any) -> None:
        raw = sample.attachment.to_bytes() if sample.attachment is not None else None
        parsed = parse_attachment(raw)
        if parsed is None:
            return
        _, seq, stamp_ns = parsed
        with self._lock:
            if self.first_seq is None:
                self.first_seq, self.first_stamp_ns, self.first_wall_s = seq, stamp_ns, time.monotonic()
            elif seq != (self.last_seq or 0) + 1:
                self.out_of_order += 1
            self.count += 1
            self.last_seq, self.last_stamp_ns, self.last_wall_s = seq, stamp_ns, time.monotonic()

    def span_ns(self) -> int:
        with self._lock:
            if self.first_stamp_ns is None or self.last_stamp_ns is None:
                return 0
            return self.last_stamp_ns - self.first_stamp_ns


@dataclass
class SoakResult:
    """What mocap published (seen by the probe) and what the recorder's file holds."""

    sim_s: float
    speed: float
    published: int
    """Frames mocap published: its last header sequence number + 1 (it numbers from 0)."""
    probe_count: int
    probe_first_seq: int | None
    logged: int
    logged_seqs_contiguous: bool
    logged_first_seq: int | None
    logged_last_seq: int | None
    bodies_per_frame: dict[int, int]
    body_names: list[str]
    frame_numbers_contiguous: bool
    span_s: float
    """Simulated time from the first to the last recorded frame."""
    soak_wall_s: float
    """Wall time from the first frame until the frames covered sim_s."""
    mocap_cpu_s: float | None
    frames_in_soak: int
    messages_logged: int
    """Every message of the file, all topics."""
    window_messages: int
    window_wall_s: float
    """Messages the recorder received from the first to the last frame, and that wall time (its clock)."""
    metadata: dict[str, str]
    exit_codes: dict[str, int | None]

    @property
    def frames_per_cpu_s(self) -> float | None:
        """mocap's capacity: frames it processes per CPU second (all of its work, not just frames)."""
        if not self.mocap_cpu_s:
            return None
        return self.frames_in_soak / self.mocap_cpu_s


def run_soak(log: Path, sim_s: float = 60.0, speed: float = SOAK_SPEED, port: int | None = None) -> SoakResult:
    """Router, recorder, mocap and an idle bridge at ``speed`` until the frames cover ``sim_s``; then read LOG.

    The order matters: the recorder and the probe listen before mocap starts, so frame 0 is
    heard; at the end the bridge stops first, mocap once its last frame is out, the recorder last.
    """
    port = port or free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    log_dir = log.parent / f"{log.stem}.services"
    log_dir.mkdir(parents=True, exist_ok=True)
    services = Services(log_dir)
    probe = FrameProbe()
    bus: Bus | None = None
    scene = str(SCENE)
    exit_codes: dict[str, int | None] = {}
    try:
        services.start("router", _tamp("router", "--listen", endpoint))
        _wait_listening(port, services)
        bus = Bus("soak-probe", build_config(BusOptions(connect=[endpoint])))
        bus.subscribe_raw(m.MOCAP_FRAME.key, probe.on_sample)
        for name, argv in (
            ("recorder", _tamp("record", "-o", str(log), "--scene-name", "clutter30", "--connect", endpoint)),
            ("mocap", _tamp("mocap", "--source", "sim", "--scene", scene, "--connect", endpoint)),
            ("bridge", _tamp("bridge", "--backend", "sim", "--scene", scene, "--speed", str(speed),
                             "--connect", endpoint)),
        ):
            proc = services.start(name, argv)
            if bus.wait_for_services({name}, START_TIMEOUT_S):
                raise RuntimeError(f"{name} did not come up (exit {proc.poll()}):\n{services.tail(name)}")
        mocap_pid = services.procs["mocap"].pid
        cpu_start = _cpu_s(mocap_pid)
        count_start = probe.count
        wall_limit = time.monotonic() + START_TIMEOUT_S + 10 * sim_s / speed
        while probe.span_ns() < sim_s * 1e9:
            for name in ("recorder", "mocap", "bridge"):
                if services.procs[name].poll() is not None:
                    raise RuntimeError(f"{name} died during the soak:\n{services.tail(name)}")
            if time.monotonic() > wall_limit:
                raise RuntimeError(f"the frames covered only {probe.span_ns() / 1e9:.1f} s of {sim_s:.0f} s "
                                   f"in {10 * sim_s / speed + START_TIMEOUT_S:.0f} s")
            time.sleep(0.05)
        cpu_end = _cpu_s(mocap_pid)
        frames_in_soak = probe.count - count_start
        soak_wall_s = probe.last_wall_s - (probe.first_wall_s or probe.last_wall_s)
        exit_codes["bridge"] = services.stop("bridge")
        quiet_limit = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() - probe.last_wall_s < QUIET_S and time.monotonic() < quiet_limit:
            time.sleep(0.05)
        exit_codes["mocap"] = services.stop("mocap")
        exit_codes["recorder"] = services.stop("recorder")
    finally:
        if bus is not None:
            bus.close()
        services.stop_all()
    mocap_cpu = None if cpu_start is None or cpu_end is None else cpu_end - cpu_start
    return _read_soak(log, sim_s, speed, probe, soak_wall_s, mocap_cpu, frames_in_soak, exit_codes)


def _read_soak(log: Path, sim_s: float, speed: float, probe: FrameProbe, soak_wall_s: float,
               mocap_cpu_s: float | None, frames_in_soak: int, exit_codes: dict[str, int | None]) -> SoakResult:
    seqs: list[int] = []
    numbers: list[int] = []
    stamps: list[int] = []
    bodies: dict[int, int] = {}
    names: list[str] = []
    log_times: list[int] = []
    frame_log_times: list[int] = []
    for msg in LogReader(log, tolerant=False).messages():
        log_times.append(msg.log_time_ns)
        if msg.topic != m.MOCAP_FRAME.key:
            continue
        frame_log_times.append(msg.log_time_ns)
        frame = m.decode(msg.data, m.MocapFrame)
        seqs.append(msg.seq)
        numbers.append(frame.frame)
        stamps.append(msg.publish_time_ns)
        bodies[len(frame.bodies)] = bodies.get(len(frame.bodies), 0) + 1
        if not names:
            names = sorted(b.name for b in frame.bodies)
    with open(log, "rb") as f:
        metadata = {rec.name: dict(rec.metadata) for rec in make_reader(f).iter_metadata()}
    ordered = sorted(seqs)
    start_ns, end_ns = (min(frame_log_times), max(frame_log_times)) if frame_log_times else (0, 0)
    published = probe.last_seq + 1 if probe.last_seq is not None else 0
    return SoakResult(
        sim_s=sim_s, speed=speed, published=published, probe_count=probe.count, probe_first_seq=probe.first_seq,
        logged=len(seqs), logged_seqs_contiguous=ordered == list(range(ordered[0], ordered[-1] + 1)) if seqs else False,
        logged_first_seq=ordered[0] if seqs else None, logged_last_seq=ordered[-1] if seqs else None,
        bodies_per_frame=bodies, body_names=names,
        frame_numbers_contiguous=sorted(numbers) == list(range(min(numbers), max(numbers) + 1)) if numbers else False,
        span_s=(max(stamps) - min(stamps)) / 1e9 if stamps else 0.0, soak_wall_s=soak_wall_s,
        mocap_cpu_s=mocap_cpu_s, frames_in_soak=frames_in_soak, messages_logged=len(log_times),
        window_messages=sum(1 for t in log_times if start_ns <= t <= end_ns), window_wall_s=(end_ns - start_ns) / 1e9,
        metadata=metadata.get("tamp.recorder", {}),
        exit_codes=exit_codes)


# --- reaction ---------------------------------------------------------------


@dataclass
class Reaction:
    """One injected change and how long each stage took to react to it (ms of the recorder's clock)."""

    sim_s: float
    """Simulated time of the first frame that shows the change."""
    during: str
    """The step the episode was executing when the change showed ("" if it was not executing)."""
    mocap_ms: float | None
    """Frame to the "moved ladle" world event: mocap's own stage."""
    state_ms: float | None
    """Frame to the first world state with the ladle moved beyond 5 cm (the executive re-checks both)."""
    stop_ms: float | None
    planning_ms: float | None
    replans: int
    """"planning" statuses with a "world changed" reason until the next change (or the end)."""


def run_reaction_episode(log: Path, events: tuple[str, ...], timeout_s: float, speed: float = 1.0,
                         port: int | None = None) -> tuple[int, str]:
    """`tamp up scenes/clutter30.json --speed S --event ... --timeout T`: (exit code, output)."""
    argv = ["up", str(SCENE), "--speed", str(speed), "--log", str(log),
            "--listen", f"tcp/127.0.0.1:{port or free_port()}", "--timeout", str(timeout_s)]
    for event in events:
        argv += ["--event", event]
    done = subprocess.run(_tamp(*argv), cwd=REPO, capture_output=True, text=True, timeout=timeout_s + 240)
    return done.returncode, done.stdout + done.stderr


def reactions(log: Path, tool: str = TOOL) -> list[Reaction]:
    """Every injected move of ``tool`` before it is first gripped, with its reaction times, from LOG."""
    frames: list[tuple[int, int, int, tuple[float, float, float]]] = []  # seq, log_time, stamp, position
    stops: list[int] = []
    grips: list[int] = []
    planning: list[int] = []
    moved: list[int] = []
    states: list[tuple[int, tuple[float, float, float]]] = []
    statuses: list[tuple[int, m.EpisodeStatus]] = []
    for msg in LogReader(log).messages():
        if msg.topic == m.MOCAP_FRAME.key:
            frame = m.decode(msg.data, m.MocapFrame)
            pos = next((b.pose.position for b in frame.bodies if b.name == tool), None)
            if pos is not None:
                frames.append((msg.seq, msg.log_time_ns, msg.publish_time_ns, pos))
        elif msg.topic == m.ROBOT_COMMAND.key:
            command = m.decode(msg.data, m.RobotCommand)
            if command.kind == "stop":
                stops.append(msg.log_time_ns)
            elif command.kind == "grip" and command.object in ("", tool):
                grips.append(msg.log_time_ns)
        elif msg.topic == m.EPISODE_STATUS.key:
            status = m.decode(msg.data, m.EpisodeStatus)
            statuses.append((msg.log_time_ns, status))
            if status.state == "planning" and "world changed" in status.reason:
                planning.append(msg.log_time_ns)
        elif msg.topic == m.WORLD_EVENT.key:
            event = m.decode(msg.data, m.WorldEvent)
            if event.kind == "moved" and event.object == tool:
                moved.append(msg.log_time_ns)
        elif msg.topic == m.WORLD_STATE.key:
            state = m.decode(msg.data, m.WorldState)
            pos = next((o.pose.position for o in state.objects if o.name == tool), None)
            if pos is not None:
                states.append((msg.log_time_ns, pos))
    frames.sort()
    cutoff = min(grips) if grips else math.inf  # once gripped, the tool moves with the robot
    onsets: list[tuple[int, int, tuple[float, float, float]]] = []  # log_time, stamp, position before
    previous: tuple[int, int, int, tuple[float, float, float]] | None = None
    last_change_ns = -(10**18)
    for frame in frames:
        if frame[1] >= cutoff:
            break
        if previous is not None and math.dist(previous[3], frame[3]) > MOVE_M:
            if frame[2] - last_change_ns > 200_000_000:  # the frames of one teleport belong together
                onsets.append((frame[1], frame[2], previous[3]))
            last_change_ns = frame[2]
        previous = frame
    out = []
    for k, (t0, stamp, before) in enumerate(onsets):
        t1 = onsets[k + 1][0] if k + 1 < len(onsets) else math.inf

        def first(times: list[int], start: int = t0, end: float = t1) -> float | None:
            later = [t for t in times if start <= t < end]
            return (min(later) - start) / 1e6 if later else None

        shown = [t for t, pos in states if math.dist(pos, before) > 0.05]
        current = [s for t, s in statuses if t <= t0]
        during = current[-1].step if current and current[-1].state == "executing" else ""
        out.append(Reaction(sim_s=stamp / 1e9, during=during, mocap_ms=first(moved), state_ms=first(shown),
                            stop_ms=first(stops), planning_ms=first(planning),
                            replans=len([t for t in planning if t0 <= t < t1])))
    return out


# --- the benchmark ----------------------------------------------------------


def _p50(values: list[float]) -> float:
    return statistics.median(values) if values else math.nan


def _max(values: list[float]) -> float:
    return max(values) if values else math.nan


def soak_rows(result: SoakResult) -> list[dict[str, Any]]:
    kept = result.logged / result.published if result.published else math.nan
    rate = result.window_messages / result.window_wall_s if result.window_wall_s > 0 else math.nan
    capacity = result.frames_per_cpu_s
    common = {"frames": result.logged, "published": result.published, "sim_s": round(result.span_s, 3),
              "speed": result.speed}
    return [
        {"name": f"soak frames kept ({BODIES} bodies, {result.sim_s:.0f} s sim)", "value": kept, "unit": "",
         "baseline": 1.0, "baseline_name": "every frame mocap published", "ratio": kept, **common},
        {"name": "soak messages recorded per second", "value": rate, "unit": "msg/s",
         "baseline": RECORDER_TARGET_MSG_S, "baseline_name": "recorder zero-loss target",
         "ratio": rate / RECORDER_TARGET_MSG_S, "messages": result.messages_logged},
        {"name": f"mocap capacity ({BODIES} bodies)", "value": math.nan if capacity is None else capacity,
         "unit": "frames/cpu-s", "baseline": float(FRAME_RATE_HZ), "baseline_name": "240 Hz needed",
         "ratio": math.nan if capacity is None else capacity / FRAME_RATE_HZ,
         "wall_frames_s": result.frames_in_soak / result.soak_wall_s if result.soak_wall_s > 0 else math.nan},
    ]


def reaction_rows(samples: list[Reaction], missed: int, ends: list[str]) -> list[dict[str, Any]]:
    stops = [s.stop_ms for s in samples if s.stop_ms is not None]
    plans = [s.planning_ms for s in samples if s.planning_ms is not None]
    mocap = [s.mocap_ms for s in samples if s.mocap_ms is not None]
    extra = {"samples": len(stops), "missed": missed, "episode_ends": ends,
             "replans_per_change": [s.replans for s in samples]}
    stop_p50, mocap_p50 = _p50(stops), _p50(mocap)
    return [
        {"name": "reaction frame -> stop, p50", "value": stop_p50, "unit": "ms", "baseline": mocap_p50,
         "baseline_name": "frame -> world event (mocap alone)", "ratio": stop_p50 / mocap_p50, **extra},
        {"name": "reaction frame -> stop, p50 vs target", "value": stop_p50, "unit": "ms", "baseline": TARGET_MS,
         "baseline_name": "100 ms target", "ratio": stop_p50 / TARGET_MS, "target": "ratio < 1"},
        {"name": "reaction frame -> stop, max vs target", "value": _max(stops), "unit": "ms",
         "baseline": TARGET_MS, "baseline_name": "100 ms target", "ratio": _max(stops) / TARGET_MS,
         "target": "ratio < 1"},
        {"name": "reaction frame -> replanning, p50", "value": _p50(plans), "unit": "ms", "baseline": TARGET_MS,
         "baseline_name": "100 ms target", "ratio": _p50(plans) / TARGET_MS, "target": "ratio < 1"},
        {"name": "reaction frame -> replanning, max", "value": _max(plans), "unit": "ms", "baseline": TARGET_MS,
         "baseline_name": "100 ms target", "ratio": _max(plans) / TARGET_MS, "target": "ratio < 1"},
    ]


def measure_reactions(directory: Path, quick: bool) -> tuple[list[Reaction], int, list[str]]:
    """Run the reaction episodes; (reactions while a step ran, changes that came between steps, ends)."""
    samples: list[Reaction] = []
    missed = 0
    ends: list[str] = []
    for k, (events, timeout_s) in enumerate([QUICK_EPISODE] if quick else list(EPISODES)):
        log = directory / f"reaction{k}.mcap"
        code, out = run_reaction_episode(log, events, timeout_s)
        lines = [line for line in out.splitlines() if line.startswith("tamp up:")]
        ends.append(lines[-1].split("; log ")[0] if lines else f"exit {code}")
        if code not in (0, 1) or not log.exists():
            raise RuntimeError(f"tamp up exited {code}: {out[-1500:]}")
        for reaction in reactions(log):
            if reaction.during and TOOL in reaction.during:
                samples.append(reaction)
            else:
                missed += 1
    if not samples:
        raise RuntimeError(f"no change landed while the robot drove to the {TOOL}: {ends}")
    return samples, missed, ends


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Rows {name, value, unit, baseline, ratio} for `tamp bench`: the soak, then the reaction latencies."""
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        soak = run_soak(directory / "soak.mcap", sim_s=20.0 if quick else 60.0)
        samples, missed, ends = measure_reactions(directory, quick)
    return soak_rows(soak) + reaction_rows(samples, missed, ends)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    standalone_arguments(parser, "20 s of soak and one episode of 2 changes")
    args = parser.parse_args()
    report("soak", run(quick=args.quick), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The bridge service: commands in, safety check, backend; a loop ticks the robot and publishes its state.

A thin shell: every decision is made by safety.check_command or the backend. The
loop owns simulated time (a ManualClock the Bus stamps every message with) and
publishes tamp/sim/clock, tamp/robot/state and tamp/sim/truth every tick; feedback goes
to tamp/robot/feedback as commands are accepted, refused and end. A watchdog stops the
robot when the service that sent the running command loses its liveliness token.
At --speed 0 the simulator ticks in lockstep with its followers (services.bus.follow):
no more than a second of sim time past what mocap, and the executive of a running step, have followed.
With ``--state FILE`` the simulated world is checkpointed to FILE (see checkpoint.py)
and a bridge started again on the same file continues that world.

On the real robot there is no simulated time: the bridge publishes the host clock on
tamp/sim/clock (speed 1), so the services that follow that clock share one time base
with it and the stale-command check compares like with like.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from services.bus.clock import ManualClock, WallClock
from services.bus.follow import Followers
from services.bus.service import run_service
from services.kernel import messages as m
from services.kernel.errors import InputError, SceneError
from services.kernel.ids import step_index_of
from services.kernel.scene import Scene, SimFaults
from services.kernel.scene_loader import check_faults, checked_scene, load_scene
from services.robot_bridge import (
    checkpoint,
    stretch_backend,  # noqa: F401 - registers --backend stretch
)
from services.robot_bridge.backend import BACKENDS, BackendOptions, BackendUnavailable, RobotBackend
from services.robot_bridge.events import ScheduledEvent, arm, check_event_objects, due, parse_event
from services.robot_bridge.pacing import Pacer
from services.robot_bridge.safety import check_command
from services.robot_bridge.sim_backend import SimStretch  # registers --backend sim

SERVICE = "bridge"
SHUTDOWN_LINGER_S = 0.3
"""How long the bus stays open after a stop so the last feedback ("stopped") goes out."""
CHECKPOINT_PERIOD_S = 0.05
"""Wall time between checkpoints while the world moves; discrete changes (a grip, an effect,
an event, a command's start or end) are saved at once."""


class BridgeService:
    """The bridge's logic between the bus and a backend (driven by a Bus or a FakeBus)."""

    def __init__(self, bus: Any, backend: RobotBackend, *, clock: ManualClock | None,
                 events: list[ScheduledEvent] | None = None, speed: float = 1.0,
                 faults: SimFaults | None = None, checkpoint_path: Path | None = None) -> None:
        self.bus = bus
        self.backend = backend
        self.clock = clock
        self.events = sorted(events or [], key=lambda e: e.at_ns)
        self.speed = speed if backend.simulated else 1.0
        self.faults = faults
        self._lock = threading.RLock()
        self._senders: dict[str, str] = {}
        self.checkpoint_path = checkpoint_path
        self._saved_at = float("-inf")
        self._changed = True
        self._readiness: list[str] = []
        """The not-ready reasons last logged (a ready robot needs no announcement)."""
        self.followers = Followers()
        """Who the simulator at --speed 0 must not outrun (services.bus.follow)."""
        self.lockstep = backend.simulated and self.speed == 0.0 and clock is not None

    def now_ns(self) -> int:
        return self.clock.now_ns() if self.clock is not None else self.bus.clock.now_ns()

    # -- inputs ---------------------------------------------------------------

    def on_command(self, cmd: m.RobotCommand) -> None:
        """Check a command; refuse it with the reason, or accept and start it.

        A backend that is not ready (the real robot unhomed, runstopped...) refuses everything
        but a stop with its reasons; one that knows its own limits (stretch_body's soft limits)
        refuses a target outside them before anything moves.
        """
        with self._lock:
            not_ready = self.backend.not_ready
            reason = "robot not ready: " + "; ".join(not_ready) if not_ready and cmd.kind != "stop" else None
            reason = reason or check_command(cmd, self.backend.context(self.now_ns())) or self.backend.refusal(cmd)
            if reason:
                self._feedback(cmd.command_id, "refused", reason)
                self.bus.log("warning", f"refused {cmd.kind} {cmd.command_id}: {reason}")
                return
            self._feedback(cmd.command_id, "accepted")
            index = step_index_of(cmd.command_id)
            if index is not None:  # events given as stepK+S start counting when step K begins
                self.events = sorted(arm(self.events, index, self.now_ns()), key=lambda e: e.at_ns)
            self._senders[cmd.command_id] = cmd.header.sender
            self.backend.execute(cmd)
            self._changed = True
            self._publish_outcomes()
            self._checkpoint()

    def on_liveliness(self, service: str, alive: bool) -> None:
        """A health token came or went: the watchdog first (a lost follower must not let a tick pass before
        the robot it commanded is stopped), then the followers."""
        if not alive:
            self.on_service_lost(service)
        self.followers.on_liveliness(service, alive)

    def on_service_lost(self, service: str) -> None:
        """Watchdog: the commander of the running command died, so stop the robot now."""
        with self._lock:
            running = self.backend.command_id
            if running is None or self._senders.get(running) != service:
                return
            reason = (f"watchdog: {service} (sender of {running}) lost its liveliness token "
                      f"{m.health_key(service)}")
            self.backend.stop(reason)
            self.bus.log("warning", reason)
            self._publish_outcomes()

    def on_scene(self, msg: m.SceneMsg) -> None:
        """Without --scene the simulator takes the scene the episode publishes (while idle)."""
        with self._lock:
            sim = self.backend.simulation()
            current = sim.scene if sim is not None else None
            if self.backend.busy or (current is not None and current.name == msg.scene.name):
                return
            try:
                scene = checked_scene(msg.scene, source=f"{m.SCENE.key} ({msg.episode_id})")
            except SceneError as exc:
                self.bus.log("error", f"ignored scene: {exc}")
                return
            self.backend = SimStretch(scene, self.faults if self.faults is not None else scene.sim)
            self.bus.log("info", f"simulating scene {scene.name} from {m.SCENE.key}")

    # -- the loop ---------------------------------------------------------------

    def tick(self, dt_s: float) -> None:
        """Advance time and the robot by one tick and publish what changed."""
        with self._lock:
            if self.clock is not None:
                self.clock.ns += round(dt_s * 1e9)
            now_ns = self.now_ns()
            sim = self.backend.simulation()
            for event in due(self.events, now_ns):
                if sim is not None:
                    self.bus.log("info", sim.apply_event(event))
                    self._changed = True
            self.backend.step(dt_s)
            with self.bus.batch():  # one burst per tick, sent under the lock: see Bus.batch
                self._log_readiness()
                self._publish_collisions()
                self.bus.publish(m.SIM_CLOCK, m.SimClock(sim_time_ns=now_ns, speed=self.speed))
                status = self.backend.state()
                self.bus.publish(m.ROBOT_STATE, m.RobotState(
                    base=status.base, arm=status.arm, held=status.held, held_loc=status.held_loc,
                    moving=status.moving, command_id=status.command_id,
                    last_feedback=getattr(self, "_last_feedback", None)))
                if sim is not None:
                    robot, bodies = sim.truth()
                    self.bus.publish(m.SIM_TRUTH, m.SimTruth(robot=robot, bodies=bodies))
                self._publish_outcomes()
            self._checkpoint()

    # -- surviving a restart ----------------------------------------------------------

    def resume(self, saved: checkpoint.SimCheckpoint) -> None:
        """Continue a checkpointed world (a SimCheckpoint) in a new process: robot at rest.

        Time goes on from the checkpoint by the wall time the bridge was away (at real
        time for --speed 0, whose idle robot runs at real time), so the time base never
        goes backwards for the services following it. Events up to the checkpoint have
        happened already; the command that was running is reported stopped, since nothing
        executes it any more.
        """
        with self._lock:
            checkpoint.restore(self.backend, saved)
            away_s = max(0.0, (time.time_ns() - saved.wall_time_ns) / 1e9)
            if self.clock is not None:
                self.clock.ns = saved.sim_time_ns + round(away_s * (self.speed or 1.0) * 1e9)
            self.events = [e for e in self.events if e.after_step is not None or e.at_ns > saved.sim_time_ns]
            self.bus.log("warning", f"resumed the simulated world of {saved.scene_name} from "
                         f"{self.checkpoint_path} at {saved.sim_time_ns / 1e9:.2f} s (away {away_s:.1f} s)")
            if saved.running_command_id:
                self._feedback(saved.running_command_id, "stopped",
                               "bridge restarted: the command was interrupted and the robot stopped")
            self._changed = True
            self._checkpoint()

    def _checkpoint(self) -> None:
        """Save the world if it changed discretely, or if it moves and the period has passed."""
        if self.checkpoint_path is None:
            return
        now = time.monotonic()
        if not self._changed and not (self.backend.busy and now - self._saved_at >= CHECKPOINT_PERIOD_S):
            return
        try:
            checkpoint.save(self.checkpoint_path, checkpoint.capture(self.backend, self.now_ns(), time.time_ns()))
        except OSError as exc:
            self.bus.log("error", f"cannot write the checkpoint {self.checkpoint_path}: {exc.strerror or exc}")
            self.checkpoint_path = None  # one error, not one per tick; the world goes on unsaved
            return
        self._saved_at = now
        self._changed = False

    def run(self, stop: threading.Event, rate_hz: float) -> None:
        """Tick at rate_hz of the time base until stopped, paced against the wall clock."""
        dt_s = 1.0 / rate_hz
        dt_ns = round(dt_s * 1e9)
        pacer = Pacer(self.speed if self.backend.simulated else 1.0, time.monotonic())
        since_ns = self.now_ns()
        while not stop.is_set():
            if self.lockstep:
                assert self.clock is not None
                self.followers.wait(self.clock.ns + dt_ns, since_ns, stop,
                                    lambda line: self.bus.log("warning", line))
                if stop.is_set():
                    break
            try:
                self.tick(dt_s)
            except zenoh.ZError:
                return  # the session closed under us: we are shutting down
            wait = pacer.wait_s(dt_s, self.backend.busy, time.monotonic())
            if wait > 0.0:
                stop.wait(wait)
        self.shutdown()

    def shutdown(self) -> None:
        """Stop the robot and tell whoever commanded it (the bus lingers a moment for this)."""
        with self._lock:
            if self.backend.busy:
                self.backend.stop("bridge shutting down")
            try:
                self._publish_outcomes()
            except zenoh.ZError:
                pass

    # -- helpers ------------------------------------------------------------------

    def _log_readiness(self) -> None:
        """Log on tamp/log/bridge when the robot becomes ready or not (the backend re-checks while idle)."""
        reasons = self.backend.not_ready
        if reasons == self._readiness:
            return
        if reasons:
            self.bus.log("warning", "robot not ready, refusing commands: " + "; ".join(reasons))
        else:
            self.bus.log("info", "robot ready, accepting commands")
        self._readiness = list(reasons)

    def _feedback(self, command_id: str, status: str, reason: str = "") -> None:
        self._last_feedback = self.bus.publish(
            m.ROBOT_FEEDBACK, m.RobotFeedback(command_id=command_id, status=status, reason=reason))

    def _publish_collisions(self) -> None:
        """The simulator's collisions go out before the feedback of the command they failed."""
        sim = self.backend.simulation()
        for collision in sim.collisions() if sim is not None else []:
            self._changed = True
            self.bus.publish(m.SIM_COLLISION, collision)
            self.bus.log("warning", f"collision: {collision.link}{' (held)' if collision.held else ''} with "
                         f"{collision.object}, depth {collision.depth_m * 1000:.1f} mm at "
                         "({:.3f}, {:.3f}, {:.3f})".format(*collision.position))

    def _publish_outcomes(self) -> None:
        for outcome in self.backend.outcomes():
            self._changed = True
            self._senders.pop(outcome.command_id, None)
            self._feedback(outcome.command_id, outcome.status, outcome.reason)
            level = "info" if outcome.status == "succeeded" else "warning"
            self.bus.log(level, f"command {outcome.command_id} {outcome.status}"
                         + (f": {outcome.reason}" if outcome.reason else ""))


# -- the process ------------------------------------------------------------------


class BridgeSetupError(InputError):
    """A flag or file the bridge was started with is wrong (one line for the user)."""


def load_faults(path: str) -> SimFaults:
    """A SimFaults JSON file (the same fields as a scene's ``sim`` section)."""
    try:
        faults = msgspec.json.decode(Path(path).read_bytes(), type=SimFaults)
        check_faults(faults, f"--faults {path}", "$")
        return faults
    except SceneError as exc:
        raise BridgeSetupError(str(exc)) from None
    except OSError as exc:
        raise BridgeSetupError(f"--faults {path}: cannot read file: {exc.strerror or exc}") from None
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise BridgeSetupError(f"--faults {path}: {exc}") from None


def prepare(args: argparse.Namespace) -> tuple[Scene | None, SimFaults | None, list[ScheduledEvent]]:
    """Scene, faults and events from the flags, or an InputError naming the bad one."""
    if args.rate <= 0.0:
        raise BridgeSetupError(f"--rate {args.rate}: must be > 0 Hz")
    if args.speed < 0.0:
        raise BridgeSetupError(f"--speed {args.speed}: must be >= 0 (0: as fast as possible)")
    events = [parse_event(text) for text in args.event]
    if events and args.backend != "sim":
        raise BridgeSetupError("--event needs --backend sim (events change the simulated world)")
    scene = load_scene(args.scene) if args.scene else None
    if events:
        if scene is None:
            raise BridgeSetupError("--event needs --scene (events name the scene's objects)")
        check_event_objects(events, {o.name for o in scene.objects})
    if getattr(args, "check", False) and args.backend != "stretch":
        raise BridgeSetupError("--check needs --backend stretch (it checks the real robot through stretch_body)")
    faults = load_faults(args.faults) if args.faults else None
    if getattr(args, "state", None) and (args.backend != "sim" or scene is None):
        raise BridgeSetupError("--state needs --backend sim and --scene (it saves the simulated world of a scene)")
    return scene, faults, events


def load_checkpoint(args: argparse.Namespace, scene: Scene | None) -> checkpoint.SimCheckpoint | None:
    """The checkpoint to resume from (None: start the scene afresh), or CheckpointError."""
    if not getattr(args, "state", None) or scene is None:
        return None
    return checkpoint.load(Path(args.state), scene)


def report_preflight(backend: RobotBackend) -> int:
    """``--check``: print the started robot's report (the preflight), release it; 0 when ready, 1 when not.

    The robot is released before the report is printed: stretch_body's collision manager runs in a
    child process that, stopped while it is still loading its URDF, prints "Unable to load URDF ...".
    Released first (the child joined), whatever it printed comes before the report, whose last line
    stays the verdict a script reads.
    """
    try:
        report, code = backend.report(), 1 if backend.not_ready else 0
    finally:
        backend.close()
    print(report)
    return code


def run_bridge(args: argparse.Namespace) -> int:
    """`tamp bridge`: exit 2 on bad flags or files, 1 if the backend cannot start, else run until stopped."""
    scene, faults, events = prepare(args)
    saved = load_checkpoint(args, scene)
    opts = BackendOptions(scene=scene, faults=faults or (scene.sim if scene else SimFaults()))
    try:
        backend = BACKENDS[args.backend](opts)
        backend.start()
    except BackendUnavailable as exc:
        print(f"tamp bridge: {exc}", file=sys.stderr)
        return 1
    if getattr(args, "check", False):
        return report_preflight(backend)
    if not backend.simulated:
        print(backend.report(), file=sys.stderr)
    clock = ManualClock() if backend.simulated else None
    holder: dict[str, Any] = {}

    def setup(bus: Any, stop: threading.Event) -> None:
        service = BridgeService(bus, backend, clock=clock, events=events, speed=args.speed, faults=faults,
                                checkpoint_path=Path(args.state) if getattr(args, "state", None) else None)
        if saved is not None:
            service.resume(saved)
        bus.subscribe(m.ROBOT_COMMAND, service.on_command)
        if scene is None and backend.simulated:
            bus.subscribe(m.SCENE, service.on_scene)
        if not backend.simulated:  # a simulator is the truth mocap sees: nothing to learn from it
            bus.subscribe(m.WORLD_STATE, backend.observe)

        bus.subscribe(m.SIM_FOLLOW, service.followers.on_follow)
        bus.watch_health(service.on_liveliness, history=True)
        thread = threading.Thread(target=service.run, args=(stop, args.rate), name="bridge-loop", daemon=True)
        holder["thread"] = thread
        thread.start()

    try:
        return run_service(SERVICE, args, setup, clock=clock if clock is not None else WallClock(),
                           follow_sim_clock=False, linger_s=SHUTDOWN_LINGER_S)
    finally:
        thread = holder.get("thread")
        if thread is not None:
            thread.join(timeout=2.0)
        backend.close()

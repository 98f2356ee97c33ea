"""`tamp up`: run the whole system as separate OS processes.

`tamp up SCENE` starts a Zenoh router (zenoh-python in router mode), then the
recorder, mocap, motion, robot bridge and planner, each as its own process
connected to the router; it waits for the recorder's liveliness token before
starting the others (so the recorder hears everything), starts those together
and waits for all their tokens, follows the episode on
tamp/episode/status, and stops everything when the episode ends. With ``--view`` (or
``--view-save OUT.rrd``) it first starts `tamp view --live` on the same bus, so the Rerun
view shows the episode from its first message.

Exit codes: 0 the goal holds at the end, 1 infeasible or failed, or the robot collided
(tamp/sim/collision) even if a replan then reached the goal, 2 bad input.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from services.bus.config import (
    DEFAULT_ROUTER,
    BusOptions,
    build_config,
)
from services.bus.session import Bus
from services.kernel import messages as m
from services.kernel.errors import TampError
from services.kernel.scene_loader import load_scene
from services.planner.feasibility import DEFAULT_MODE, MODES
from services.robot_bridge.events import check_event_objects, parse_event

if TYPE_CHECKING:
    from services.bus.secure import SecureProfile

TERMINAL_STATES = ("succeeded", "failed", "infeasible")
_PRINT_LOCK = threading.Lock()
"""Status and collision lines come from different bus callback threads: one line at a time."""


def _say(line: str) -> None:
    with _PRINT_LOCK:
        print(f"tamp up: {line}", flush=True)
SERVICE_ORDER = ("recorder", "mocap", "motion", "bridge", "planner")
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 15.0


class LaunchError(TampError):
    """Something the launcher needed did not happen; the message says what."""


@dataclass
class Child:
    """A service process the launcher owns."""

    name: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    log_path: Path | None = None

    def start(self, log_dir: Path) -> None:
        self.log_path = log_dir / f"{self.name}.log"
        out = open(self.log_path, "ab")  # noqa: SIM115 - owned by the child (appended to on a restart)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(self.argv, stdout=out, stderr=subprocess.STDOUT, env=env,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def tail(self, lines: int = 8) -> str:
        if not self.log_path or not self.log_path.exists():
            return ""
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> int | None:
        """SIGINT, then SIGKILL if it does not finish in time; returns its exit code."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@dataclass
class EpisodeWatch:
    """The latest episode status heard on the bus."""

    status: m.EpisodeStatus | None = None
    done: threading.Event = field(default_factory=threading.Event)
    last_line: str = ""
    collisions: list[m.Collision] = field(default_factory=list)

    def on_status(self, msg: m.EpisodeStatus) -> None:
        self.status = msg
        if msg.state in TERMINAL_STATES:
            self.done.set()

    def on_collision(self, msg: m.Collision) -> None:
        self.collisions.append(msg)
        _say(describe_collision(msg))

    def collision_count(self) -> int:
        """What the simulator reported, as heard here or as the planner counted it (whichever heard more)."""
        return max(len(self.collisions), self.status.collisions if self.status is not None else 0)


def describe_collision(msg: m.Collision) -> str:
    """One line on a collision: when, which part, what, how deep, where, which command it stopped."""
    part = f"{msg.link} (held)" if msg.held else msg.link
    where = "({:.3f}, {:.3f}, {:.3f})".format(*msg.position)
    stopped = f" (stopped {msg.command_id})" if msg.command_id else ""
    return (f"collision at {msg.header.stamp_ns / 1e9:.2f} s: {part} with {msg.object}, depth "
            f"{msg.depth_m * 1000:.1f} mm at {where}{stopped}")


def verdict(watch: EpisodeWatch, log_path: Path) -> tuple[int, list[str]]:
    """The exit code of a finished episode and its last lines: a collision fails it even if the goal holds."""
    status = watch.status
    assert status is not None
    lines = []
    collided = watch.collision_count()
    if collided:
        first = f" (first: {describe_collision(watch.collisions[0])})" if watch.collisions else ""
        lines.append(f"the robot collided {collided} time{'s' if collided > 1 else ''}{first}")
    if status.state == "succeeded" and status.goal_holds:
        lines.append(f"goal holds{', but the episode had a collision' if collided else ''}; log {log_path}")
        return (1 if collided else 0), lines
    lines.append(f"episode {status.state}: {status.reason}; log {log_path}")
    return 1, lines


def _tamp(*args: str) -> list[str]:
    """argv that runs a `tamp` sub-command with this interpreter (works without the console script)."""
    return [sys.executable, "-m", "services.cli", *args]


def _endpoint_port(endpoint: str) -> tuple[str, int] | None:
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "tls") or ":" not in addr:
        return None
    host, _, port = addr.rpartition(":")
    return host.strip("[]"), int(port)


def _port_free(endpoint: str) -> bool:
    hp = _endpoint_port(endpoint)
    if hp is None:
        return True
    with socket.socket(socket.AF_INET6 if ":" in hp[0] else socket.AF_INET) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(hp)
        except OSError:
            return False
    return True


def _wait_port(endpoint: str, timeout_s: float, child: Child) -> None:
    hp = _endpoint_port(endpoint)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not child.alive():
            raise LaunchError(f"router exited at start:\n{child.tail()}")
        if hp is None:
            return
        try:
            with socket.create_connection(hp, timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise LaunchError(f"router did not listen on {endpoint} within {timeout_s:.0f} s")


def _default_log(scene_name: str) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path("logs") / f"{stamp}-{scene_name}.mcap"


def bridge_state_path(log_path: Path) -> Path:
    """Where the simulated bridge of an episode logged to ``log_path`` checkpoints its world."""
    return log_path.parent / f"{log_path.stem}.services" / "bridge.state.json"


def service_argvs(args: argparse.Namespace, scene_path: str, scene_name: str, log_path: Path,
                  endpoint: str) -> dict[str, list[str]]:
    """The command line of every service of an episode."""
    connect = ["--connect", endpoint]
    speed = ["--speed", str(args.speed)]
    # the simulated world survives a bridge restart (--restart) through this checkpoint
    state = ["--state", str(bridge_state_path(log_path))]
    events = [item for ev in args.event for item in ("--event", ev)]
    faults = ["--faults", args.faults] if getattr(args, "faults", None) else []
    return {
        "recorder": _tamp("record", "-o", str(log_path), "--scene-name", scene_name, *connect),
        "mocap": _tamp("mocap", "--source", "sim", "--scene", scene_path, *connect),
        "motion": _tamp("motion", *connect),
        "bridge": _tamp("bridge", "--backend", "sim", "--scene", scene_path, *speed, *events, *faults, *state,
                        *connect),
        "planner": _tamp("planner", "--scene", scene_path, "--feasibility", args.feasibility, "--seed", str(args.seed),
                         *connect),
    }


def view_argv(args: argparse.Namespace, endpoint: str, profile: SecureProfile | None) -> list[str] | None:
    """`tamp view --live` for `tamp up --view` / `--view-save OUT.rrd` (None: no view asked for)."""
    if not (args.view or args.view_save):
        return None
    output = ["--save", args.view_save] if args.view_save else []
    config = ["--config", str(profile.client_config("view"))] if profile else []
    return _tamp("view", "--live", "--connect", endpoint, *output, *config)


def _progress(watch: EpisodeWatch, msg: m.EpisodeStatus) -> None:
    """One line per change of what the episode does, and one per deadline met or missed."""
    before = {(d.literal, d.state) for d in watch.status.deadlines} if watch.status is not None else set()
    for d in msg.deadlines:
        if d.state != "pending" and (d.literal, d.state) not in before:
            at = f" at step {d.met_at_step}, {d.met_at_s:.1f} s of execution" if d.state == "met" else ""
            _say(f"deadline {d.literal} {d.state}{at}")
    if msg.state == "executing" and msg.step_index >= 0:
        line = f"[{msg.step_index + 1}/{len(msg.plan)}] {msg.step}"
    else:
        line = f"{msg.state}" + (f": {msg.reason}" if msg.reason else "")
    if line != watch.last_line:
        watch.last_line = line
        _say(line)


def run_episode(args: argparse.Namespace, profile: SecureProfile | None = None) -> int:
    """Start everything, follow the episode, stop everything; the exit code of `tamp up`."""
    if profile is None and (getattr(args, "secure", False) or getattr(args, "secure_dir", None)):
        # --secure: TLS, a user per service and deny-by-default ACL (services/bus/secure.py). Imported here,
        # as the bridge's faults below: with the simulator and the certificates' cryptography they were half
        # of every `tamp up`'s start
        from services.bus.secure import run_with_profile

        return run_with_profile(args.secure_dir, args.listen, lambda prof: run_episode(args, prof))
    scene = load_scene(args.scene)  # a bad scene or --event is an InputError: `tamp` prints it, exit 2
    check_event_objects([parse_event(text) for text in args.event], {o.name for o in scene.objects})
    if getattr(args, "faults", None):
        from services.robot_bridge.service import load_faults

        load_faults(args.faults)  # a bad file is an InputError, said before anything starts
    endpoint = profile.endpoint if profile else (args.listen or DEFAULT_ROUTER)
    if args.view and not args.view_save and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("tamp up: --view: no display to open the Rerun viewer on; use --view-save OUT.rrd", file=sys.stderr)
        return 2
    if not _port_free(endpoint):
        print(f"tamp up: --listen {endpoint}: the address is in use (another router running?)", file=sys.stderr)
        return 2
    log_path = Path(args.log) if args.log else _default_log(scene.name)
    proc_log_dir = _prepare_log_dir(log_path)
    router = Child("router", _tamp("router", "--listen", endpoint,
                                   *(["--config", str(profile.router_config)] if profile else [])))
    argvs = service_argvs(args, str(Path(args.scene).resolve()), scene.name, log_path, endpoint)
    if profile:
        argvs = {name: [*argv, "--config", str(profile.client_config(name))] for name, argv in argvs.items()}
    children = [Child(name, argvs[name]) for name in SERVICE_ORDER]
    viewer = view_argv(args, endpoint, profile)
    if viewer is not None:  # first, so it hears the whole episode (it could join later: it catches up)
        children.insert(0, Child("view", viewer))
    watch = EpisodeWatch()
    bus: Bus | None = None
    try:
        router.start(proc_log_dir)
        _wait_port(endpoint, START_TIMEOUT_S, router)
        print(f"tamp up: router up (pid {router.proc.pid}) on {endpoint}", flush=True)
        launcher_conf = str(profile.client_config("launcher")) if profile else None
        bus = Bus("launcher", build_config(BusOptions(connect=[endpoint], config_file=launcher_conf)))

        def on_status(msg: m.EpisodeStatus) -> None:
            _progress(watch, msg)
            watch.on_status(msg)

        bus.subscribe(m.EPISODE_STATUS, on_status)
        bus.subscribe(m.SIM_COLLISION, watch.on_collision)
        failed = _start_in_order(children, bus, proc_log_dir)
        if failed is None:
            failed = _supervise(router, children, watch, args, proc_log_dir)
        if failed is not None:
            return failed
        code, lines = verdict(watch, log_path)
        for line in lines:
            _say(line)
        return code
    except LaunchError as exc:
        print(f"tamp up: {exc}", file=sys.stderr)
        return 1
    finally:
        if bus is not None:
            bus.close()
        _stop_all(router, children)


def _prepare_log_dir(log_path: Path) -> Path:
    """The log's folder and LOG.services/ for each service's output; a new episode starts the scene afresh."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    proc_log_dir = log_path.parent / f"{log_path.stem}.services"
    proc_log_dir.mkdir(parents=True, exist_ok=True)
    bridge_state_path(log_path).unlink(missing_ok=True)
    return proc_log_dir


LISTENERS = ("view", "recorder")
"""Started first, one after the other: each is up before anything it must hear is started."""


def _start_in_order(children: list[Child], bus: Bus, proc_log_dir: Path) -> int | None:
    """Start the listeners one by one, then every other service at once; an exit code if one fails.

    A listener (the live view, the recorder) is waited for before the next process starts, so
    it hears everything. The producers do not need each other to start (the planner waits for
    the services it needs, the bridge and mocap for nobody): they start together, so their
    imports and set-up overlap instead of adding up.
    """
    listeners = [c for c in children if c.name in LISTENERS]
    producers = [c for c in children if c.name not in LISTENERS]
    for child in listeners:
        failed = _start_and_wait([child], bus, proc_log_dir)
        if failed is not None:
            return failed
    return _start_and_wait(producers, bus, proc_log_dir) if producers else None


def _start_and_wait(children: list[Child], bus: Bus, proc_log_dir: Path) -> int | None:
    """Start the children and wait until each one's liveliness token is there (in any order)."""
    for child in children:
        child.start(proc_log_dir)
    waiting = list(children)
    deadline = time.monotonic() + START_TIMEOUT_S
    while waiting:
        missing = bus.wait_for_services({c.name for c in waiting}, 0.5)
        for child in [c for c in waiting if c.name not in missing]:
            waiting.remove(child)
            print(f"tamp up: {child.name} up (pid {child.proc.pid})", flush=True)
        for child in waiting:
            if not child.alive():
                rc = child.proc.returncode if child.proc else None
                print(f"tamp up: {child.name} exited at start (code {rc}):\n{child.tail()}", file=sys.stderr)
                return 2 if rc == 2 else 1
        if waiting and time.monotonic() > deadline:
            raise LaunchError(f"{', '.join(c.name for c in waiting)} did not come up within {START_TIMEOUT_S:.0f} s")
    return None


def _supervise(router: Child, children: list[Child], watch: EpisodeWatch, args: argparse.Namespace,
               proc_log_dir: Path) -> int | None:
    """Follow the episode to its end, restarting dead services (--restart N); an exit code if it cannot end."""
    deadline = time.monotonic() + args.timeout
    restarts = 0
    while not watch.done.wait(0.2):
        if not router.alive() and restarts < args.restart:
            restarts += 1
            _restart(router, proc_log_dir, restarts)
        if any(c.name == "view" and not c.alive() for c in children):
            # watching is not part of the episode: it goes on without the view
            view = next(c for c in children if c.name == "view")
            children.remove(view)
            _say(f"the live view ended (code {view.proc.returncode}); the episode goes on\n{view.tail(3)}")
        dead = [c for c in children if not c.alive()]
        if dead and restarts < args.restart:
            for child in dead:
                restarts += 1
                _restart(child, proc_log_dir, restarts)
            continue
        if dead:
            names = ", ".join(f"{c.name} (code {c.proc.returncode})" for c in dead)
            print(f"tamp up: service died: {names}\n{dead[0].tail()}", file=sys.stderr)
            return 1
        if time.monotonic() > deadline:
            print(f"tamp up: episode did not finish within {args.timeout:.0f} s", file=sys.stderr)
            return 1
    return None


def _stop_all(router: Child, children: list[Child]) -> None:
    """Stop producers first and the listeners (recorder, view) last so the log holds everything, then the router."""
    listeners = ("recorder", "view")
    for child in reversed(children):
        if child.name not in listeners:
            child.stop()
    for child in children:
        if child.name in listeners:
            child.stop()
    router.stop()


def _restart(child: Child, log_dir: Path, count: int) -> None:
    """Start a dead service again (a supervisor's job: --restart N).

    A restarted recorder writes a new file beside the first (LOG.restart<N>.mcap) so the part
    recorded before its death is kept; the others pick up from what the bus tells them.
    """
    code = child.proc.returncode if child.proc else None
    if child.name == "recorder":
        out = Path(child.argv[child.argv.index("-o") + 1])
        base = out.with_suffix("").name.split(".restart")[0]
        child.argv[child.argv.index("-o") + 1] = str(out.with_name(f"{base}.restart{count}.mcap"))
    child.start(log_dir)
    print(f"tamp up: {child.name} died (code {code}); restarted (pid {child.proc.pid})", flush=True)


def register(sub: argparse._SubParsersAction) -> None:
    """Add `tamp up` (`tamp router` is services.bus.router_command)."""
    up = sub.add_parser("up", help="run a scene's task end to end with every service as its own process")
    up.add_argument("scene", help="scene file (JSON)")
    up.add_argument("--log", help="MCAP output (default logs/<UTC time>-<scene name>.mcap)")
    up.add_argument("--listen", help=f"router endpoint (default {DEFAULT_ROUTER})")
    up.add_argument("--speed", type=float, default=1.0, help="simulated time speed (0: as fast as possible)")
    up.add_argument("--event", action="append", default=[], metavar="T:KIND:ARGS",
                    help="inject a world change at sim time T s: move:OBJ:x,y,z, remove:OBJ, spill:OBJ, "
                         "grip_fail:OBJ (repeatable)")
    up.add_argument("--faults", metavar="FILE",
                    help="JSON file of the simulated Stretch's failure modes, e.g. push noise "
                         '{"push_slip": 0.5, "seed": 3} (overrides the scene\'s sim section)')
    up.add_argument("--feasibility", choices=MODES, default=DEFAULT_MODE,
                    help=f"feasibility feedback mode of the planner (default {DEFAULT_MODE})")
    up.add_argument("--seed", type=int, default=0, help="seed of the motion planner's sampling")
    up.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit of the episode (s)")
    up.add_argument("--restart", type=int, default=0, metavar="N",
                    help="restart services that die, up to N times in all (default 0: a death ends the episode)")
    up.add_argument("--view", action="store_true",
                    help="watch the episode live in Rerun (tamp view --live on the episode's bus; needs a display)")
    up.add_argument("--view-save", metavar="OUT.rrd",
                    help="the live Rerun view written to OUT.rrd instead of shown (implies --view)")
    up.add_argument("--secure", action="store_true",
                    help="TLS, a user/password per service and deny-by-default access control "
                         "(throw-away credentials unless --secure-dir holds a profile)")
    up.add_argument("--secure-dir", metavar="DIR",
                    help="secure profile folder: reused if it holds one, else made there and kept "
                         "(implies --secure)")
    up.set_defaults(func=up_main)


class Terminated(BaseException):
    """SIGTERM reached `tamp up`. A BaseException, like KeyboardInterrupt, so no ``except Exception`` on the way
    swallows it before run_episode's ``finally`` has stopped the services."""


def _terminate(signum: int, frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not cut the stopping short
    raise Terminated


def up_main(args: argparse.Namespace) -> int:
    """`tamp up`. SIGTERM (a service manager's stop, `kill`) stops every service as Ctrl-C does, exit 143;
    by default it would end the launcher alone and leave its services running."""
    if threading.current_thread() is not threading.main_thread():
        return run_episode(args)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return run_episode(args)
    except Terminated:
        print("tamp up: stopped (SIGTERM); every service stopped", file=sys.stderr)
        return 143
    finally:
        signal.signal(signal.SIGTERM, previous)


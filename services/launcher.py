"""`tamp router` and `tamp up`: run the whole system as separate OS processes.

`tamp up SCENE` starts a Zenoh router (zenoh-python in router mode), then the
recorder, mocap, motion, robot bridge and planner, each as its own process
connected to the router; it waits for each one's liveliness token before
starting the next (so the recorder hears everything), follows the episode on
tamp/episode/status, and stops everything when the episode ends.

Exit codes: 0 the goal holds at the end, 1 infeasible or failed, 2 bad input.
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

from services.bus import messages as m
from services.bus.config import (
    DEFAULT_ROUTER,
    BusConfigError,
    BusOptions,
    add_bus_arguments,
    build_config,
    options_from_args,
)
from services.bus.router import router_config, run_router
from services.bus.secure import SecureProfile, run_with_profile
from services.bus.session import Bus

TERMINAL_STATES = ("succeeded", "failed", "infeasible")
SERVICE_ORDER = ("recorder", "mocap", "motion", "bridge", "planner")
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 15.0


class LaunchError(RuntimeError):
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

    def on_status(self, msg: m.EpisodeStatus) -> None:
        self.status = msg
        if msg.state in TERMINAL_STATES:
            self.done.set()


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
    return {
        "recorder": _tamp("record", "-o", str(log_path), "--scene-name", scene_name, *connect),
        "mocap": _tamp("mocap", "--source", "sim", "--scene", scene_path, *connect),
        "motion": _tamp("motion", *connect),
        "bridge": _tamp("bridge", "--backend", "sim", "--scene", scene_path, *speed, *events, *state,
                        *connect),
        "planner": _tamp("planner", "--scene", scene_path, "--feasibility", args.feasibility, "--seed", str(args.seed),
                         *connect),
    }


def _progress(watch: EpisodeWatch, msg: m.EpisodeStatus) -> None:
    """One line per change of what the episode does."""
    if msg.state == "executing" and msg.step_index >= 0:
        line = f"[{msg.step_index + 1}/{len(msg.plan)}] {msg.step}"
    else:
        line = f"{msg.state}" + (f": {msg.reason}" if msg.reason else "")
    if line != watch.last_line:
        watch.last_line = line
        print(f"tamp up: {line}", flush=True)


def run_episode(args: argparse.Namespace, profile: SecureProfile | None = None) -> int:
    """Start everything, follow the episode, stop everything; the exit code of `tamp up`."""
    if profile is None and (getattr(args, "secure", False) or getattr(args, "secure_dir", None)):
        # --secure: TLS, a user per service and deny-by-default ACL (services/bus/secure.py).
        return run_with_profile(args.secure_dir, args.listen, lambda prof: run_episode(args, prof))
    from services.scene.load import SceneError, load_scene

    try:
        scene = load_scene(args.scene)
    except SceneError as exc:
        print(f"tamp up: {exc}", file=sys.stderr)
        return 2
    from services.robot_bridge.events import EventError, check_event_objects, parse_event

    try:
        check_event_objects([parse_event(text) for text in args.event], {o.name for o in scene.objects})
    except EventError as exc:
        print(f"tamp up: {exc}", file=sys.stderr)
        return 2
    endpoint = profile.endpoint if profile else (args.listen or DEFAULT_ROUTER)
    if not _port_free(endpoint):
        print(f"tamp up: --listen {endpoint}: the address is in use (another router running?)", file=sys.stderr)
        return 2
    log_path = Path(args.log) if args.log else _default_log(scene.name)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    proc_log_dir = log_path.parent / f"{log_path.stem}.services"
    proc_log_dir.mkdir(parents=True, exist_ok=True)
    bridge_state_path(log_path).unlink(missing_ok=True)  # a new episode starts the scene afresh

    router = Child("router", _tamp("router", "--listen", endpoint,
                                   *(["--config", str(profile.router_config)] if profile else [])))
    argvs = service_argvs(args, str(Path(args.scene).resolve()), scene.name, log_path, endpoint)
    if profile:
        argvs = {name: [*argv, "--config", str(profile.client_config(name))] for name, argv in argvs.items()}
    children = [Child(name, argvs[name]) for name in SERVICE_ORDER]
    watch = EpisodeWatch()
    bus: Bus | None = None
    code = 1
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
        for child in children:
            child.start(proc_log_dir)
            deadline = time.monotonic() + START_TIMEOUT_S
            while bus.wait_for_services({child.name}, 0.5):
                if not child.alive():
                    rc = child.proc.returncode if child.proc else None
                    print(f"tamp up: {child.name} exited at start (code {rc}):\n{child.tail()}", file=sys.stderr)
                    return 2 if rc == 2 else 1
                if time.monotonic() > deadline:
                    raise LaunchError(f"{child.name} did not come up within {START_TIMEOUT_S:.0f} s")
            print(f"tamp up: {child.name} up (pid {child.proc.pid})", flush=True)
        deadline = time.monotonic() + args.timeout
        restarts = 0
        while not watch.done.wait(0.2):
            if not router.alive() and restarts < args.restart:
                restarts += 1
                _restart(router, proc_log_dir, restarts)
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
        status = watch.status
        assert status is not None
        if status.state == "succeeded" and status.goal_holds:
            print(f"tamp up: goal holds; log {log_path}", flush=True)
            code = 0
        else:
            print(f"tamp up: episode {status.state}: {status.reason}; log {log_path}", flush=True)
            code = 1
        return code
    except LaunchError as exc:
        print(f"tamp up: {exc}", file=sys.stderr)
        return 1
    finally:
        if bus is not None:
            bus.close()
        # Stop producers first and the recorder last so the log holds everything.
        for child in reversed(children):
            if child.name != "recorder":
                child.stop()
        for child in children:
            if child.name == "recorder":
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


def run_router_command(args: argparse.Namespace) -> int:
    """`tamp router`: a Zenoh router in this process until SIGINT/SIGTERM."""
    opts = options_from_args(args)
    try:
        conf = router_config(opts.listen, opts)
    except BusConfigError as exc:
        print(f"tamp router: {exc}", file=sys.stderr)
        return 2
    try:
        run_router(conf)
    except Exception as exc:  # zenoh refuses e.g. an address in use
        print(f"tamp router: cannot start: {str(exc).split(' at /', 1)[0]}", file=sys.stderr)
        return 1
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `tamp up` and `tamp router`."""
    up = sub.add_parser("up", help="run a scene's task end to end with every service as its own process")
    up.add_argument("scene", help="scene file (JSON)")
    up.add_argument("--log", help="MCAP output (default logs/<UTC time>-<scene name>.mcap)")
    up.add_argument("--listen", help=f"router endpoint (default {DEFAULT_ROUTER})")
    up.add_argument("--speed", type=float, default=1.0, help="simulated time speed (0: as fast as possible)")
    up.add_argument("--event", action="append", default=[], metavar="T:KIND:ARGS",
                    help="inject a world change at sim time T s: move:OBJ:x,y,z, remove:OBJ, spill:OBJ, "
                         "grip_fail:OBJ (repeatable)")
    up.add_argument("--feasibility", choices=("paper", "state_aware"), default="paper",
                    help="feasibility feedback mode of the planner")
    up.add_argument("--seed", type=int, default=0, help="seed of the motion planner's sampling")
    up.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit of the episode (s)")
    up.add_argument("--restart", type=int, default=0, metavar="N",
                    help="restart services that die, up to N times in all (default 0: a death ends the episode)")
    up.add_argument("--secure", action="store_true",
                    help="TLS, a user/password per service and deny-by-default access control "
                         "(throw-away credentials unless --secure-dir holds a profile)")
    up.add_argument("--secure-dir", metavar="DIR",
                    help="secure profile folder: reused if it holds one, else made there and kept "
                         "(implies --secure)")
    up.set_defaults(func=run_episode)

    router = sub.add_parser("router", help="run a Zenoh router (zenoh-python, router mode)")
    add_bus_arguments(router, default_mode="router")
    router.set_defaults(func=run_router_command)


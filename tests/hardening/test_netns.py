"""Demo 1 across three "machines": Linux network namespaces joined by veth pairs.

    ns R (router)    10.77.1.1 --veth-- 10.77.1.2  ns P (planner, motion)
                     10.77.2.1 --veth-- 10.77.2.2  ns E (bridge, mocap, recorder)

The router listens on tcp/0.0.0.0:7447 inside R; every service connects to R's
address on its own link, so each message between P and E crosses two veth links
and the router, as it would between a workstation, the robot and the mocap PC.
The namespaces have no other interface and no default route, so no traffic can
leave them; the addresses exist only inside namespaces this test creates and
deletes (in a finally). Needs root and `ip`; skipped with the reason otherwise.
The secure variant runs the same on the secure profile (TLS with one certificate for the
router's two addresses, a user per service, the ACL), each service given only its own config file.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.bus.secure import make_secure_profile
from services.launcher import service_argvs
from tests.netutil import wait_until

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "scenes" / "soup_demo1.json"
PORT = 7447
EPISODE_TIMEOUT_S = 300.0  # a bound on a hung episode only (a loaded machine runs it in about a minute)
TAG = f"t{os.getpid() % 100000}"
NAMESPACES = {"router": f"{TAG}r", "planning": f"{TAG}p", "robot": f"{TAG}e"}
LINKS = {  # namespace -> (its veth, the router's veth, router address, its address)
    "planning": (f"{TAG}p0", f"{TAG}p1", "10.77.1.1", "10.77.1.2"),
    "robot": (f"{TAG}e0", f"{TAG}e1", "10.77.2.1", "10.77.2.2"),
}


def ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


def build_namespaces() -> None:
    router_ns = NAMESPACES["router"]
    for ns in NAMESPACES.values():
        ip("netns", "add", ns)
        ip("-n", ns, "link", "set", "lo", "up")
    for name, (veth, peer, router_addr, addr) in LINKS.items():
        ns = NAMESPACES[name]
        ip("link", "add", veth, "netns", ns, "type", "veth", "peer", "name", peer, "netns", router_ns)
        ip("-n", ns, "addr", "add", f"{addr}/24", "dev", veth)
        ip("-n", router_ns, "addr", "add", f"{router_addr}/24", "dev", peer)
        ip("-n", ns, "link", "set", veth, "up")
        ip("-n", router_ns, "link", "set", peer, "up")


def delete_namespaces() -> None:
    for ns in NAMESPACES.values():
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)  # takes its veths along


@pytest.fixture()
def namespaces() -> Iterator[None]:
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (euid is not 0)")
    if shutil.which("ip") is None:
        pytest.skip("network namespaces need the `ip` command (iproute2), not found on PATH")
    try:
        build_namespaces()
    except RuntimeError as exc:
        delete_namespaces()
        pytest.skip(f"cannot make network namespaces here: {exc}")
    try:
        yield
    finally:
        delete_namespaces()


class Procs:
    """Processes started inside namespaces, stopped (SIGINT, then SIGKILL) at the end."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, where: str, argv: list[str]) -> subprocess.Popen:
        out = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - the child's stdout for its life
        proc = subprocess.Popen(["ip", "netns", "exec", NAMESPACES[where], *argv], cwd=REPO, stdout=out,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.procs[name] = proc
        return proc

    def tails(self) -> str:
        return "\n".join(f"--- {name}:\n" + "\n".join(
            (self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()[-10:])
            for name in self.procs)

    def stop_all(self) -> None:
        for name in [n for n in self.procs if n != "recorder"] + [n for n in self.procs if n == "recorder"]:
            proc = self.procs[name]
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def tcp_reachable(where: str, host: str, port: int) -> bool:
    probe = f"import socket; socket.create_connection(({host!r}, {port}), timeout=0.5).close()"
    done = subprocess.run(["ip", "netns", "exec", NAMESPACES[where], sys.executable, "-c", probe],
                          capture_output=True, check=False)
    return done.returncode == 0


@pytest.mark.parametrize("secure", [False, True], ids=["tcp", "secure"])
def test_demo1_goal_across_three_namespaces(namespaces: None, tmp_path: Path, secure: bool) -> None:
    """secure: the router listens on TLS with usrpwd and the ACL; each client has only its own file."""
    from services.recorder.logfile import read_messages

    log = tmp_path / "netns.mcap"
    opts = argparse.Namespace(speed=0.0, event=[], feasibility="paper", seed=0)
    proto = "tls" if secure else "tcp"
    planning_ep = f"{proto}/{LINKS['planning'][2]}:{PORT}"
    robot_ep = f"{proto}/{LINKS['robot'][2]}:{PORT}"
    planning = service_argvs(opts, str(SCENE), "soup_demo1", log, planning_ep)
    robot = service_argvs(opts, str(SCENE), "soup_demo1", log, robot_ep)
    router_argv = [sys.executable, "-m", "services.cli", "router", "--listen", f"{proto}/0.0.0.0:{PORT}"]
    if secure:
        # One certificate valid for the router's address on both links.
        profile = make_secure_profile(tmp_path / "secure", endpoint=planning_ep,
                                      router_names=(LINKS["robot"][2],))
        router_argv += ["--config", str(profile.router_config)]
        for argvs in (planning, robot):
            for name, argv in argvs.items():
                argv += ["--config", str(profile.client_config(name))]
    procs = Procs(tmp_path)
    try:
        procs.start("router", "router", router_argv)
        wait_until(lambda: tcp_reachable("planning", LINKS["planning"][2], PORT)
                   and tcp_reachable("robot", LINKS["robot"][2], PORT), 30, "the router from both namespaces",
                   poll_s=0.1)
        for name in ("recorder", "mocap", "bridge"):
            procs.start(name, "robot", robot[name])
        procs.start("motion", "planning", planning["motion"])
        planner = procs.start("planner", "planning", [*planning["planner"], "--exit-when-done"])
        try:
            code = planner.wait(EPISODE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"planner did not finish within {EPISODE_TIMEOUT_S:.0f} s\n{procs.tails()}")
        assert code == 0, f"planner exited {code}\n{procs.tails()}"
    finally:
        procs.stop_all()
    # The recorder (namespace E) logged the planner's commands (namespace P): they crossed the router.
    # read tolerantly: on a loaded machine the recorder may be stopped before it finishes the file
    topics = [msg.topic for msg in read_messages(log)]
    assert "tamp/robot/command" in topics
    assert "tamp/motion/reply" in topics
    assert topics.count("tamp/episode/status") >= 1

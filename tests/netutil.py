"""Small helpers the process tests share: free ports and waiting on conditions (never fixed sleeps).

``wait_until`` is the one place a test polls; it polls an event (a message heard, a file
written, a port open) against a deadline that only decides when to give up.
"""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from services.bus.router import router_config, run_router

__all__ = ["free_port", "holds_within", "router_in_thread", "stop_process", "wait_listening", "wait_until"]

PORTS = range(20_000, 32_000)
"""Where test routers listen: below Linux's ephemeral range (32768-60999 by default), so no outgoing
connection of a parallel test can take the port between free_port() and the router's bind."""


def _worker_index() -> tuple[int, int]:
    """(this pytest-xdist worker's index, how many workers): each worker draws from its own slice of PORTS."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    return int(worker.removeprefix("gw") or 0), max(count, 1)


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on now, from this worker's slice of PORTS."""
    index, count = _worker_index()
    width = len(PORTS) // count
    start = PORTS.start + index * width
    for _ in range(200):
        port = start + random.randrange(width)
        with socket.socket() as sock:
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    raise RuntimeError(f"no free port in {start}..{start + width - 1}")


def holds_within(condition: Callable[[], bool], timeout_s: float, poll_s: float = 0.02) -> bool:
    """Poll ``condition`` until it holds or the deadline passes; whether it held (checked once more at the end).

    The deadline only decides when to give up on an event that should come; a passing test never waits it out.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(poll_s)
    return condition()


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.02) -> None:
    """Poll ``condition`` until it holds; fail the test naming ``what`` when it does not in time."""
    if not holds_within(condition, timeout_s, poll_s):
        raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def wait_listening(host: str, port: int, timeout_s: float) -> None:
    """Wait until something accepts TCP connections on host:port."""

    def accepts() -> bool:
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return True
        except OSError:
            return False

    wait_until(accepts, timeout_s, f"a listener on {host}:{port}", poll_s=0.05)


@contextmanager
def router_in_thread(timeout_s: float = 10.0) -> Iterator[str]:
    """A real zenoh router on a free port, in a thread of this process; yields its endpoint once it listens."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    stop = threading.Event()
    thread = threading.Thread(target=run_router, args=(router_config([endpoint]), stop), daemon=True)
    thread.start()
    try:
        wait_listening("127.0.0.1", port, timeout_s)
        yield endpoint
    finally:
        stop.set()
        thread.join(timeout=5)


def stop_process(proc: subprocess.Popen) -> str:
    """SIGINT a service as a user's Ctrl-C would (kill it if it does not stop); its stderr."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.stderr.read() if proc.stderr else ""

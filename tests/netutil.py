"""Small helpers the process tests share: free ports and waiting on conditions (never fixed sleeps)."""

from __future__ import annotations

import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from services.bench import free_port
from services.bus.router import router_config, run_router

__all__ = ["free_port", "router_in_thread", "stop_process", "wait_listening", "wait_until"]


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.02) -> None:
    """Poll ``condition`` until it holds; fail the test naming ``what`` when it does not in time."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(poll_s)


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

"""Small helpers the process tests share: free ports and waiting on conditions (never fixed sleeps)."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from services.bench import free_port

__all__ = ["free_port", "wait_listening", "wait_until"]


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

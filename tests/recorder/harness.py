"""Real-Zenoh helpers for recorder and replay tests: a router in a thread, client buses, processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import zenoh

from services.bus.config import BusOptions, build_config
from services.bus.session import Bus
from tests.netutil import holds_within, router_in_thread

REPO = Path(__file__).resolve().parents[2]


@contextmanager
def router() -> Iterator[str]:
    """A zenoh router on a free port, in a thread; yields its endpoint once it answers."""
    with router_in_thread(timeout_s=20.0) as endpoint:
        assert wait_until(lambda: _answers(endpoint), timeout_s=20.0), "router did not come up"
        yield endpoint


def _answers(endpoint: str) -> bool:
    """A client can connect and sees the router's health token (connecting fails until it listens)."""
    try:
        with client_bus("probe", endpoint) as probe:
            return not probe.wait_for_services({"router"}, timeout_s=2.0)
    except zenoh.ZError:
        return False


@contextmanager
def client_bus(service: str, endpoint: str) -> Iterator[Bus]:
    bus = Bus(service, build_config(BusOptions(connect=[endpoint])))
    try:
        yield bus
    finally:
        bus.close()


def tamp(*args: str, **kwargs) -> subprocess.Popen:
    """Start `tamp ARGS` as a real process (the module entry point, so PATH does not matter)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "services.cli", *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def start_recorder(endpoint: str, out: Path, bus: Bus, *extra: str) -> subprocess.Popen:
    """`tamp record [EXTRA]` as a process; returns once its health token is up (its subscriber is live)."""
    proc = tamp("record", "-o", str(out), "-e", endpoint, *extra)
    missing = bus.wait_for_services({"recorder"}, timeout_s=20.0)
    if missing:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"recorder never became healthy: {err}")
    return proc


def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 20.0) -> tuple[int, str]:
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=timeout_s)
    return proc.returncode, err


def wait_until(predicate, timeout_s: float = 10.0, period_s: float = 0.02) -> bool:
    """Poll ``predicate`` until true or timeout (a condition, not a fixed sleep): tests.netutil.holds_within."""
    return holds_within(predicate, timeout_s, period_s)

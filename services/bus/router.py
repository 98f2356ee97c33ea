"""A Zenoh router run by zenoh-python itself, so nothing external is needed."""

from __future__ import annotations

import json
import signal
import threading

import zenoh

from services.bus.config import DEFAULT_ROUTER, BusOptions, build_config
from services.kernel import messages as m


def router_config(listen: list[str] | None = None, opts: BusOptions | None = None) -> zenoh.Config:
    """Router-mode config listening on ``listen``.

    Without ``listen``, a ``--config`` file's own listen and connect endpoints stand (the secure
    profile's router.json5 says where it listens); without either, tcp/127.0.0.1:7447.
    """
    opts = opts or BusOptions()
    opts.mode = "router"
    opts.listen = listen or opts.listen or ([] if opts.config_file else [DEFAULT_ROUTER])
    conf = build_config(opts)
    # A router must not also connect to itself by default.
    if not opts.connect and not opts.config_file:
        conf.insert_json5("connect/endpoints", json.dumps([]))
    return conf


def run_router(conf: zenoh.Config, stop: threading.Event | None = None) -> None:
    """Open a router session and keep it until SIGINT/SIGTERM (or ``stop`` is set)."""
    stop = stop or threading.Event()
    session = zenoh.open(conf)
    token = session.liveliness().declare_token(m.health_key("router"))
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    try:
        stop.wait()
    finally:
        token.undeclare()
        session.close()

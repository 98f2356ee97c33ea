"""Zenoh session configuration, with the zenoh-python examples' precedence.

Order: a config file (``--config``), then ``--mode/--connect/--listen``, then
``--cfg KEY:VALUE`` overrides. Multicast scouting is off unless a file or a
``--cfg`` turns it on, so a test or a laptop never talks to strangers.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from services.kernel.errors import InputError

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


class BusConfigError(InputError):
    """A bus flag or config file is wrong; the message says which and why."""


def zenoh_reason(exc: Exception) -> str:
    """zenoh's error text without its Rust source location, on one line."""
    text = str(exc).split(" at /", 1)[0]
    return " ".join(text.replace("\\n", " ").split())


@dataclass
class BusOptions:
    """What the command line said about the bus."""

    mode: str = "client"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    config_file: str | None = None
    cfg: list[str] = field(default_factory=list)
    no_multicast_scouting: bool = True


def add_bus_arguments(parser: argparse.ArgumentParser, *, default_mode: str = "client") -> None:
    """Add the bus flags every service shares."""
    group = parser.add_argument_group("bus")
    group.add_argument("--mode", choices=("client", "peer", "router"), default=default_mode,
                       help=f"zenoh session mode (default {default_mode})")
    group.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                       help=f"endpoint to connect to (default {DEFAULT_ROUTER} in client mode)")
    group.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                       help="endpoint to listen on")
    group.add_argument("--config", dest="config_file", metavar="FILE", help="zenoh JSON5 config file")
    group.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE",
                       help="override a config key with a JSON5 value, e.g. --cfg 'scouting/multicast/enabled:true'")


def options_from_args(args: argparse.Namespace) -> BusOptions:
    """The BusOptions of parsed arguments."""
    return BusOptions(mode=args.mode, connect=list(args.connect), listen=list(args.listen),
                      config_file=args.config_file, cfg=list(args.cfg))


SHARED_MEMORY_OFF = ("transport/shared_memory/enabled", "false")
"""Zenoh's shared memory is off on every session the bus opens (clients and router).

Zenoh 1.x moves each payload of 3072 bytes or more between processes of one host through shared memory,
and a receiver that maps such a chunk after its sender's watchdog reclaimed it (a Python service on a
loaded machine) drops the message, logging it only at debug level (eclipse-zenoh/zenoh#2628). Plans,
motion requests and replies and episode statuses are that large: the recorder lost a PlanMsg that way
(issue 21). Our messages are a few kB, which shared memory does not make faster.
``--cfg transport/shared_memory/enabled:true`` turns it back on.
"""


def build_config(opts: BusOptions) -> zenoh.Config:
    """A zenoh.Config from the options, applying file < flags < --cfg (shared memory off: SHARED_MEMORY_OFF)."""
    if opts.config_file:
        path = Path(opts.config_file)
        if not path.is_file():
            raise BusConfigError(f"--config {opts.config_file}: no such file")
        try:
            conf = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own ZError for bad JSON5
            raise BusConfigError(f"--config {opts.config_file}: {zenoh_reason(exc)}") from None
    else:
        conf = zenoh.Config()
        if opts.no_multicast_scouting:
            conf.insert_json5("scouting/multicast/enabled", "false")
    try:
        conf.insert_json5("mode", json.dumps(opts.mode))
        conf.insert_json5(*SHARED_MEMORY_OFF)
        connect = opts.connect
        if not connect and opts.mode == "client" and not opts.config_file:
            connect = [DEFAULT_ROUTER]
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(connect))
        if opts.listen:
            conf.insert_json5("listen/endpoints", json.dumps(opts.listen))
    except Exception as exc:
        raise BusConfigError(f"bus flags: {zenoh_reason(exc)}") from None
    for item in opts.cfg:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise BusConfigError(f"--cfg {item!r}: expected KEY:VALUE")
        try:
            conf.insert_json5(key, value)
        except Exception as exc:
            raise BusConfigError(f"--cfg {item!r}: {zenoh_reason(exc)}") from None
    return conf

"""`tamp record`: record the bus into MCAP, or recover a log cut by a killed recorder."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

from services.bus.config import add_bus_arguments

DEFAULT_MAX_BACKLOG_MB = 256.0
"""Defaults of --max-backlog-mb and --block-s: the recorder's MAX_BACKLOG_BYTES and BLOCK_S, repeated here
so that building the CLI does not import zenoh (a test checks they agree)."""
DEFAULT_BLOCK_S = 1.0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `record` sub-command."""
    p = subparsers.add_parser("record", help="record everything under tamp/** into an MCAP log",
                              description="Record every bus message with its schema into MCAP. "
                              "With --recover, repair a log whose recorder was killed.")
    p.add_argument("-o", "--output", metavar="OUT.mcap",
                   help="output file (default logs/<UTC time>-<scene name>.mcap)")
    p.add_argument("--scene-name", default="episode", help="name used in the default file name")
    p.add_argument("--max-backlog-mb", type=_bound(allow_zero=False), default=DEFAULT_MAX_BACKLOG_MB, metavar="N",
                   help="bound of the queue of samples waiting for the disk, in MiB (default 256); "
                   "past it a sample waits --block-s, then is dropped and counted as 'backlog'")
    p.add_argument("--block-s", type=_bound(allow_zero=True), default=DEFAULT_BLOCK_S, metavar="S",
                   help="longest a sample waits for room in a full queue, back-pressuring the publishers "
                   "(default 1.0; keep it well under zenoh's block/wait_before_close, 5 s by default)")
    p.add_argument("--recover", metavar="BROKEN.mcap",
                   help="copy every complete message of a truncated log into -o FIXED.mcap "
                   "(default BROKEN.recovered.mcap) and exit")
    add_bus_arguments(p)
    p.set_defaults(func=_main)


def _bound(*, allow_zero: bool) -> Callable[[str], float]:
    """An argparse type for a finite number > 0 (or >= 0): a bad bound fails at the flag, not mid-recording."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
            raise argparse.ArgumentTypeError(f"must be a finite number {'>= 0' if allow_zero else '> 0'}: {text}")
        return value

    return parse


def _main(args: argparse.Namespace) -> int:
    if args.recover:
        return _recover(args)
    from services.recorder.recorder import run_record

    return run_record(args)


def _recover(args: argparse.Namespace) -> int:
    from services.recorder.logfile import LogError
    from services.recorder.recover import recover

    broken = Path(args.recover)
    output = Path(args.output) if args.output else broken.with_name(f"{broken.stem}.recovered.mcap")
    try:
        report = recover(broken, output)
    except LogError as exc:
        print(f"tamp record --recover: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"tamp record --recover: {output}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    tail = f"; source {report.error}" if report.truncated else "; source was complete"
    print(f"tamp record --recover: wrote {output}: {report.messages} messages on "
          f"{report.channels} channels, {report.gaps} sequence gaps{tail}", file=sys.stderr)
    return 0

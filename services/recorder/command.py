"""`tamp record`: record the bus into MCAP, or recover a log cut by a killed recorder."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from services.bus.config import add_bus_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `record` sub-command."""
    p = subparsers.add_parser("record", help="record everything under tamp/** into an MCAP log",
                              description="Record every bus message with its schema into MCAP. "
                              "With --recover, repair a log whose recorder was killed.")
    p.add_argument("-o", "--output", metavar="OUT.mcap",
                   help="output file (default logs/<UTC time>-<scene name>.mcap)")
    p.add_argument("--scene-name", default="episode", help="name used in the default file name")
    p.add_argument("--recover", metavar="BROKEN.mcap",
                   help="copy every complete message of a truncated log into -o FIXED.mcap "
                   "(default BROKEN.recovered.mcap) and exit")
    add_bus_arguments(p)
    p.set_defaults(func=_main)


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

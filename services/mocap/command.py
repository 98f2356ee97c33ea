"""The `tamp mocap` and `tamp natnet-emulator` sub-commands: flags in, one clear line on bad input."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from services.bus.config import add_bus_arguments
from services.kernel.errors import InputError
from services.kernel.scene_loader import load_scene
from services.mocap import natnet_protocol as proto
from services.mocap.frames import Frame
from services.mocap.log_source import read_log
from services.mocap.natnet_emulator import (
    EmulatorOptions,
    NatNetEmulator,
    load_pose_script,
    script_from_frames,
    script_from_scene,
)
from services.mocap.natnet_source import (
    UP_AXES,
    NatNetOptions,
    load_map_file,
    parse_map_items,
)
from services.mocap.service import SOURCES, MocapConfig, run
from services.mocap.sim_source import SimMocapOptions


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `mocap` and `natnet-emulator`."""
    p = subparsers.add_parser("mocap", help="motion capture: frames, world state and events",
                              description="Publish mocap frames (240 Hz), the world state and world events.")
    p.add_argument("--source", choices=sorted(SOURCES), default="sim",
                   help="where poses come from (default sim)")
    p.add_argument("--scene", metavar="SCENE", help="scene file (default: wait for tamp/scene)")
    p.add_argument("--log", metavar="LOG.mcap", help="log to read poses from (--source log)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="log playback speed factor (0: as fast as possible)")
    nat = p.add_argument_group("natnet")
    nat.add_argument("--server", default="127.0.0.1", metavar="IP", help="Motive's address")
    nat.add_argument("--local", default="127.0.0.1", metavar="IP",
                     help="this host's address on Motive's network")
    cast = nat.add_mutually_exclusive_group()
    cast.add_argument("--multicast", dest="multicast", action="store_true", help="Motive streams multicast")
    cast.add_argument("--unicast", dest="multicast", action="store_false",
                      help="Motive streams unicast (default)")
    p.set_defaults(multicast=False)
    nat.add_argument("--multicast-group", default=proto.DEFAULT_MULTICAST_GROUP, metavar="IP")
    nat.add_argument("--command-port", type=int, default=proto.DEFAULT_COMMAND_PORT)
    nat.add_argument("--data-port", type=int, default=proto.DEFAULT_DATA_PORT)
    nat.add_argument("--map", action="append", default=[], metavar="BODY=OBJ",
                     help="Motive rigid body BODY is scene object OBJ (repeatable)")
    nat.add_argument("--up-axis", choices=UP_AXES, default="z",
                     help="Motive's streaming up axis (default z; Motive's own default is y)")
    nat.add_argument("--map-file", metavar="FILE", help='JSON {"map": {"BODY": "OBJ"}}; --map wins over it')
    sim = p.add_argument_group("sim")
    sim.add_argument("--noise-m", type=float, default=0.0, help="position noise sigma (m)")
    sim.add_argument("--latency-ms", type=float, default=0.0, help="frame latency (ms of sim time)")
    sim.add_argument("--drop-rate", type=float, default=0.0, help="probability a frame is lost")
    sim.add_argument("--seed", type=int, default=0, help="seed of noise and drops")
    add_bus_arguments(p)
    p.set_defaults(func=mocap_main)

    e = subparsers.add_parser("natnet-emulator",
                              help="a NatNet 4.x server streaming scripted or logged poses",
                              description="Stand in for OptiTrack Motive: NatNet over UDP.")
    src = e.add_mutually_exclusive_group(required=True)
    src.add_argument("--poses", metavar="FILE", help="JSON pose script")
    src.add_argument("--log", metavar="LOG.mcap", help="stream the log's tamp/mocap/frame (or truth) poses")
    src.add_argument("--scene", metavar="SCENE", help="stream a scene's objects still at their poses")
    e.add_argument("--host", default="127.0.0.1", help="address to serve on")
    e.add_argument("--command-port", type=int, default=proto.DEFAULT_COMMAND_PORT)
    e.add_argument("--data-port", type=int, default=proto.DEFAULT_DATA_PORT)
    e.add_argument("--multicast", action="store_true", help="stream to the multicast group")
    e.add_argument("--multicast-group", default=proto.DEFAULT_MULTICAST_GROUP)
    e.add_argument("--natnet-version", choices=[f"{a}.{b}" for a, b in proto.SUPPORTED_VERSIONS],
                   default="{}.{}".format(*proto.DEFAULT_VERSION))
    e.add_argument("--rate-hz", type=float, default=240.0, help="frames per second (default 240)")
    e.add_argument("--loop", action="store_true", help="start the script over at its end")
    e.set_defaults(func=emulator_main)


def _fail(command: str, message: str) -> int:
    print(f"tamp {command}: {message}", file=sys.stderr)
    return 2


def config_from_args(args: argparse.Namespace) -> MocapConfig:
    """The service configuration of parsed flags; raises ValueError with a user-facing message."""
    scene = load_scene(args.scene) if args.scene else None
    if args.source == "log" and not args.log:
        raise InputError("--source log needs --log LOG.mcap")
    for name in ("noise_m", "latency_ms"):
        if getattr(args, name) < 0:
            raise InputError(f"--{name.replace('_', '-')} must be >= 0")
    if not 0.0 <= args.drop_rate < 1.0:
        raise InputError("--drop-rate must be in [0, 1)")
    mapping = load_map_file(args.map_file) if args.map_file else {}
    mapping.update(parse_map_items(args.map))
    return MocapConfig(
        source=args.source, scene=scene, log_path=args.log, speed=args.speed,
        sim=SimMocapOptions(noise_m=args.noise_m, latency_ns=round(args.latency_ms * 1e6),
                            drop_rate=args.drop_rate, seed=args.seed),
        natnet=NatNetOptions(server=args.server, local=args.local, multicast=args.multicast,
                             multicast_group=args.multicast_group, command_port=args.command_port,
                             data_port=args.data_port, mapping=mapping, up_axis=args.up_axis))


def mocap_main(args: argparse.Namespace) -> int:
    """`tamp mocap`."""
    return run(args, config_from_args(args))


def emulator_main(args: argparse.Namespace) -> int:
    """`tamp natnet-emulator`: serve until SIGINT/SIGTERM."""
    if args.poses:
        script = load_pose_script(args.poses)
    elif args.scene:
        script = script_from_scene(load_scene(args.scene))
    else:
        script = script_from_frames(f for f in read_log(args.log) if isinstance(f, Frame))
    major, minor = (int(x) for x in args.natnet_version.split("."))
    options = EmulatorOptions(host=args.host, command_port=args.command_port, data_port=args.data_port,
                              multicast=args.multicast, multicast_group=args.multicast_group,
                              version=(major, minor), rate_hz=args.rate_hz, loop=args.loop)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        emulator = NatNetEmulator(script, options).start()
    except OSError as exc:
        return _fail("natnet-emulator",
                     f"cannot serve on {args.host}:{args.command_port}: {exc.strerror or exc}")
    print(f"natnet-emulator: NatNet {args.natnet_version} on {args.host}:{emulator.command_port}, "
          f"{len(script.descriptions)} bodies, {len(script.frames)} frames", flush=True)
    try:
        stop.wait()
    finally:
        emulator.stop()
    return 0

"""The mocap service: a source's frames in, frames, world state, events and viewer poses out.

Reads like its table of contents: pick the source from :data:`SOURCES`, wire it
to a :class:`~services.mocap.pipeline.MocapPipeline`, subscribe to the robot
state and the scene, report drop counts.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from services.bus.clock import Clock, ManualClock, WallClock
from services.bus.follow import Follower
from services.bus.service import run_service
from services.bus.session import Bus
from services.kernel import messages as m
from services.kernel.errors import SceneError
from services.kernel.scene import Scene
from services.kernel.scene_loader import checked_scene
from services.mocap.frames import ContentsObservation, Frame
from services.mocap.log_source import LogSourceError, read_log
from services.mocap.natnet_source import NatNetOptions, NatNetSource
from services.mocap.pipeline import MocapPipeline
from services.mocap.sim_source import SimMocap, SimMocapOptions

log = logging.getLogger(__name__)

DROP_LOG_PERIOD_S = 1.0


@dataclass
class MocapConfig:
    """Everything the service needs, from the command line (see services.mocap.command)."""

    source: str = "sim"
    scene: Scene | None = None
    sim: SimMocapOptions | None = None
    natnet: NatNetOptions | None = None
    log_path: str | None = None
    speed: float = 1.0


SourceRunner = Callable[[MocapPipeline, Bus, MocapConfig, threading.Event], None]


def run_sim(pipeline: MocapPipeline, bus: Bus, config: MocapConfig, stop: threading.Event) -> None:
    """Subscribe to the simulator's truth and turn every sample into 240 Hz frames.

    Mocap follows the simulator (services.bus.follow): at --speed 0 the simulator runs no further ahead of
    the truth mocap has turned into frames and world states than the lockstep lead, so what the executive
    sees is never seconds of sim time behind the robot. Its progress goes out after the sample's output,
    in the same burst, so whoever hears it has heard that output first.
    """
    sim = SimMocap(config.sim, pipeline.drops)
    lock = threading.Lock()
    follower = Follower(bus, bus.service)

    def on_truth(truth: m.SimTruth) -> None:
        with lock:  # SimMocap keeps the previous sample; samples must be pushed one at a time
            frames, contents = sim.push(truth)
        pipeline.on_sim_output(frames, contents, follower, truth.header.stamp_ns)

    bus.subscribe(m.SIM_TRUTH, on_truth)


def run_natnet(pipeline: MocapPipeline, bus: Bus, config: MocapConfig, stop: threading.Event) -> None:
    """Receive Motive's NatNet stream on a thread of its own."""
    source = NatNetSource(config.natnet or NatNetOptions(), pipeline.drops)
    thread = threading.Thread(target=source.run, args=(pipeline.on_frame, stop, bus.clock.now_ns),
                              name="natnet-source", daemon=True)
    thread.start()


def run_log(pipeline: MocapPipeline, bus: Bus, config: MocapConfig, stop: threading.Event) -> None:
    """Play a log's frames at their recorded pace times ``speed`` (0: as fast as possible)."""
    clock = bus.clock

    def play() -> None:
        start_wall = time.monotonic()
        first_ns: int | None = None
        try:
            for item in read_log(config.log_path or "", pipeline.drops):
                if stop.is_set():
                    return
                if first_ns is None:
                    first_ns = item.stamp_ns
                if config.speed > 0:
                    due = start_wall + (item.stamp_ns - first_ns) / 1e9 / config.speed
                    if stop.wait(max(0.0, due - time.monotonic())):
                        return
                if isinstance(clock, ManualClock):
                    clock.ns = max(clock.ns, item.stamp_ns)
                if isinstance(item, Frame):
                    pipeline.on_frame(item)
                elif isinstance(item, ContentsObservation):
                    pipeline.on_contents(item)
        except LogSourceError as exc:
            bus.log("error", str(exc))
            return
        bus.log("info", f"log {config.log_path} played to its end")

    threading.Thread(target=play, name="log-source", daemon=True).start()


SOURCES: dict[str, SourceRunner] = {"sim": run_sim, "natnet": run_natnet, "log": run_log}
"""Motion-capture sources by name (the CLI's --source choices)."""


def source_clock(source: str) -> Clock | None:
    """The time base of a source: the sim clock (followed), the host clock for OptiTrack, the log's own."""
    if source == "natnet":
        return WallClock()
    if source == "log":
        return ManualClock()
    return None


def setup(config: MocapConfig) -> Callable[[Bus, threading.Event], None]:
    """The run_service setup of the mocap service."""

    def _setup(bus: Bus, stop: threading.Event) -> None:
        pipeline = MocapPipeline(bus, config.scene)
        bus.subscribe(m.ROBOT_STATE, pipeline.on_robot_state)
        bus.subscribe(m.SCENE, lambda msg: _on_scene(pipeline, bus, msg))
        SOURCES[config.source](pipeline, bus, config, stop)
        threading.Thread(target=_log_drops, args=(pipeline, bus, stop), name="mocap-drops",
                         daemon=True).start()
        bus.log("info", f"mocap: source {config.source}, scene "
                        f"{config.scene.name if config.scene else '(waiting for tamp/scene)'}")

    return _setup


def _on_scene(pipeline: MocapPipeline, bus: Bus, msg: m.SceneMsg) -> None:
    try:
        scene = checked_scene(msg.scene, source=m.SCENE.key)
    except SceneError as exc:
        bus.log("error", f"mocap: ignored scene: {exc}")
        return
    pipeline.set_scene(scene)


def _log_drops(pipeline: MocapPipeline, bus: Bus, stop: threading.Event) -> None:
    last: dict[str, int] = {}
    while not stop.wait(DROP_LOG_PERIOD_S):
        snap = pipeline.drops.snapshot()
        if snap != last:
            bus.log("warning", f"mocap dropped: {snap}")
            last = snap


def run(args: argparse.Namespace, config: MocapConfig) -> int:
    """Run the service until SIGINT/SIGTERM; returns the exit code."""
    clock = source_clock(config.source)
    # followed (sim): from the robot state every source subscribes to (Bus.follow_stamps), not tamp/sim/clock
    return run_service("mocap", args, setup(config), clock=clock, clock_from=m.ROBOT_STATE)

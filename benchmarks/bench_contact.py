"""What the simulator's contact check costs per 50 Hz tick, on demo 1 and on clutter30 (30 bodies).

    python benchmarks/bench_contact.py [--json PATH] [--quick]

Each scene's plan is executed on the simulated Stretch, tick by tick, as the bridge does
(the commands are planned once from the simulator's truth, then replayed). Rows
{name, value, unit, baseline, ratio}: a tick with the contact check (URDF hulls against
every body, services/robot_bridge/contact.py) against the same ticks without it
(baseline, same run); ratio = baseline / value, the share of the tick rate kept (1.0:
the check is free). The check's own cost is also given per tick it ran (ticks where
nothing moved skip it) with its 99th percentile.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.bench import report, standalone_arguments  # noqa: E402
from services.kernel import messages as m  # noqa: E402
from services.kernel.scene import Scene  # noqa: E402
from services.kernel.scene_loader import load_scene  # noqa: E402
from services.kernel.step import Step  # noqa: E402
from services.motion.motion_planner import plan_motion  # noqa: E402
from services.planner.step_commands import command_for  # noqa: E402
from services.robot_bridge.sim_backend import SimStretch  # noqa: E402

DT_S = 0.02
SCENES = {"demo1": "soup_demo1.json", "clutter30": "clutter30.json"}
DEMO1_PLAN = ["gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 pot loc1",
              "do_liquid ladle loc1 pot loc1", "move ladle loc1 bowl loc1", "cease_liquid ladle loc1 bowl loc1",
              "ungrip ladle"]
"""Both scenes' plan (clutter30 is demo 1 with 22 boxes out of the way)."""


def _world(sim: SimStretch, scene: Scene) -> m.MotionWorld:
    state = sim.state()
    _, bodies = sim.truth()
    return m.MotionWorld(scene=scene, robot=state.base, arm=state.arm,
                         objects=[m.ObjectState(name=b.name, pose=b.pose) for b in bodies if b.present],
                         held=state.held, held_loc=state.held_loc)


def plan_commands(scene_file: str) -> list[m.RobotCommand]:
    """The commands of demo 1's plan in this scene, each planned from the simulator's state before it."""
    scene = load_scene(ROOT / "scenes" / scene_file)
    sim = SimStretch(scene)
    commands = []
    for index, step in enumerate(map(Step.parse, DEMO1_PLAN)):
        reply = plan_motion(m.MotionRequest(request_id=str(index), step=step, mode="execute", seed=0,
                                            world=_world(sim, scene)))
        if not reply.feasible:
            raise RuntimeError(f"{scene_file}: {step}: {reply.reason}")
        command = command_for(step, reply.trajectory, str(index))
        commands.append(command)
        _run(sim, command)
    return commands


def _run(sim: SimStretch, command: m.RobotCommand) -> int:
    sim.execute(command)
    ticks = 0
    while sim.busy:
        sim.step(DT_S)
        ticks += 1
    [outcome] = sim.outcomes()
    if outcome.status != "succeeded":
        raise RuntimeError(f"{command.step}: {outcome.status} {outcome.reason}")
    return ticks


def episode_s(scene_file: str, commands: list[m.RobotCommand], check: bool,
              timings: list[float] | None = None) -> tuple[float, int]:
    """Wall time of the episode's ticks and their number, with or without the contact check."""
    sim = SimStretch(load_scene(ROOT / "scenes" / scene_file))
    if not check:
        sim.contact = None
    elif timings is not None:
        inner = sim.contact.check

        def timed(*args: Any) -> Any:
            start = time.perf_counter()
            try:
                return inner(*args)
            finally:
                timings.append(time.perf_counter() - start)

        sim.contact.check = timed  # type: ignore[method-assign]
    start = time.perf_counter()
    ticks = sum(_run(sim, command) for command in commands)
    return time.perf_counter() - start, ticks


def run(quick: bool = False) -> list[dict[str, Any]]:
    repeats = 1 if quick else 3
    rows: list[dict[str, Any]] = []
    for label, scene_file in SCENES.items():
        commands = plan_commands(scene_file)
        with_s, without_s, ticks = [], [], 0
        for _ in range(repeats):
            seconds, ticks = episode_s(scene_file, commands, check=True)
            with_s.append(seconds)
            without_s.append(episode_s(scene_file, commands, check=False)[0])
        tick_us = statistics.median(with_s) / ticks * 1e6
        base_us = statistics.median(without_s) / ticks * 1e6
        rows.append({"name": f"{label}: sim tick with the contact check ({ticks} ticks)", "value": tick_us,
                     "unit": "us", "baseline": base_us, "baseline_name": "without", "ratio": base_us / tick_us})
        timings: list[float] = []
        episode_s(scene_file, commands, check=True, timings=timings)
        checked = [t for t in timings if t > 0]
        per_check_us = statistics.mean(checked) * 1e6
        p99_us = sorted(checked)[int(0.99 * (len(checked) - 1))] * 1e6
        rows.append({"name": f"{label}: contact check per tick (mean; p99 {p99_us:.0f} us)", "value": per_check_us,
                     "unit": "us", "baseline": 20_000.0, "baseline_name": "a 50 Hz tick",
                     "ratio": 20_000.0 / per_check_us})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    standalone_arguments(parser, "one repeat instead of three")
    args = parser.parse_args()
    report("contact", run(quick=args.quick), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
